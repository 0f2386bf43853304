"""The target keys of the run metrics (DESIGN.md §3 ``--json``), for ``simulate``, ``up`` and
``analyze``.

* ``target_estimate``: ``[x, y]`` m, the fused estimate of the last Estimate (its
  instantaneous one when nothing was fused); null when neither is observable.
* ``target_error``: ``|target_estimate - [target] position|`` m; null without an estimate.
* ``fim_det_final``: ``det I`` (m^-4 rad^-4) of the last tick's bearings, at that tick's
  ML estimate; null when that tick was unobservable.

:func:`target_metrics` reads them off the last ``Estimate`` a run published (``up``,
``analyze``). :func:`reference_fields` produces that last Estimate body in-process for a
trajectory: each agent's :class:`formation.sensing.BearingSensor` measures at every
due tick, in tick order, and the localizer's own estimator fuses them. Same seeds, same
schedule, same positions: a lockstep run (which equals Euler) gives the same numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import msgspec
import numpy as np
from shapeform.formation.errors import BearingSensorError
from shapeform.formation.sensing import BearingSensor
from shapeform.localizer.estimator import DEFAULT_BLOCK, BlockFusion, estimate_fields
from shapeform.localizer.grouping import TickBearings
from shapeform.protocols.messages import Estimate
from shapeform.scenario import Scenario

__all__ = ["TARGET_KEYS", "target_metrics", "reference_fields", "reference_target_metrics"]

TARGET_KEYS = ("target_estimate", "target_error", "fim_det_final")


def target_metrics(
    last: Estimate | Mapping[str, Any] | None, target: tuple[float, float] | None
) -> dict[str, Any]:
    """The three target keys from the last Estimate (a message or its body); nulls if None."""
    fields = msgspec.structs.asdict(last) if isinstance(last, Estimate) else dict(last or {})
    point = None
    if fields.get("fused_x") is not None:
        point = [float(fields["fused_x"]), float(fields["fused_y"])]
    elif fields.get("observable") and fields.get("x") is not None:
        point = [float(fields["x"]), float(fields["y"])]
    error = None
    if point is not None and target is not None:
        error = math.hypot(point[0] - target[0], point[1] - target[1])
    det = fields.get("det_fim") if fields.get("observable") else None
    return {
        "target_estimate": point,
        "target_error": error,
        "fim_det_final": None if det is None else float(det),
    }


def reference_fields(
    scenario: Scenario, z: np.ndarray, *, block: int = DEFAULT_BLOCK
) -> dict[str, Any] | None:
    """The body of the last Estimate for positions ``z`` (K, n, 2) sampled at ticks 0..K-1.

    None when the scenario has no ``[target]`` or no bearing was due.
    """
    if scenario.target is None:
        return None
    sensors = [
        BearingSensor.from_target(scenario.target, agent_id=i + 1) for i in range(scenario.n)
    ]
    fusion = BlockFusion(block=block)
    last = None
    dt = scenario.control.dt
    for tick in range(z.shape[0]):
        rows = []
        for i, sensor in enumerate(sensors):
            if not sensor.due(tick, dt=dt):
                continue
            try:
                rows.append((i + 1, *z[tick, i], sensor.measure(z[tick, i]), sensor.sigma_rad))
            except BearingSensorError:  # on the target: the agent sends no bearing either
                continue
        if rows:
            data = np.array([r[1:] for r in rows], dtype=float)
            group = TickBearings(
                tick, tuple(r[0] for r in rows), data[:, 0:2], data[:, 2], data[:, 3]
            )
            last = estimate_fields(group, fusion)
    return last


def reference_target_metrics(scenario: Scenario, z: np.ndarray) -> dict[str, Any]:
    """:func:`target_metrics` of :func:`reference_fields` (nulls without a ``[target]``)."""
    target = scenario.target.position if scenario.target is not None else None
    return target_metrics(reference_fields(scenario, z), target)
