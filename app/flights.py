"""What a run did with its vehicles, from the bridge's ``FlightStatus`` messages (issue 13).

``up`` (from the bus) and ``analyze`` (from the MCAP file) build the same report with
:class:`FlightLog`: one entry per MAVLink vehicle (armed, mode, whether it flew, when it
was lost, every mode change) and the problems that make a run fail with
:data:`VEHICLE_EXIT_CODE`: a vehicle lost, a vehicle that never flew the setpoints, a
vehicle the bridge never reported, or a bridge that died.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from shapeform.protocols.messages import FlightStatus

__all__ = ["VEHICLE_EXIT_CODE", "FlightLog", "vehicle_problems"]

#: Exit code of ``up`` (and ``analyze``) for a run with a vehicle problem.
VEHICLE_EXIT_CODE = 3


@dataclass
class _Vehicle:
    last: FlightStatus
    first_t_ns: int
    mode_changes: list[tuple[int, str | None]] = field(default_factory=list)  # (t_ns, mode)
    last_reason: str | None = None
    last_error: str | None = None


class FlightLog:
    """Accumulates FlightStatus messages (in receive order) of one fleet."""

    def __init__(self, n_agents: int) -> None:
        self.n = n_agents
        self._by_agent: dict[int, _Vehicle] = {}

    def add(self, msg: FlightStatus) -> None:
        v = self._by_agent.get(msg.agent)
        if v is None:
            v = self._by_agent[msg.agent] = _Vehicle(msg, msg.t_ns)
            if msg.mode is not None:
                v.mode_changes.append((msg.t_ns, msg.mode))
        elif msg.t_ns >= v.last.t_ns:
            if msg.mode != v.last.mode and msg.mode is not None:
                v.mode_changes.append((msg.t_ns, msg.mode))
            v.last = msg
        else:
            return  # an older message (another boot's, out of order): keep the newest
        if msg.reason is not None:
            v.last_reason = msg.reason
        if msg.error is not None:
            v.last_error = msg.error

    @property
    def heard(self) -> bool:
        return bool(self._by_agent)

    def vehicles(self, *, t0_ns: int | None) -> list[dict[str, Any]]:
        """One entry per agent 1..n (``reported`` false for one the bridge never described);
        times are seconds since ``t0_ns`` (the run's tick 0), or null without one."""

        def rel(t_ns: int | None) -> float | None:
            if t_ns is None or t0_ns is None:
                return None
            return round((t_ns - t0_ns) / 1e9, 3)

        out: list[dict[str, Any]] = []
        for agent in range(1, self.n + 1):
            v = self._by_agent.get(agent)
            if v is None:
                out.append(
                    {
                        "agent": agent,
                        "reported": False,
                        "flew": False,
                        "lost_at": None,
                        "reason": "the bridge never reported this vehicle",
                    }
                )
                continue
            m = v.last
            out.append(
                {
                    "agent": agent,
                    "sysid": m.sysid,
                    "reported": True,
                    "autopilot": m.autopilot,
                    "armed": m.armed,
                    "mode": m.mode,
                    "flying": m.accepts_setpoints,
                    "flew": m.flew,
                    "lost": m.lost,
                    "lost_at": rel(m.lost_t_ns),
                    "heartbeat": m.heartbeat,
                    "link_open": m.link_open,
                    "relative_alt_m": m.relative_alt_m,
                    "reason": m.reason if m.reason is not None else v.last_reason,
                    "mode_changes": [{"t": rel(t), "mode": mode} for t, mode in v.mode_changes],
                    "arm_and_fly": m.arm_and_fly,
                    "arm_and_fly_error": v.last_error,
                    "last_text": m.last_text,
                }
            )
        return out


def vehicle_problems(
    vehicles: list[dict[str, Any]], *, bridge_died: str | None = None
) -> list[str]:
    """The lines that make a run fail (empty: every vehicle flew and none was lost)."""
    out = [] if bridge_died is None else [f"bridge: {bridge_died}"]
    for v in vehicles:
        who = f"agent {v['agent']}" + (f" (sysid {v['sysid']})" if "sysid" in v else "")
        if v.get("lost_at") is not None or v.get("lost"):
            when = f" at {v['lost_at']:.1f} s" if v.get("lost_at") is not None else ""
            out.append(f"{who}: vehicle lost{when} ({v.get('reason') or 'heartbeat lost'})")
        elif not v["flew"]:
            why = v.get("arm_and_fly_error") or v.get("reason") or "no reason reported"
            out.append(f"{who}: never flew the setpoints ({why})")
    return out
