"""The main job on the bundled default scenario, end to end (``shapeform demo``, ``make demo``).

1. :func:`app.up.run_up` with recording: router, coordinator and one process per agent over
   Zenoh, every bus sample into ``<run_dir>/run.mcap``;
2. ``analyze`` of that recording: the metrics again from the file, a figure and CSV;
3. the in-process reference with the optimal constant scale, for the paper's comparison.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from shapeform.app.analysis import Analysis, analyze_run, load_recording
from shapeform.app.plan import UpOptions, default_run_dir
from shapeform.app.reference import reference_run
from shapeform.app.up import UpOutcome, exit_code_of, run_up
from shapeform.scenario import load_scenario, resolve_scenario

__all__ = ["DEFAULT_SCENARIO", "DemoResult", "run_demo"]

#: The bundled default scenario (by name: ``shapeform.scenario.resolve_scenario``): the
#: paper's Table 1 set-up.
DEFAULT_SCENARIO = "paper-e1"


@dataclass(frozen=True)
class DemoResult:
    """What the demo made: the run, its analysis, the constant-scale reference, the files."""

    outcome: UpOutcome
    analysis: Analysis | None  # None when the run failed
    constant: dict[str, Any] | None  # the optimal-constant-scale reference's metrics
    recording: Path
    figure: Path | None
    csv: tuple[Path, ...]

    @property
    def exit_code(self) -> int:
        return exit_code_of(self.outcome)


def run_demo(
    scenario: str = DEFAULT_SCENARIO,
    *,
    run_dir: Path | None = None,
    mode: str = "lockstep",
    duration: float | None = None,
    foxglove: str | None = None,
    terminal: TextIO,
) -> DemoResult:
    """Run, record, analyse and plot ``scenario`` (a file or a bundled name)."""
    folder = run_dir or default_run_dir()
    overrides: dict[str, Any] = {"mode": mode}
    if duration is not None:
        overrides["duration"] = duration
    recording = folder / "run.mcap"
    options = UpOptions(
        scenario=resolve_scenario(scenario), overrides=overrides, run_dir=folder,
        record=recording, foxglove=foxglove,
    )  # fmt: skip
    outcome = run_up(options, terminal=terminal)
    if exit_code_of(outcome) != 0:
        return DemoResult(outcome, None, None, recording, None, ())
    analysis = analyze_run(load_recording(recording))
    constant_overrides = {k: v for k, v in overrides.items() if k == "duration"}
    constant = reference_run(
        load_scenario(scenario, overrides={**constant_overrides, "scale": "optimal-constant"})
    )[2]
    from shapeform.app.analysis.export import write_csv  # matplotlib: only to draw
    from shapeform.app.analysis.plots import plot_run

    figure = plot_run(analysis, folder / "run.png")
    csv = tuple(write_csv(analysis, folder / "csv"))
    return DemoResult(outcome, analysis, constant, recording, figure, csv)
