"""Output files of the analysis (``--plot``, ``--csv``): checked before any work, written
whole or not at all.

A path that cannot be written (a directory in the way, a parent that is a file or not
writable, an unknown figure format) raises `AnalysisError` naming it before the recording
is even read; a write goes to a temporary file beside the target, renamed over it once
complete, so a failure (a full disk) never leaves half a file under the asked-for name.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Collection
from pathlib import Path

from shapeform.app.analysis.errors import AnalysisError

__all__ = ["writable_file", "writable_dir", "write_whole"]


def _creatable_dir(directory: Path, what: str) -> None:
    """``directory`` exists and is writable, or can be created under a writable ancestor."""
    probe = directory
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise AnalysisError(f"{what} {directory}: {probe} is not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise AnalysisError(f"{what} {directory}: directory {probe} is not writable")


def writable_file(path: Path, *, what: str, suffixes: Collection[str] | None = None) -> Path:
    """``path`` if a file can be written there (and its suffix is one of ``suffixes``);
    AnalysisError naming ``what`` (the flag) otherwise."""
    if suffixes is not None and path.suffix.lower() not in suffixes:
        known = ", ".join(sorted(suffixes))
        raise AnalysisError(
            f"{what} {path}: unknown figure format {path.suffix or '(no extension)'!r}; "
            f"use one of {known}"
        )
    if path.is_dir():
        raise AnalysisError(f"{what} {path}: is a directory; give a file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise AnalysisError(f"{what} {path}: the file exists and is not writable")
    _creatable_dir(path.parent if str(path.parent) else Path("."), what)
    return path


def writable_dir(path: Path, *, what: str) -> Path:
    """``path`` if it is (or can become) a writable directory; AnalysisError otherwise."""
    if path.exists() and not path.is_dir():
        raise AnalysisError(f"{what} {path}: exists and is not a directory")
    _creatable_dir(path, what)
    return path


def write_whole(path: Path, write: Callable[[Path], None], *, what: str) -> Path:
    """``write(tmp)`` to a temporary file beside ``path``, then rename it to ``path``.
    An OSError becomes AnalysisError naming ``what`` and ``path``; nothing is left behind."""
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        raise AnalysisError(f"{what} {path}: cannot write: {exc.strerror or exc}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return path
