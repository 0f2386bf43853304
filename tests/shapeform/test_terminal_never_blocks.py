"""A terminal or pipe that stops taking lines never blocks a shapeform process.

``runtime.logs`` (every process's log lines) and ``app.terminal`` (``up``'s echo of its
children and its progress line) write from threads of their own. Checked against a real
pipe that nobody reads (a paused terminal): 1 MB of log lines, sixteen times the pipe's
64 KB, and the process still finishes; the same lines through a plain ``StreamHandler``
stay blocked (the control: the set-up does block a writer).
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
from pathlib import Path
from typing import TextIO

from shapeform.app.launcher import Launcher
from shapeform.app.terminal import TerminalWriter

LINES = 20_000  # x 50 bytes: 1 MB
_LOGGER = f"""
import logging, sys
from shapeform.runtime import logs
if sys.argv[1] == "background":
    logs.configure(background=True)
else:
    logging.basicConfig(format=logs.FORMAT)
log = logging.getLogger("shapeform.test")
for i in range({LINES}):
    log.warning("line %06d of a log that nobody reads .........", i)
print("done", flush=True)
"""


def _run_with_unread_stderr(mode: str, timeout: float) -> subprocess.CompletedProcess[str] | None:
    """Run the logger with stderr a pipe this test never reads; None if it did not finish."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _LOGGER, mode],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        code = proc.wait(timeout=timeout)  # stdout holds one line; stderr is never read
        assert proc.stdout is not None
        return subprocess.CompletedProcess(proc.args, code, proc.stdout.read(), "")
    except subprocess.TimeoutExpired:
        return None
    finally:
        proc.kill()
        proc.wait()


def test_a_process_logging_into_an_unread_pipe_still_finishes() -> None:
    done = _run_with_unread_stderr("background", timeout=120)
    assert done is not None, "the process blocked on its stderr"
    assert done.returncode == 0 and done.stdout == "done\n"


def test_the_control_a_plain_handler_blocks_on_the_same_pipe() -> None:
    assert _run_with_unread_stderr("plain", timeout=3) is None


def _unread_pipe() -> tuple[int, TextIO]:
    read_end, write_end = os.pipe()
    return read_end, os.fdopen(write_end, "w")


def _close(read_end: int, stream: TextIO, terminal: TerminalWriter) -> None:
    """The read end first: the writer's blocked write fails (EPIPE) instead of holding the
    stream's lock for ever, then the rest drains and the stream can close."""
    os.close(read_end)
    terminal.flush(timeout=30)
    with contextlib.suppress(BrokenPipeError):  # what the buffer still held
        stream.close()


def test_the_launchers_echo_to_an_unread_pipe_never_blocks_and_the_files_get_all(
    tmp_path: Path,
) -> None:
    read_end, stream = _unread_pipe()
    terminal = TerminalWriter(stream, maxsize=100)
    launcher = Launcher(tmp_path, out=terminal)
    finished = threading.Event()

    def echo() -> None:
        for i in range(LINES):
            launcher.note(f"line {i:06d} of the launcher's own echo ..........")
        finished.set()

    threading.Thread(target=echo, daemon=True).start()
    try:
        assert finished.wait(120), "the launcher's log pump blocked on the terminal"
        assert terminal.dropped > 0
        lines = (tmp_path / "logs" / "up.log").read_text().splitlines()
        assert len(lines) == LINES and lines[-1].endswith(
            f"line {LINES - 1:06d} of the launcher's own echo .........."
        )
    finally:
        _close(read_end, stream, terminal)
        launcher.close()


def test_terminal_writer_keeps_order() -> None:
    read_end, write_end = os.pipe()
    with os.fdopen(write_end, "w") as stream, os.fdopen(read_end) as reader:
        terminal = TerminalWriter(stream, maxsize=10)
        for i in range(5):
            terminal.write(f"{i}\n")
        terminal.flush(timeout=30)
        assert [reader.readline() for _ in range(5)] == [f"{i}\n" for i in range(5)]
        assert terminal.dropped == 0


def test_terminal_writer_drops_and_counts_what_a_stalled_terminal_cannot_take() -> None:
    read_end, stream = _unread_pipe()
    terminal = TerminalWriter(stream, maxsize=10)
    try:
        for i in range(100_000):
            terminal.write(f"{i:08d} " * 100 + "\n")
        assert terminal.dropped > 0
    finally:
        _close(read_end, stream, terminal)
