"""What every study's command line shares: the one error line and the exit codes.

A :class:`shapeform.errors.ShapeformError` that escapes a study becomes one line on stderr
(``<prog>: error: ...``, naming the flag or file) and exit code 2 for bad input, 1 for a
run that failed (:func:`shapeform.errors.exit_code`), as the ``shapeform`` command does.
"""

from __future__ import annotations

import argparse
import sys

from shapeform.errors import ShapeformError, exit_code

__all__ = ["error_line", "run_command"]


def error_line(exc: BaseException) -> str:
    """``exc`` as one line: its lines joined with "; "."""
    parts = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return "; ".join(parts) or type(exc).__name__


def run_command(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse ``argv`` (None: ``sys.argv[1:]``) and run the parsed ``func``; its exit code."""
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130
    except ShapeformError as exc:
        print(f"{parser.prog}: error: {error_line(exc)}", file=sys.stderr)
        return exit_code(exc)
