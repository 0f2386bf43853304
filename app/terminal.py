"""What ``up`` shows on the operator's terminal, written by a thread of its own.

The launcher echoes every child's lines and a progress line to stderr. When the terminal
stops taking them (Ctrl-S, a stalled SSH session, a parent that does not read the pipe), a
write blocks; written on the log pumps' threads, it would stop them reading the children's
pipes, and a child whose pipe is full blocks on its next line: the bridge on its MAVLink
loop (benchmarks/bridge_gaps.py). So the echo goes through :class:`TerminalWriter`: the
caller never waits, the per-child log files still get every line, and what the terminal
could not take is dropped, counted and said once it takes lines again.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import TextIO

__all__ = ["TerminalWriter"]


class TerminalWriter:
    """``write(text)`` from any thread, in order, never blocking; a daemon thread writes."""

    def __init__(self, stream: TextIO, *, maxsize: int = 10_000) -> None:
        self.stream = stream
        self.dropped = 0
        self._queue: queue.Queue[str] = queue.Queue(maxsize=maxsize)
        self._thread = threading.Thread(target=self._run, name="terminal", daemon=True)
        self._thread.start()

    def isatty(self) -> bool:
        return bool(getattr(self.stream, "isatty", lambda: False)())

    def write(self, text: str) -> None:
        """Queue ``text`` (written as is: add the newline); a full queue drops it, counted."""
        try:
            self._queue.put_nowait(text)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        said = 0
        while True:
            text = self._queue.get()
            try:
                if self.dropped != said:
                    lost, said = self.dropped - said, self.dropped
                    self.stream.write(f"[up] {lost} lines not shown here (see the logs/ files)\n")
                self.stream.write(text)
                self.stream.flush()
            except (OSError, ValueError):  # the terminal is gone: nothing more to show
                pass
            finally:
                self._queue.task_done()

    def flush(self, timeout: float = 1.0) -> None:
        """Wait up to ``timeout`` s for what is queued to be written."""
        deadline = time.monotonic() + timeout
        while self._queue.unfinished_tasks and time.monotonic() < deadline:
            time.sleep(0.01)
