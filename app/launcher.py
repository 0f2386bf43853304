"""Start, watch and stop the processes of one run on localhost (``shapeform up``).

A run is a list of :class:`ChildSpec`; the launcher starts them in ``phase`` order (the
router first, then the recorder, then services such as the bridge, then the coordinator
and agents), waits
for each spec's ``ready`` line, prefixes and merges every child's output (stdout and stderr)
onto one stream and into ``RUN_DIR/logs/<name>.log`` and ``RUN_DIR/up.log`` (with
wall-clock times), and stops them by PID: SIGTERM, then
SIGKILL after a grace period, in reverse phase order. Adding a process is one spec, e.g.::

    specs.append(ChildSpec("localizer", ("localizer", scenario_path, *common), phase=PHASE_SERVICE))

Children marked ``finishes`` end by themselves when the run is over (coordinator, agents);
the others (router, recorder, localizer, bridge) are stopped by the launcher afterwards.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Protocol, TextIO

from shapeform.app.terminal import TerminalWriter
from shapeform.runtime.lifecycle import DUMP_SIGNAL

from shapeform.errors import ShapeformError


class _Stop(Protocol):
    """What start_all asks of its stop flag (a threading.Event or a lifecycle.StopFlag)."""

    def is_set(self) -> bool: ...


__all__ = [
    "PHASE_ROUTER",
    "PHASE_RECORDER",
    "PHASE_SERVICE",
    "PHASE_FLEET",
    "ChildSpec",
    "Child",
    "Launcher",
    "LaunchError",
    "shapeform_argv",
    "RESTART_LIMIT",
]

#: Restarts per child name under ``up --restart on-failure``; the next crash ends the run.
RESTART_LIMIT = 5
#: How long a child's stack dump (runtime.lifecycle.DUMP_SIGNAL) may take before SIGKILL.
DUMP_WAIT_S = 0.5

PHASE_ROUTER = 0
PHASE_RECORDER = 1  # up before everything it records; stopped after everything it records
PHASE_SERVICE = 2  # localizer, bridge: up before the fleet starts ticking
PHASE_FLEET = 3  # coordinator and agents


class LaunchError(ShapeformError, RuntimeError):
    """A child could not be started or did not come up (the message names it)."""


def shapeform_argv(*args: str) -> list[str]:
    """``python -m shapeform ARGS...`` with this interpreter."""
    return [sys.executable, "-m", "shapeform", *args]


@dataclass(frozen=True)
class ChildSpec:
    """One child process of a run.

    ``args`` follow ``shapeform`` on the command line; ``env`` is added to the launcher's
    environment (credentials travel here as file paths, never in ``args``); ``ready`` is a
    regex that one output line must match before the next phase starts; ``finishes``: the
    child ends by itself at the end of the run; ``user`` is its bus identity (``--secure``).
    """

    name: str
    args: tuple[str, ...]
    phase: int = PHASE_FLEET
    env: Mapping[str, str] = field(default_factory=dict)
    ready: str | None = None
    ready_timeout_s: float = 30.0
    finishes: bool = False
    user: str | None = None


class Child:
    """A running child: its Popen, a log pump thread, and its ready event."""

    def __init__(
        self, spec: ChildSpec, proc: subprocess.Popen[str], sink: Callable[[str, str], None]
    ) -> None:
        self.spec = spec
        self.proc = proc
        self.pid = proc.pid
        self.ready = threading.Event()
        self.terminated_by_us = False
        self.replaced = (
            False  # restarted (``Launcher.restart_failed``): a newer Child stands for it
        )
        self._regex = re.compile(spec.ready) if spec.ready else None
        if self._regex is None:
            self.ready.set()
        self._sink = sink
        self._pump = threading.Thread(target=self._read, name=f"log-{spec.name}", daemon=True)
        self._pump.start()

    def _read(self) -> None:
        if self.proc.stdout is None:
            return
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            if self._regex is not None and not self.ready.is_set() and self._regex.search(line):
                self.ready.set()
            self._sink(self.spec.name, line)

    def poll(self) -> int | None:
        return self.proc.poll()

    def signal(self, signum: int) -> None:
        """Send ``signum`` to this child's PID (never to a name)."""
        if self.proc.poll() is None:
            try:
                os.kill(self.pid, signum)
            except ProcessLookupError:
                pass

    def join_logs(self, timeout: float = 2.0) -> None:
        self._pump.join(timeout)


