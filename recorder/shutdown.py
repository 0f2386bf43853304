"""Graceful shutdown on SIGINT/SIGTERM: the handler only sets a flag; the process's main
loop sees it and leaves its ``with`` blocks, so the recorder drains and the MCAP file
ends with its summary and footer (CONTRIBUTING: SIGTERM closes sessions and files).

    with stop_on_signals() as stop, RunWriter(path) as writer, Recorder(writer, ...) as rec:
        ...subscribe...
        stop.wait()

A second signal while the first is being handled raises `KeyboardInterrupt`, so a
stuck shutdown can still be interrupted (the file is then cut, as after a kill).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from types import FrameType

__all__ = ["StopFlag", "stop_on_signals", "DEFAULT_SIGNALS"]

DEFAULT_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)


class StopFlag:
    """Set once by a stop signal (or by `set()`); `wait` returns True once set."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.signal: signal.Signals | None = None

    def set(self, signum: int | None = None) -> None:
        if signum is not None and self.signal is None:
            self.signal = signal.Signals(signum)
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        return self._event.wait(timeout)


@contextmanager
def stop_on_signals(signals: Sequence[signal.Signals] = DEFAULT_SIGNALS) -> Iterator[StopFlag]:
    """Installs handlers for `signals` that set the yielded `StopFlag`; restores the
    previous handlers on exit. Must run in the main thread (Python's signal rule)."""
    if threading.current_thread() is not threading.main_thread():
        raise RuntimeError("stop_on_signals() must be entered in the main thread")
    flag = StopFlag()

    def handler(signum: int, frame: FrameType | None) -> None:
        if flag.is_set():
            raise KeyboardInterrupt(f"second stop signal ({signal.Signals(signum).name})")
        flag.set(signum)

    previous = {sig: signal.signal(sig, handler) for sig in signals}
    try:
        yield flag
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
