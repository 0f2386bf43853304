"""How evenly the setpoint stream went out, and where the loop's time went when it did not.

A vehicle leaves its offboard or guided control when setpoints stop: PX4 after
``COM_OF_LOSS_T`` (1 s), ArduPilot after ``GUID_TIMEOUT`` (3 s). So the bridge watches its own
stream: ``LoopWatch`` times each phase of ``BridgeRunner.run_once`` and the time between
iterations, and when two batches of setpoints are further apart than ``stall_s`` it returns a
``LoopStall`` saying where that time went. The loop thread's own CPU time and the time it
waited for a CPU while runnable come from ``/proc/thread-self/schedstat`` (Linux), so a stall
names its cause: the machine gave the thread no CPU ("runqueue"), the thread computed
("cpu"), or it slept in a phase longer than that phase asked for (a blocking call, the GIL, a
lock).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["STALL_S", "LoopStall", "LoopWatch", "thread_schedstat"]

#: Two setpoint batches further apart than this are a stall (s): 5 periods at 20 Hz,
#: well inside PX4's 1 s offboard-loss timeout.
STALL_S = 0.25
_SCHEDSTAT = Path("/proc/thread-self/schedstat")


def thread_schedstat() -> tuple[float, float] | None:
    """(CPU s, runqueue-wait s) of the calling thread so far; None where Linux has no
    schedstat for it."""
    try:
        on_cpu, waited, _ = _SCHEDSTAT.read_text().split()
    except (OSError, ValueError):
        return None
    return int(on_cpu) / 1e9, int(waited) / 1e9


@dataclass(frozen=True)
class LoopStall:
    """The time between two setpoint batches that were ``gap_s`` apart, by phase."""

    at: float  # s, loop clock, when the late batch went out
    gap_s: float  # s since the batch before it
    phases: dict[str, float]  # s of wall time spent in each phase of the loop
    waits_asked_s: float  # s the loop asked to wait for input (poll timeouts) in that time
    cpu_s: float | None  # s the loop thread ran on a CPU (None: no schedstat)
    runqueue_s: float | None  # s it was runnable but given no CPU

    @property
    def cause(self) -> str:
        """The largest share of the gap: "runqueue", "cpu", or "blocked in PHASE"."""
        if self.cpu_s is not None and self.runqueue_s is not None:
            slept = self.gap_s - self.cpu_s - self.runqueue_s - self.waits_asked_s
            shares = {"runqueue": self.runqueue_s, "cpu": self.cpu_s, "blocked": slept}
            worst = max(shares, key=lambda k: shares[k])
            if worst != "blocked":
                return worst
        phase = max(self.phases, key=lambda k: self.phases[k], default="loop")
        return f"blocked in {phase}"

    def describe(self) -> str:
        """One line for the log and the bridge's Status."""
        spent = ", ".join(
            f"{name} {s:.3f}" for name, s in sorted(self.phases.items(), key=lambda kv: -kv[1])
        )
        sched = (
            "no schedstat"
            if self.cpu_s is None or self.runqueue_s is None
            else f"thread on CPU {self.cpu_s:.3f} s, runnable without CPU {self.runqueue_s:.3f} s"
        )
        return (
            f"setpoint stream stalled {self.gap_s:.3f} s ({self.cause}): {spent} s "
            f"(polls asked {self.waits_asked_s:.3f} s); {sched}"
        )


@dataclass
class LoopWatch:
    """Phase times of the bridge loop between setpoint batches (one thread calls it)."""

    clock: Callable[[], float] = time.monotonic
    stall_s: float = STALL_S
    sched: Callable[[], tuple[float, float] | None] = thread_schedstat
    stalls: int = 0
    worst_gap_s: float = 0.0
    _phases: dict[str, float] = field(default_factory=dict)
    _asked: float = 0.0
    _mark: float | None = None
    _last_batch: float | None = None
    _sched0: tuple[float, float] | None = None

    def mark(self, phase: str) -> None:
        """The time since the previous mark was spent in ``phase``."""
        now = self.clock()
        if self._mark is not None:
            self._phases[phase] = self._phases.get(phase, 0.0) + (now - self._mark)
        self._mark = now

    def asked_wait(self, seconds: float) -> None:
        """The loop is about to wait up to ``seconds`` for input (a poll timeout)."""
        self._asked += seconds

    def batch_sent(self) -> LoopStall | None:
        """A batch of setpoints went out now; the stall before it, if the gap was one."""
        now = self.clock()
        sched = self.sched()
        stall = None
        if self._last_batch is not None:
            gap = now - self._last_batch
            self.worst_gap_s = max(self.worst_gap_s, gap)
            if gap > self.stall_s:
                self.stalls += 1
                before, after = self._sched0, sched
                stall = LoopStall(
                    at=now,
                    gap_s=gap,
                    phases=dict(self._phases),
                    waits_asked_s=self._asked,
                    cpu_s=None if before is None or after is None else after[0] - before[0],
                    runqueue_s=None if before is None or after is None else after[1] - before[1],
                )
        self._last_batch, self._sched0 = now, sched
        self._phases, self._asked = {}, 0.0
        return stall

    def figures(self) -> dict[str, float | int]:
        """For a Status's ``extra``: stalls so far and the widest gap between batches."""
        return {
            "setpoint_stalls": self.stalls,
            "worst_setpoint_gap_ms": round(self.worst_gap_s * 1e3),
        }