class Launcher:
    """Runs a list of ChildSpecs; merges their logs; stops them by PID.

    ``out`` is the merged log stream (default stderr), written through a
    :class:`shapeform.app.terminal.TerminalWriter` (pass one to share it with the progress
    line): a terminal that stops taking lines never stops the log pumps, so no child ever
    blocks on a full pipe. ``before_line`` is called before each merged line is queued (the
    progress line uses it to clear itself).
    """

    def __init__(
        self,
        run_dir: Path,
        *,
        out: TextIO | TerminalWriter | None = None,
        grace_s: float = 5.0,
        before_line: Callable[[], None] | None = None,
    ) -> None:
        self.run_dir = Path(run_dir)
        self.log_dir = self.run_dir / "logs"
        self.log_dir.mkdir(parents=True, exist_ok=True)
        stream = out if out is not None else sys.stderr
        self.out = stream if isinstance(stream, TerminalWriter) else TerminalWriter(stream)
        self.grace_s = grace_s
        self.before_line = before_line
        self.children: list[Child] = []
        self._lock = threading.Lock()
        self._files: dict[str, TextIO] = {}
        self._merged = open(  # noqa: SIM115 (closed in close())
            self.run_dir / "up.log", "a", encoding="utf-8"
        )
        #: name -> how often ``restart_failed`` started it again.
        self.restarts: dict[str, int] = {}

    def _sink(self, name: str, line: str) -> None:
        with self._lock:
            f = self._files.get(name)
            if f is None:
                f = self._files[name] = open(  # noqa: SIM115
                    self.log_dir / f"{name}.log", "a", encoding="utf-8"
                )
            stamp = datetime.now().strftime("%H:%M:%S.%f")[:-3]
            f.write(f"{stamp} {line}\n")
            f.flush()
            text = f"[{name}] {line}"
            self._merged.write(f"{stamp} {text}\n")
            self._merged.flush()
            if self.before_line is not None:
                self.before_line()
            self.out.write(text + "\n")

    def note(self, line: str) -> None:
        """A launcher line in the merged log."""
        self._sink("up", line)

    def start(self, spec: ChildSpec) -> Child:
        """Start one child (own process group, stdin closed, stdout+stderr piped to the log)."""
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **spec.env}
        try:
            proc = subprocess.Popen(
                shapeform_argv(*spec.args),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                env=env,
                start_new_session=True,
            )
        except OSError as exc:
            raise LaunchError(f"cannot start {spec.name}: {exc}") from None
        child = Child(spec, proc, self._sink)
        self.children.append(child)
        self.note(f"started {spec.name} (pid {child.pid})")
        return child

    def start_all(self, specs: Sequence[ChildSpec], *, stop: _Stop | None = None) -> None:
        """Start every spec, phase by phase; each phase's ready lines are awaited before the
        next."""
        for phase in sorted({s.phase for s in specs}):
            started = [self.start(s) for s in specs if s.phase == phase]
            for child in started:
                self._await_ready(child, stop)

    def _await_ready(self, child: Child, stop: _Stop | None) -> None:
        deadline = time.monotonic() + child.spec.ready_timeout_s
        while not child.ready.wait(0.05):
            if stop is not None and stop.is_set():
                raise LaunchError(f"interrupted while waiting for {child.spec.name}")
            code = child.poll()
            if code is not None:
                child.join_logs()
                raise LaunchError(f"{child.spec.name} exited with code {code} before it was ready")
            if time.monotonic() > deadline:
                raise LaunchError(
                    f"{child.spec.name} printed no line matching {child.spec.ready!r} "
                    f"within {child.spec.ready_timeout_s:.0f} s"
                )

    def failed(self, *, restart_limit: int | None = None) -> list[tuple[str, int]]:
        """Children that exited with a non-zero code the launcher did not cause. With
        ``restart_limit`` only those :meth:`restart_failed` will not start again (their
        restarts used up): one that died since its last call is restarted next time, not
        reported (a child dying while ``restart_failed`` runs must not end the run)."""
        out = []
        for c in self.children:
            code = c.poll()
            if (
                code not in (None, 0)
                and not c.terminated_by_us
                and not c.replaced
                and (restart_limit is None or self.restarts.get(c.spec.name, 0) >= restart_limit)
            ):
                out.append((c.spec.name, code))
        return out

    def restart_failed(self, *, limit: int = RESTART_LIMIT) -> list[str]:
        """Start again every child in :meth:`failed` (``up --restart on-failure``), at most
        ``limit`` times per name; returns the names restarted now. A restarted agent or
        coordinator resumes from the fleet's snapshot; clients reconnect to a restarted router."""
        out = []
        for c in list(self.children):
            code = c.poll()
            if code in (None, 0) or c.terminated_by_us or c.replaced:
                continue
            count = self.restarts.get(c.spec.name, 0)
            if count >= limit:
                continue
            self.restarts[c.spec.name] = count + 1
            c.replaced = True
            c.join_logs(0.5)
            self.note(
                f"{c.spec.name} (pid {c.pid}) exited with code {code}; restarting it "
                f"({count + 1}/{limit})"
            )
            self.start(c.spec)
            out.append(c.spec.name)
        return out

    def finishers_done(self) -> bool:
        """True when every child marked ``finishes`` has exited."""
        return all(
            c.poll() is not None for c in self.children if c.spec.finishes and not c.replaced
        )

    def stop_all(self, *, above: int = -1) -> None:
        """SIGTERM every running child of a phase > ``above`` (latest phase first), SIGKILL
        after ``grace_s``."""
        for phase in sorted(
            {c.spec.phase for c in self.children if c.spec.phase > above}, reverse=True
        ):
            group = [c for c in self.children if c.spec.phase == phase and c.poll() is None]
            for child in group:
                child.terminated_by_us = True
                child.signal(signal.SIGTERM)
            deadline = time.monotonic() + self.grace_s
            for child in group:
                try:
                    child.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    self.note(
                        f"{child.spec.name} (pid {child.pid}) ignored SIGTERM for "
                        f"{self.grace_s:.0f} s; its threads' stacks follow in its log; killing it"
                    )
                    child.signal(DUMP_SIGNAL)  # faulthandler in shapeform.cli: where it hangs
                    try:
                        child.proc.wait(timeout=DUMP_WAIT_S)
                    except subprocess.TimeoutExpired:
                        pass
                    child.signal(signal.SIGKILL)
                    child.proc.wait(timeout=10)

    def exit_codes(self) -> dict[str, int | None]:
        return {c.spec.name: c.poll() for c in self.children}

    def close(self) -> None:
        """Stop what still runs, then close the log files."""
        self.stop_all()
        for c in self.children:
            c.join_logs()
            if c.proc.stdout is not None:
                c.proc.stdout.close()
        with self._lock:
            for f in self._files.values():
                f.close()
            self._merged.close()
        self.out.flush()

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
