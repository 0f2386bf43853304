"""Logging for every shapeform process, configured once by ``shapeform.cli.main``.

One line per record on stderr, ``LEVEL message`` (the launcher adds the process's name and
the time). In a process (``shapeform COMMAND``) a thread of its own writes the lines: the
thread that logs never waits for stderr. A terminal paused with Ctrl-S, an SSH session that
stalls, or a parent that stops reading the pipe would otherwise block the next log call,
and in the bridge that call is on the MAVLink loop: with stderr an unread pipe, a bridge of
200 vehicles sent no setpoint at all (its start-up lines filled the 64 KB pipe;
benchmarks/bridge_gaps.py). Records beyond ``QUEUE_LINES`` waiting are dropped and counted,
and the count is written once stderr takes lines again.
"""

from __future__ import annotations

import atexit
import logging
import queue
import sys
import threading
import time

__all__ = ["FORMAT", "QUEUE_LINES", "FLUSH_S", "BackgroundHandler", "configure"]

FORMAT = "%(levelname)s %(message)s"
#: Records that may wait for stderr before new ones are dropped.
QUEUE_LINES = 10_000
#: At exit, how long the process waits for stderr to take what is queued (s).
FLUSH_S = 1.0


class BackgroundHandler(logging.Handler):
    """Formats on the caller's thread, writes to ``sys.stderr`` on a daemon thread."""

    def __init__(self, *, maxsize: int = QUEUE_LINES) -> None:
        super().__init__()
        self.dropped = 0
        self._queue: queue.Queue[str] = queue.Queue(maxsize=maxsize)
        self._thread = threading.Thread(target=self._write, name="shapeform-log", daemon=True)
        self._thread.start()

    def emit(self, record: logging.LogRecord) -> None:
        try:
            line = self.format(record)
        except Exception:  # a bad format argument must not reach the caller either
            line = f"{record.levelname} (unformattable log record: {record.msg!r})"
        try:
            self._queue.put_nowait(line)
        except queue.Full:
            self.dropped += 1

    def _write(self) -> None:
        reported = 0
        while True:
            line = self._queue.get()
            try:
                if self.dropped != reported:
                    lost = self.dropped - reported
                    sys.stderr.write(f"WARNING {lost} log lines dropped: stderr took none\n")
                    reported = self.dropped
                sys.stderr.write(line + "\n")
                sys.stderr.flush()
            except (OSError, ValueError):  # stderr closed: nothing more can be said
                pass
            finally:
                self._queue.task_done()

    def flush(self, timeout: float = FLUSH_S) -> None:
        """Wait up to ``timeout`` s for the queued lines to be written."""
        deadline = time.monotonic() + timeout
        while self._queue.unfinished_tasks and time.monotonic() < deadline:
            time.sleep(0.01)


def configure(*, background: bool, level: int = logging.INFO) -> None:
    """Configure the root logger once: :class:`BackgroundHandler` in a process
    (``background``); in-process (a test calling ``cli.main(argv)``) ``logging.basicConfig``,
    which leaves a root logger that already has handlers (pytest's) as it is."""
    root = logging.getLogger()
    if not background:
        logging.basicConfig(level=level, format=FORMAT)
        return
    if any(isinstance(h, BackgroundHandler) for h in root.handlers):
        return
    handler = BackgroundHandler()
    handler.setFormatter(logging.Formatter(FORMAT))
    atexit.register(handler.flush)
    root.addHandler(handler)
    root.setLevel(level)
