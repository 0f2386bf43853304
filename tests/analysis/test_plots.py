"""`analyze --plot`: the PNG is written and is not blank (pixel statistics)."""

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
