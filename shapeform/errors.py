"""The root of every exception shapeform raises on purpose: :class:`ShapeformError`.

Each package derives its own base from it (``FormationError``, ``ProtocolError``,
``ScenarioError``, ``AgentError``, ``CoordinatorError``, ``LocalizerError``,
``BridgeError``, ``RecorderError``, ``AnalysisError``, ``BusError``), and the subclasses
that mean bad input also derive from ``ValueError``. The CLI (``shapeform.cli.main``)
catches this one type, in one place, and turns it into one line on stderr and exit code 2
for bad input, 1 for a run that failed (a bus that cannot be reached, a launch, a peer).

This module imports nothing, on purpose: it sits below every package, ``formation``
(numpy, scipy and the standard library only) and ``protocols`` (msgspec and the standard
library only) included, so that importing it never drags in anything else.
"""

__all__ = ["ShapeformError", "UsageError", "exit_code"]


class ShapeformError(Exception):
    """Base class of every error shapeform raises for bad input or a failed run.

    ``str(exc)`` is one line that names the file, key or flag and says what was expected
    and what was found; the CLI prints it after ``shapeform: error:`` and exits 2 when the
    error is also a ``ValueError`` (bad input), 1 otherwise.
    """


class UsageError(ShapeformError, ValueError):
    """A command-line value that argparse cannot check alone (``--scales``, ``--speed``,
    ``--plot``): the message names the flag."""


def exit_code(exc: BaseException) -> int:
    """The CLI's exit code for ``exc``: 2 for bad input (a ShapeformError that is also a
    ValueError, or an OSError on a path the user gave), 1 for a run that failed (a bus that
    cannot be reached, a child that cannot be launched, a peer gone)."""
    if isinstance(exc, ShapeformError) and not isinstance(exc, ValueError):
        return 1
    return 2
