"""A local fleet from a ``with`` block: ``shapeform up`` as an object (DESIGN.md §2).

The plan, the start order, the waiting and the results are ``shapeform.commands.up``'s
(``plan_up``, ``started``, ``wait_up``, ``up_results``); the children are stopped by PID by
its ``shapeform.app.launcher.Launcher``.
"""

from __future__ import annotations

import io
import sys
from contextlib import ExitStack
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from shapeform.api.scenarios import ScenarioLike, ScenarioSpec, load, warn
from shapeform.errors import ShapeformError

if TYPE_CHECKING:
    from shapeform.app.launcher import Launcher
    from shapeform.app.observer import Observer
    from shapeform.app.plan import UpPlan

__all__ = ["Fleet", "FleetError", "up"]


class FleetError(ShapeformError, RuntimeError):
    """A :class:`Fleet` used outside its ``with`` block, or a scenario that would not reach
    its processes unchanged (another hash: they would refuse each other's messages)."""


class _Discard(io.TextIOBase):
    """The launcher's merged log stream when nothing is echoed (the logs stay in the run dir)."""

    def write(self, text: str) -> int:
        return len(text)


class Fleet:
    """A local fleet started by :func:`up`: every process of ``shapeform up`` (DESIGN.md §2).

    Entering the ``with`` block starts the router, the launcher's observer and the other
    processes; leaving it waits for the run to end (or stops it at once after an
    exception), stops every child by PID (SIGTERM, SIGKILL after ``grace``), writes
    ``metrics.json`` and ``trajectory.json`` into ``run_dir`` and sets ``metrics`` (the
    ``up --json`` object, with ``observed``), ``problem`` (why it ended early, or None) and
    ``t``, ``z``: the observed samples, (K+1,) s and (K+1, n, 2) m.
    """

    def __init__(self, plan: UpPlan, spec: ScenarioSpec, *, echo: bool = False) -> None:
        from shapeform.app.progress import Progress
        from shapeform.app.terminal import TerminalWriter

        self.plan, self.spec, self.run_dir = plan, spec, plan.run_dir
        # _Discard is a TextIOBase, not typing.TextIO: the launcher only writes and flushes
        self._out: TextIO = sys.stderr if echo else _Discard()  # type: ignore[assignment]
        self._progress: Progress = Progress(TerminalWriter(self._out))
        self._launcher: Launcher | None = None
        self._observer: Observer | None = None
        self._waited = False
        self._stack: Any = None
        self.problem: str | None = None
        self.metrics: dict[str, Any] | None = None
        self.t: np.ndarray | None = None
        self.z: np.ndarray | None = None

    def __enter__(self) -> Fleet:
        from shapeform.app.launcher import Launcher
        from shapeform.app.up import started

        stack = ExitStack()
        try:
            self._launcher = stack.enter_context(
                Launcher(
                    self.run_dir,
                    out=self._progress.stream,
                    grace_s=self.plan.grace,
                    before_line=self._progress.clear,
                )
            )
            self._observer = stack.enter_context(
                started(self.plan, self._launcher, stop=self._progress.stop)
            )
        except BaseException:
            stack.close()
            raise
        self._stack = stack
        return self

    @property
    def pids(self) -> dict[str, int]:
        """Name -> PID of every child started (restarted ones under their newest PID)."""
        return (
            {} if self._launcher is None else {c.spec.name: c.pid for c in self._launcher.children}
        )

    def progress(self) -> dict[str, Any]:
        """The progress line's figures: ``tick``, ``ticks``, ``scale``, ``shape_error``,
        ``holding``."""
        if self._observer is None:
            raise FleetError("the fleet is not running: use it in a with block")
        return self._observer.progress()

    def wait(self) -> str | None:
        """Until the coordinator and agents are done (bounded by the run's timeout); why it
        stopped early, or None."""
        from shapeform.app.up import wait_up

        if self._launcher is None or self._observer is None:
            raise FleetError("the fleet is not running: use it in a with block")
        if not self._waited:
            self._waited = True
            self.problem = wait_up(self.plan, self._launcher, self._observer, self._progress)
        return self.problem

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        from shapeform.app.launcher import PHASE_ROUTER
        from shapeform.app.up import up_results

        if self._launcher is None or self._observer is None:
            return  # __enter__ failed: it closed what it had opened
        try:
            if kind is None:
                self.wait()
            elif not self._waited:
                self.problem = f"stopped early: {kind.__name__}"
            self._launcher.stop_all(above=PHASE_ROUTER)
        finally:
            self._stack.close()
        self.metrics = up_results(self.plan, self._observer, self._launcher)
        self.t, self.z, _ = self._observer.samples()
        problems = [self.problem, *(self.metrics.get("vehicle_problems") or [])]
        for line in filter(None, problems):
            warn(f"up {self.spec.name}: {line} (logs in {self.run_dir})")

    def __repr__(self) -> str:
        state = (
            "done" if self.metrics is not None else "running" if self._launcher else "not started"
        )
        return f"<Fleet {self.spec.name!r} {state}, run dir {str(self.run_dir)!r}>"


def up(
    scenario: ScenarioLike,
    /,
    *,
    run_dir: str | Path | None = None,
    record: str | Path | None = None,
    fleet: str | None = None,
    secure: bool = False,
    tls: bool = False,
    mavlink: str | None = None,
    arm_and_fly: bool = False,
    timeout: float | None = None,
    grace: float = 5.0,
    restart: bool = False,
    agents_per_process: int = 1,
    echo: bool = False,
    **changes: Any,
) -> Fleet:
    """``shapeform up``: a :class:`Fleet` to use in a ``with`` block. ``changes`` edit the
    scenario (``mode="realtime"``, ``duration=5``, ...); the options are ``up``'s flags
    (``restart``: ``--restart on-failure``; ``agents_per_process``: K agents per process on
    one session, issue 20); ``echo`` copies the children's merged log to
    stderr (it is always in ``run_dir``). The scenario is written into ``run_dir`` and every
    child loads it with the overrides as flags: the same hash as the spec's."""
    from shapeform.app.plan import UpOptions, default_run_dir, plan_up

    spec = load(scenario, **changes)
    folder = Path(run_dir) if run_dir is not None else default_run_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{spec.name}.toml"
    path.write_text(spec.text, encoding="utf-8")
    options = UpOptions(
        scenario=path,
        overrides=spec.overrides,
        fleet=fleet,
        run_dir=folder,
        timeout=timeout,
        restart=restart,
        grace=float(grace),
        record=None if record is None else Path(record),
        mavlink=mavlink,
        agents_per_process=agents_per_process,
        arm_and_fly=arm_and_fly,
        secure=secure,
        tls=tls,
    )
    plan = plan_up(options)
    if plan.scenario.hash != spec.hash:  # the processes would refuse each other's messages
        raise FleetError(f"up: the written scenario has hash {plan.scenario.hash}, not {spec.hash}")
    return Fleet(plan, spec, echo=echo)
