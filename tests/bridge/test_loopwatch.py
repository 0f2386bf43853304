"""``bridge.loopwatch``: a gap in the setpoint stream is found and its cause named.

The pure cases drive ``LoopWatch`` with a stepped clock and stated scheduler figures; the
live cases stall a real bridge loop (fake autopilot over UDP loopback) in a setpoint hook,
once by sleeping and once by computing, and read the "loop-stall" event it reports.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import pytest
from bridge_helpers import config_for, running_bridge
from shapeform.bridge.loopwatch import STALL_S, LoopWatch, thread_schedstat

from shapeform.testing.fake_autopilot import FakeAutopilot

Factory = Callable[..., FakeAutopilot]
WAIT = 10.0


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _watch(sched: list[tuple[float, float] | None]) -> tuple[LoopWatch, _Clock]:
    clock = _Clock()
    figures = iter(sched)
    return LoopWatch(clock=clock, sched=lambda: next(figures)), clock


def test_even_batches_are_no_stall_and_the_widest_gap_is_kept() -> None:
    watch, clock = _watch([(0.0, 0.0)] * 4)
    for _ in range(4):
        assert watch.batch_sent() is None
        clock.t += 0.05
    assert watch.stalls == 0
    assert watch.figures() == {"setpoint_stalls": 0, "worst_setpoint_gap_ms": 50}


def test_a_gap_slept_in_one_phase_is_blocked_in_that_phase() -> None:
    watch, clock = _watch([(1.0, 2.0), (1.004, 2.01)])
    watch.mark("between")
    assert watch.batch_sent() is None
    clock.t += 0.01
    watch.mark("write")
    watch.asked_wait(0.04)
    clock.t += 1.4
    watch.mark("publish")
    stall = watch.batch_sent()
    assert stall is not None and stall.gap_s == pytest.approx(1.41)
    assert stall.phases == pytest.approx({"write": 0.01, "publish": 1.4})
    assert (stall.cpu_s, stall.runqueue_s) == pytest.approx((0.004, 0.01))
    assert stall.cause == "blocked in publish"
    line = stall.describe()
    assert line.startswith("setpoint stream stalled 1.410 s (blocked in publish): publish 1.400")
    assert "polls asked 0.040 s" in line and "runnable without CPU 0.010 s" in line
    assert watch.figures() == {"setpoint_stalls": 1, "worst_setpoint_gap_ms": 1410}


@pytest.mark.parametrize(
    ("cpu", "runqueue", "cause"), [(0.05, 1.3, "runqueue"), (1.3, 0.05, "cpu")]
)
def test_a_gap_the_scheduler_or_the_thread_took_says_so(
    cpu: float, runqueue: float, cause: str
) -> None:
    watch, clock = _watch([(0.0, 0.0), (cpu, runqueue)])
    watch.batch_sent()
    clock.t += 1.4
    watch.mark("poll")
    stall = watch.batch_sent()
    assert stall is not None and stall.cause == cause, stall


def test_without_schedstat_the_longest_phase_is_named() -> None:
    watch, clock = _watch([None, None])
    watch.mark("write")
    watch.batch_sent()
    clock.t += 0.3
    watch.mark("tlog")
    stall = watch.batch_sent()
    assert stall is not None and stall.cause == "blocked in tlog"
    assert "no schedstat" in stall.describe()


def test_schedstat_counts_this_threads_cpu() -> None:
    before = thread_schedstat()
    if before is None:
        pytest.skip("no /proc/thread-self/schedstat on this kernel")
    deadline = time.thread_time() + 0.05
    while time.thread_time() < deadline:
        pass
    after = thread_schedstat()
    assert after is not None and after[0] - before[0] >= 0.04


def _stall_once(action: Callable[[], None]) -> Callable[[object], None]:
    done = threading.Event()

    def hook(_sent: object) -> None:
        if not done.is_set():
            done.set()
            action()

    return hook


def _burn(seconds: float) -> None:
    deadline = time.thread_time() + seconds
    while time.thread_time() < deadline:
        pass


@pytest.mark.parametrize("computes", [False, True], ids=["sleep", "compute"])
def test_a_stalled_bridge_loop_reports_a_loop_stall_naming_the_cause(
    fake_autopilot: Factory, computes: bool
) -> None:
    """A setpoint hook that takes 0.6 s (asleep, or on the CPU) once: one loop-stall event,
    the publish phase first in it, and the thread's CPU time telling the two apart (the
    cause itself may read "runqueue" on a loaded machine, so the figures are checked)."""
    fake = fake_autopilot([1])
    with running_bridge(config_for(fake, 1, setpoint_hz=20.0)) as bridge:
        seen = bridge.seen
        bridge.wait_flying(1, timeout=WAIT)
        seen.on_setpoint_extra = _stall_once(lambda: _burn(0.6) if computes else time.sleep(0.6))
        assert seen.wait_for(lambda: "loop-stall" in seen.event_kinds(), WAIT)
    (stall,) = [e for e in seen.events if e.kind == "loop-stall"]
    words = stall.message.split()
    assert stall.agent is None and words[:3] == ["setpoint", "stream", "stalled"], stall.message
    assert float(words[3]) >= 0.6 > STALL_S, stall.message
    first_phase = stall.message.split(": ", 1)[1].split(",")[0].split()
    assert first_phase[0] == "publish" and float(first_phase[1]) >= 0.6, stall.message
    if thread_schedstat() is None:
        return  # the cause needs the scheduler's figures
    cpu = float(stall.message.split("thread on CPU ")[1].split()[0])
    assert (cpu >= 0.55) if computes else (cpu < 0.3), stall.message
    if not computes:
        assert "(blocked in publish)" in stall.message, stall.message
