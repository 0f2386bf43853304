"""Synthetic recordings for the analysis tests: an in-process Euler run of a scenario,
published as real ``protocols`` State, Gains (and Estimate) messages into a real MCAP
file through `RunWriter` (log time = t0 + tick * dt), as the recorder writes them."""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from shapeform.formation.localization import fisher_determinant
from shapeform.formation.simulate import Trajectory, simulate_euler
from shapeform.protocols import codec, keys, messages
from shapeform.recorder.process import classify
from shapeform.recording import RunWriter
from shapeform.scenario import Scenario, load_scenario
from shapeform.scenario.law import law_for

__all__ = ["T0", "Synthetic", "euler_reference", "write_synthetic"]

T0 = 1_760_000_000_000_000_000
#: Offset of every synthetic estimate from the true target, m.
ESTIMATE_OFFSET = (0.03, -0.04)


@dataclass(frozen=True)
class Synthetic:
    path: Path
    scenario: Scenario
    trajectory: Trajectory


def euler_reference(path: Path, overrides: dict[str, object]) -> tuple[Scenario, Trajectory]:
    scenario = load_scenario(path, overrides=overrides)
    c = scenario.control
    traj = simulate_euler(law_for(scenario), scenario.initial, duration=c.duration, dt=c.dt)
    return scenario, traj


class _Out:
    def __init__(self, writer: RunWriter, scenario: Scenario) -> None:
        self.writer = writer
        self.fleet = scenario.name
        self.stamps: dict[tuple[str, str], codec.Stamper] = {}
        self.scenario_hash = scenario.hash

    def put(self, sender: str, key: str, msg_type: type[messages.Message], tick: int, log_ns: int,
            *, scenario_hash: str | None = None, lost: bool = False,
            **fields: object) -> None:  # fmt: skip
        sha = scenario_hash or self.scenario_hash
        stamp = self.stamps.get((sender, sha)) or self.stamps.setdefault(
            (sender, sha), codec.Stamper(sender, sha)
        )
        msg = stamp.make(msg_type, key=key, tick=tick, **fields)
        if lost:  # sent (its sequence number is used) but never received
            return
        found = classify(key)
        assert found is not None
        self.writer.register_channel(key, *found)
        self.writer.write(
            key, codec.encode(msg), log_time_ns=log_ns, publish_time_ns=msg.t_ns, sequence=msg.seq
        )


def _estimate(out: _Out, scenario: Scenario, z: np.ndarray, tick: int, log_ns: int) -> None:
    assert scenario.target is not None
    target = np.array(scenario.target.position)
    sigma = math.radians(scenario.target.bearing_noise_deg)
    det = fisher_determinant(z, target, sigma)
    x, y = float(target[0] + ESTIMATE_OFFSET[0]), float(target[1] + ESTIMATE_OFFSET[1])
    out.put("localizer", keys.estimate_key(out.fleet), messages.Estimate, tick, log_ns,
            observable=True, x=x, y=y, cov=[1e-4, 0.0, 0.0, 1e-4], fused_x=x, fused_y=y,
            fused_cov=[1e-4, 0.0, 0.0, 1e-4], det_fim=det, sensors=scenario.n)  # fmt: skip


def write_synthetic(
    path: Path,
    scenario: Scenario,
    traj: Trajectory,
    *,
    drop: Collection[tuple[int, int]] = (),
    cut_after_tick: int | None = None,
    extras: bool = False,
) -> Synthetic:
    """Writes the run; `drop` loses (tick, agent) States (sent, not received);
    `cut_after_tick` leaves the file without summary and footer after that tick (as a killed
    recorder does); `extras` adds one malformed and one foreign-scenario State."""
    writer = RunWriter(path, fsync=False).start()
    writer.add_scenario(
        scenario.text, scenario.hash, overrides=scenario.overrides, fleet=scenario.name
    )
    out = _Out(writer, scenario)
    dt_ns = int(round(scenario.control.dt * 1e9))
    law = law_for(scenario)
    for k in range(len(traj.t)):
        log = T0 + k * dt_ns
        for a in range(1, scenario.n + 1):
            x, y = traj.z[k, a - 1]
            out.put(f"agent-{a}", keys.state_key(out.fleet, a), messages.State, k, log + a,
                    agent=a, x=float(x), y=float(y), vx=0.0, vy=0.0, hold=False,
                    lost=(k, a) in drop)  # fmt: skip
        scale, w = law.weights(traj.z[k])
        out.put("coordinator", keys.gains_key(out.fleet), messages.Gains, k, log + 100,
                mode=law.spec.mode, scale=float(scale), weights=[float(v) for v in w],
                axis_gains=[1.0] * (2 * scenario.n), hold=False, missing=[])  # fmt: skip
        if scenario.target is not None:
            _estimate(out, scenario, traj.z[k], k, log + 200)
        if extras and k == 5:
            key = keys.state_key(out.fleet, 1)
            writer.write(
                key,
                b'{"tick": 5, "x": "north"}',
                log_time_ns=log + 300,
                publish_time_ns=log,
                sequence=0,
            )
            out.put("agent-2", keys.state_key(out.fleet, 2), messages.State, k, log + 400,
                    scenario_hash="bad0", agent=2, x=99.0, y=99.0, vx=0.0, vy=0.0,
                    hold=False)  # fmt: skip
        if cut_after_tick is not None and k == cut_after_tick:
            writer.flush()  # the complete chunks are on disk; no summary, no footer
            return Synthetic(path, scenario, traj)
    writer.close()
    return Synthetic(path, scenario, traj)
