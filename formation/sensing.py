"""A simulated bearing-only sensor on one agent (DESIGN.md §1 "Bearing-only localisation").

Agent ``i`` at position ``p`` measures the stationary target ``x`` as
``theta = wrap(atan2(x_y - p_y, x_x - p_x) + n)``, ``n ~ N(0, sigma^2)``, wrapped to
``(-pi, pi]`` (the range :class:`protocols.messages.Bearing` accepts). The noise stream is
``numpy.random.default_rng([seed, agent_id])``: reproducible per agent, independent across
agents, one normal draw per :meth:`BearingSensor.measure` call.

Measurement schedule (``[target] rate_hz``): ``None`` means one bearing every control tick;
otherwise a bearing is due at tick ``k`` when a new sensor period starts in
``[k dt, (k+1) dt)``, i.e. ``floor(k dt rate) > floor((k-1) dt rate)``, and always at tick 0.
A sensor rate at or above the control rate therefore measures every tick. Pure: no bus,
no clock; the agent process calls it and publishes ``agent/<i>/bearing``, and the
localizer's metrics replay the same noise (one copy, here, below both).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from shapeform.formation.errors import BearingSensorError
from shapeform.formation.localization import bearings, wrap_angle

__all__ = ["BearingSensor", "TargetLike"]


class TargetLike(Protocol):
    """What :meth:`BearingSensor.from_target` reads (the scenario's ``[target]`` table)."""

    @property
    def position(self) -> tuple[float, float]: ...
    @property
    def bearing_noise_deg(self) -> float: ...
    @property
    def seed(self) -> int: ...
    @property
    def rate_hz(self) -> float | None: ...


#: Slack (in sensor periods) so that ``k dt rate`` landing on an integer in floating point
#: (e.g. 0.1 * 10 = 0.9999...) still counts as the start of a period.
_PERIOD_EPS = 1e-9


def _finite_point(value: object, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise BearingSensorError(f"{name} must be numeric [x, y], found {value!r}") from exc
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise BearingSensorError(f"{name} must be finite [x, y] (m), found {arr.tolist()!r}")
    return arr


def _positive(value: object, name: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise BearingSensorError(f"{name} must be a number ({unit}), found {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise BearingSensorError(f"{name} must be finite and > 0 {unit}, found {value!r}")
    return float(value)


class BearingSensor:
    """Noisy bearings of ``target`` (2,) m from agent ``agent_id`` (1-based), ``sigma_rad`` rad.

    ``rate_hz`` is the sensor rate (None: every control tick). Use
    :meth:`from_target` to build one from the scenario's ``[target]`` table.
    """

    def __init__(
        self,
        target: object,
        sigma_rad: float,
        *,
        seed: int,
        agent_id: int,
        rate_hz: float | None = None,
    ) -> None:
        self.target = _finite_point(target, "target")
        self.sigma_rad = _positive(sigma_rad, "sigma_rad", "rad")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise BearingSensorError(f"seed must be a non-negative integer, found {seed!r}")
        if isinstance(agent_id, bool) or not isinstance(agent_id, int) or agent_id < 1:
            raise BearingSensorError(f"agent_id must be a 1-based integer, found {agent_id!r}")
        self.rate_hz = None if rate_hz is None else _positive(rate_hz, "rate_hz", "Hz")
        self.seed = seed
        self.agent_id = agent_id
        self._rng = np.random.default_rng([seed, agent_id])

    @classmethod
    def from_target(cls, cfg: TargetLike, *, agent_id: int) -> BearingSensor:
        """The sensor the scenario's ``[target]`` table describes, for agent ``agent_id``."""
        return cls(
            cfg.position,
            math.radians(cfg.bearing_noise_deg),
            seed=cfg.seed,
            agent_id=agent_id,
            rate_hz=cfg.rate_hz,
        )

    def true_bearing(self, position: object) -> float:
        """Noise-free ``atan2(x_y - p_y, x_x - p_x)`` (rad) from ``position`` (2,) m."""
        p = _finite_point(position, "position")
        if np.array_equal(p, self.target):
            raise BearingSensorError(
                f"agent {self.agent_id} at {p.tolist()} is at the target: the bearing is undefined"
            )
        return float(bearings(p[None, :], self.target)[0])

    def measure(self, position: object) -> float:
        """One noisy bearing (rad, in ``(-pi, pi]``) from ``position`` (2,) m; draws one normal."""
        theta = self.true_bearing(position) + self._rng.normal(0.0, self.sigma_rad)
        return float(wrap_angle(np.array(theta)))

    def due(self, tick: int, *, dt: float) -> bool:
        """True when a measurement is due at control tick ``tick`` (period ``dt`` s)."""
        if isinstance(tick, bool) or not isinstance(tick, int) or tick < 0:
            raise BearingSensorError(f"tick must be an integer >= 0, found {tick!r}")
        step = _positive(dt, "dt", "s")
        if self.rate_hz is None or tick == 0 or self.rate_hz * step >= 1.0:
            return True
        now = math.floor(tick * step * self.rate_hz + _PERIOD_EPS)
        before = math.floor((tick - 1) * step * self.rate_hz + _PERIOD_EPS)
        return now > before
