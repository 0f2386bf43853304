"""The E4 study (python -m studies.e4): its computation on a short run, its command line, and
its figures are not blank."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib import image
from matplotlib.figure import Figure

import shapeform as sf
from studies.e4.cli import main as cli_main
from studies.e4.plots import write_figures
from studies.e4.study import E4Case, E4Study, run_study
from tests.helpers import REPO

SCENARIO = REPO / "scenarios" / "paper-e4.toml"
TARGETS = {"near": (2.3, 0.5), "far": (20.0, 15.0)}


@pytest.fixture(scope="module")
def study() -> E4Study:
    scenario = sf.load(SCENARIO).scenario
    cases = [E4Case("unit", math.inf), E4Case("paper", math.inf)]
    return run_study(scenario, TARGETS, cases=cases, duration=1.0, samples=201, max_doublings=2)


def _not_blank(path: Path) -> None:
    pixels = image.imread(path)[..., :3]
    assert pixels.shape[0] > 300 and pixels.shape[1] > 300, f"{path.name}: {pixels.shape}"
    ink = np.mean(np.any(pixels < 0.9, axis=2))  # share of pixels that are not (near) white
    colour = np.mean(np.ptp(pixels, axis=2) > 0.2)  # share of clearly coloured pixels (the curves)
    assert 0.01 < ink < 0.6, f"{path.name}: {ink:.3f} of the pixels are inked"
    assert colour > 0.002, f"{path.name}: only {colour:.4f} of the pixels are coloured"
    assert float(np.std(pixels)) > 0.05


def test_study_numbers_are_consistent(study: E4Study) -> None:
    summary = study.summary()
    free = summary["cases"]["unit-free"]["runs"]
    v, c = free["varying"], free["optimal-constant"]
    assert v["t_conv"] is not None and c["t_conv"] is not None
    assert v["cost_J"] < c["cost_J"]  # the claim J_v < J_c(s_c*) holds
    assert c["final_scale"] == pytest.approx(
        5.0833333333, rel=1e-9
    )  # s_c* = (r0 . Sbar) / |Sbar|^2
    # Equilateral around the centroid (7/3, 0.5), target 3 cm off it: det I = 81 / (16 sigma^4 s^2).
    sigma = math.radians(1.0)
    expected = 81.0 / (16.0 * sigma**4 * v["final_scale"] ** 2)
    assert v["det_I_final"]["near"] == pytest.approx(expected, rel=0.01)
    # "paper" only reparametrises time without a speed limit: the same path, ~1e4 x faster.
    paper = summary["cases"]["paper-free"]["runs"]["varying"]
    assert paper["final_scale"] == pytest.approx(v["final_scale"], rel=1e-6)
    assert paper["t_conv"] < 1e-3 * v["t_conv"]
    by_key = {(comp["case"], comp["axis"]): comp for comp in summary["comparisons"]}
    unit_path, paper_path = by_key[("unit-free", "path")], by_key[("paper-free", "path")]
    # 201 samples per run resolve the path fraction to a few per cent (2001: to 0.1 %).
    assert paper_path["dos_theta"] == pytest.approx(unit_path["dos_theta"], abs=0.05)
    assert paper_path["det_i"]["near"] == pytest.approx(unit_path["det_i"]["near"], abs=0.05)
    # The shrinking varying formation gains det I on the near target and loses on the far one.
    assert by_key[("unit-free", "time")]["det_i"]["near"] > 0.9
    assert by_key[("unit-free", "time")]["det_i"]["far"] < 0.1
    json.dumps(summary, allow_nan=False)


def test_figures_are_written_and_not_blank(study: E4Study, tmp_path: Path) -> None:
    written = write_figures(study, tmp_path)
    assert sorted(p.name for p in written) == sorted(
        ["e4-unit-free.png", "e4-paper-free.png", "e4-paths.png"]
    )
    for path in written:
        _not_blank(path)


def test_command_writes_summary_and_figures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "e4"
    code = cli_main(
        [
            str(SCENARIO),
            "--out",
            str(out),
            "--duration",
            "1",
            "--samples",
            "61",
            "--max-doublings",
            "1",
            "--cases",
            "paper-sat2",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "paper-sat2" in text and "DOS_Th" in text
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["cases"]) == {"paper-sat2"}
    assert summary["cases"]["paper-sat2"]["max_speed"] == 2.0
    assert summary["targets"]["near"] == [2.3, 0.5]
    assert sorted(p.name for p in out.glob("e4-*.png")) == ["e4-paper-sat2.png", "e4-paths.png"]


def test_command_refuses_a_bad_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main([str(tmp_path / "missing.toml"), "--out", str(tmp_path)]) == 2
    assert "no such scenario file" in capsys.readouterr().err
    assert (
        cli_main(
            [
                str(REPO / "scenarios" / "paper-e1.toml"),
                "--out",
                str(tmp_path),
                "--near",
                "1,1",
            ]
        )
        == 2
    )
    assert "E4 needs a 3-agent scenario" in capsys.readouterr().err
    assert cli_main([str(SCENARIO), "--out", str(tmp_path), "--cases", "unit-sat9"]) == 2
    assert "known: unit-free, paper-free, unit-sat2, paper-sat2" in capsys.readouterr().err


def test_figures_draw_the_study(
    study: E4Study, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """What is drawn: the route figure has every agent's route of both laws through the
    study's positions; each case figure has a DOS and a det I panel per target, on both
    axes, each with both laws' curves on a log scale (before: only "not blank")."""
    import matplotlib.pyplot as plt

    from studies.e4 import plots as e4_plots

    kept: list[Figure] = []
    close = plt.close  # e4_plots.plt is pyplot: patched below, so the real one kept here
    monkeypatch.setattr(e4_plots.plt, "close", kept.append)  # keep each figure to inspect
    try:
        write_figures(study, tmp_path)
        titles = [fig.axes[0].get_title() for fig in kept]
        routes = kept[[i for i, t in enumerate(titles) if t.startswith("E4 routes")][0]]
        ax = routes.axes[0]
        case = next(iter(study.runs))
        for run in study.runs[case].values():
            for i in range(run.z.shape[1]):
                assert any(
                    np.array_equal(line.get_xdata(), run.z[:, i, 0])
                    and np.array_equal(line.get_ydata(), run.z[:, i, 1])
                    for line in ax.get_lines()
                ), (case, i)
        cases = [fig for fig in kept if fig is not routes]
        assert len(cases) == len(study.cases)
        for fig in cases:
            assert len(fig.axes) == 2 * (1 + len(study.targets))
            for panel in fig.axes:
                assert panel.get_yscale() == "log"
                labels = [str(line.get_label()) for line in panel.get_lines()]
                assert any("varying" in label for label in labels), labels
                assert any("constant" in label for label in labels), labels
            assert {a.get_title() for a in fig.axes} >= {"DOS to the equilateral shape"}
    finally:
        for fig in kept:
            close(fig)
