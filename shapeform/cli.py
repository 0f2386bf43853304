"""The `shapeform` command line: one subcommand per module in `shapeform.commands`.

Each command module defines ``register(subparsers) -> None``; the parser it adds sets
``func`` (``(argparse.Namespace) -> int``). Argument parsing happens only here and in
those modules; processes receive typed configs.

One exception type is caught here and nowhere else for that purpose: a
:class:`shapeform.errors.ShapeformError` that escapes a command becomes one line on stderr
(``shapeform: error: ...``, naming the file, key or flag) and exit code 2 when it is bad
input (also a ``ValueError``), 1 when the run itself failed (bus, launch, peer).
"""

from __future__ import annotations

import argparse
import faulthandler
import importlib
import os
import sys

from shapeform.errors import ShapeformError, exit_code
from shapeform.runtime import logs
from shapeform.runtime.lifecycle import DUMP_SIGNAL

__all__ = [
    "main",
    "build_parser",
    "COMMAND_MODULES",
    "OFF_CONTROL_PATH",
    "SERVICE_NICE_ENV",
    "DUMP_SIGNAL",
    "error_line",
]

#: Command modules under ``shapeform.commands``, in the order `--help` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "simulate",
    "demo",
    "localize",
    "router",
    "agent",
    "coordinator",
    "localizer",
    "bridge",
    "up",
    "record",
    "replay",
    "view",
    "analyze",
    "compose",
    "ping",
    "sitl",
)


#: Processes off the control path: no agent waits for them (docs/RELIABILITY.md). They run
#: at a lower CPU priority, so their start-up (about 1 s of imports) and their work never
#: starve the 50 Hz agents and coordinator on a small companion computer.
OFF_CONTROL_PATH = frozenset({"localizer", "record", "view"})
#: Their niceness increment (default 10; 0 keeps the launcher's priority).
SERVICE_NICE_ENV = "SHAPEFORM_SERVICE_NICE"


def _dump_stacks_on_signal() -> None:
    """Arm :data:`DUMP_SIGNAL`; a no-op when stderr is no file (``main`` called in-process
    with a captured stderr, as tests do)."""
    try:
        faulthandler.register(DUMP_SIGNAL, file=sys.stderr, all_threads=True)
    except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is an OSError
        pass


def yield_cpu(command: str | None) -> int:
    """Lower this process's priority if ``command`` is off the control path, before its
    imports; returns the increment applied. A bad value of ``SHAPEFORM_SERVICE_NICE``
    exits 2 with the variable named."""
    if command not in OFF_CONTROL_PATH:
        return 0
    text = os.environ.get(SERVICE_NICE_ENV, "10")
    try:
        increment = int(text)
    except ValueError:
        increment = -1
    if not 0 <= increment <= 19:
        print(
            f"shapeform: error: {SERVICE_NICE_ENV} must be an integer 0..19, found {text!r}",
            file=sys.stderr,
        )
        sys.exit(2)
    if increment:
        os.nice(increment)
    return increment


def build_parser(*, only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or of ``only`` (one name of :data:`COMMAND_MODULES`).

    ``only`` imports one command module instead of all of them: an agent process then
    loads neither the bridge (pymavlink) nor the analysis (mcap, plotting) code, which
    took about a third of its start-up and 20 MB of its RSS (docs/PERFORMANCE.md).
    """
    parser = argparse.ArgumentParser(
        prog="shapeform",
        description="Shape-only formation control for UAV teams (Huang, Yu, Wu).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES if only is None else (only,):
        module = importlib.import_module(f"shapeform.commands.{name}")
        module.register(sub)
    return parser


def error_line(exc: BaseException) -> str:
    """``exc`` as the one line the CLI prints: its lines joined with "; "."""
    parts = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return "; ".join(parts) or type(exc).__name__


def main(argv: list[str] | None = None) -> int:
    words = sys.argv[1:] if argv is None else argv
    first = words[0] if words else None
    _dump_stacks_on_signal()
    yield_cpu(first)
    logs.configure(background=argv is None)  # a process: stderr never blocks a log call
    parser = build_parser(only=first if first in COMMAND_MODULES else None)
    args = parser.parse_args(words)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130
    except ShapeformError as exc:  # one line; 2 for bad input, 1 otherwise (docs: exit codes)
        print(f"shapeform: error: {error_line(exc)}", file=sys.stderr)
        return exit_code(exc)


if __name__ == "__main__":
    sys.exit(main())
