"""`analyze --plot`: the PNG is written, is not blank, and draws the recorded run."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib import image

from shapeform import cli
from tests.analysis.synthetic import euler_reference, write_synthetic
from tests.helpers import REPO

#: A figure of curves on white: at least this fraction of pixels is not white ...
MIN_INK = 0.02
#: ... and it has at least this many distinct colours (several agents, several panels).
MIN_COLOURS = 8


def _pixel_stats(path) -> tuple[float, int]:
    rgb = image.imread(str(path))[..., :3]
    ink = float(np.mean(np.any(rgb < 0.95, axis=-1)))
    colours = len(np.unique((rgb * 255).astype(np.uint8).reshape(-1, 3), axis=0))
    return ink, colours


@pytest.mark.parametrize("scenario", ["paper-e1", "paper-e4"])
def test_plot_is_written_and_not_blank(tmp_path, capsys, scenario):
    sc, traj = euler_reference(REPO / "scenarios" / f"{scenario}.toml", {"duration": 1.0})
    syn = write_synthetic(tmp_path / "run.mcap", sc, traj)
    out = tmp_path / "figs" / "run.png"
    assert cli.main(["analyze", str(syn.path), "--plot", str(out)]) == 0
    assert f"figure {out}" in capsys.readouterr().err
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ink, colours = _pixel_stats(out)
    assert ink > MIN_INK, ink
    assert colours >= MIN_COLOURS, colours
    height, width = image.imread(str(out)).shape[:2]
    assert width > height  # 2 x 2 or 2 x 3 panels, landscape


def _panel(fig, title: str):
    """The axes whose title starts with ``title``."""
    return next(ax for ax in fig.axes if ax.get_title().startswith(title))


@pytest.mark.parametrize("scenario", ["paper-e1", "paper-e4"])
def test_the_figure_draws_the_recorded_run(tmp_path, scenario):
    """What is drawn, not only that something is: one trajectory line per agent through
    the recorded positions, the initial and final formations edge by edge, axis ranges that
    hold the data, the scale and the cost from the analysis, the target panels."""
    import matplotlib.pyplot as plt
    from shapeform.app.analysis import analyze_run, load_recording
    from shapeform.app.analysis.plots import figure_of

    sc, traj = euler_reference(REPO / "scenarios" / f"{scenario}.toml", {"duration": 1.0})
    analysis = analyze_run(load_recording(write_synthetic(tmp_path / "r.mcap", sc, traj).path))
    fig = figure_of(analysis)
    try:
        ax = _panel(fig, "trajectories and formations")
        agents = [line for line in ax.get_lines() if line.get_label().startswith("agent ")]
        assert [line.get_label() for line in agents] == [f"agent {i}" for i in range(1, sc.n + 1)]
        for i, line in enumerate(agents):
            np.testing.assert_array_equal(line.get_xdata(), traj.z[:, i, 0])
            np.testing.assert_array_equal(line.get_ydata(), traj.z[:, i, 1])
        edges = [line for line in ax.get_lines() if line.get_color() in ("grey", "black")]
        assert len(edges) == 2 * sc.graph.m  # initial (dotted) and final (solid), per edge
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        assert x0 <= traj.z[..., 0].min() and traj.z[..., 0].max() <= x1
        assert y0 <= traj.z[..., 1].min() and traj.z[..., 1].max() <= y1
        scale = _panel(fig, "scale against time")
        law_line = next(line for line in scale.get_lines() if "Theta" in line.get_label())
        np.testing.assert_allclose(law_line.get_ydata(), analysis.trajectory.scale)
        assert _panel(fig, "mismatch to the shape").get_yscale() == "log"
        cost = _panel(fig, "cumulative cost")
        assert f"J = {analysis.metrics['cost_J']:.4g}" in cost.get_title()
        assert cost.get_lines()[0].get_xdata()[-1] == pytest.approx(analysis.t[-1])
        titles = {a.get_title() for a in fig.axes}
        has_target = sc.target is not None
        assert ("Fisher information det I" in titles) == has_target
        assert ("target error" in titles) == has_target
        if has_target:
            assert any(line.get_label() == "target" for line in ax.get_lines())
    finally:
        plt.close(fig)
