"""The launcher's progress line (stderr, only on a TTY) and its stop-on-signal flag."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TextIO

from shapeform.app.terminal import TerminalWriter
from shapeform.runtime.lifecycle import StopFlag, stop_on_signals

__all__ = ["Progress", "format_progress"]


def format_progress(p: dict[str, Any]) -> str:
    """``tick 120/200  scale 0.2853  shape error 1.2e-03  HOLD agent-2``."""
    tick = "-" if p.get("tick") is None else str(p["tick"])
    parts = [f"tick {tick}/{p.get('ticks', '?')}"]
    if p.get("scale") is not None:
        parts.append(f"scale {p['scale']:.5g}")
    if p.get("shape_error") is not None:
        parts.append(f"shape error {p['shape_error']:.2e}")
    if p.get("holding"):
        parts.append("HOLD " + ",".join(p["holding"]))
    return "  ".join(parts)


class Progress:
    """One self-overwriting line on ``stream`` when it is a TTY; nothing otherwise. Written
    through a :class:`TerminalWriter` (give the launcher the same one: one order of lines),
    so a paused terminal never blocks the caller."""

    def __init__(self, stream: TextIO | TerminalWriter) -> None:
        self.stream = stream if isinstance(stream, TerminalWriter) else TerminalWriter(stream)
        self.enabled = self.stream.isatty()
        self.stop = StopFlag()
        self._shown = False

    @contextmanager
    def signals(self) -> Iterator[StopFlag]:
        """SIGINT/SIGTERM set :attr:`stop` inside the block."""
        with stop_on_signals(self.stop) as stop:
            yield stop

    def show(self, p: dict[str, Any]) -> None:
        if self.enabled:
            self.stream.write("\r" + format_progress(p)[:200] + "\033[K")
            self._shown = True

    def clear(self) -> None:
        if self.enabled and self._shown:
            self.stream.write("\r\033[K")
            self._shown = False
