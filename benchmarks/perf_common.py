"""Shared helpers of the performance suite (``benchmarks/run.py``): medians, load, CPU.

The machine is shared (2 cores, other engineers' test runs): every figure carries the
1-minute load average seen while it was measured, and repeated measurements are reduced
to their median.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import psutil

__all__ = ["HERE", "load1", "median", "repeat", "cpu_seconds", "rss_mb", "Timer"]

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:  # the sibling benchmark modules (perf_distributed, w_eval, ...)
    sys.path.append(str(HERE))

T = TypeVar("T")


def load1() -> float:
    """The 1-minute load average (runnable processes; 2 means both cores busy)."""
    return round(os.getloadavg()[0], 2)


def median(values: Iterable[float]) -> float:
    vals = [float(v) for v in values]
    return statistics.median(vals) if vals else float("nan")


def repeat(fn: Callable[[], T], times: int) -> tuple[list[T], list[float]]:
    """``times`` results of ``fn()`` and the load average after each."""
    results, loads = [], []
    for _ in range(times):
        results.append(fn())
        loads.append(load1())
    return results, loads


def cpu_seconds(pids: Sequence[int]) -> dict[int, float]:
    """User + system CPU seconds of each live PID (children excluded)."""
    out = {}
    for pid in pids:
        try:
            t = psutil.Process(pid).cpu_times()
            out[pid] = t.user + t.system
        except psutil.Error:
            pass
    return out


def rss_mb(pids: Sequence[int]) -> dict[int, float]:
    """Resident set size (MB, 1e6 bytes) of each live PID."""
    out = {}
    for pid in pids:
        try:
            out[pid] = psutil.Process(pid).memory_info().rss / 1e6
        except psutil.Error:
            pass
    return out


class Timer:
    """``with Timer() as t: ...``; ``t.seconds`` afterwards."""

    def __enter__(self) -> Timer:
        self._t0 = time.perf_counter()
        self.seconds = 0.0
        return self

    def __exit__(self, *_exc: Any) -> None:
        self.seconds = time.perf_counter() - self._t0
