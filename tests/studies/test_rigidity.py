"""`python -m studies.rigidity rigid|topology|page` (issue 21): small runs end to end, the
statistics against brute force, the counterexamples' scenario files reproducing their J with
the public API (``shapeform.simulate``, i.e. ``shapeform simulate FILE --json``)."""

from __future__ import annotations

from itertools import product
from pathlib import Path

import numpy as np
import pytest

import shapeform as sf
from studies.rigidity import cli
from studies.rigidity.data import read_csv, read_json
from studies.rigidity.stats import (
    MARGIN,
    bootstrap_ci,
    pair_counts,
    spearman,
    strongest_counterexample,
)

TOPOLOGY = ["--sizes", "7", "--instances", "2", "--samples", "40", "--duration", "8"]
RIGID = ["--sizes", "6", "--seeds", "2", "--extras", "1,3", "--duration", "8"]


def _study(tmp: Path, kind: str, args: list[str], *, workers: int = 1) -> Path:
    out = tmp / "data"
    argv = [kind, "--out", str(out), "--page", str(tmp / "PAGE.md")]
    assert cli.main([*argv, *args, "--workers", str(workers)]) == 0
    return out


@pytest.fixture(scope="module")
def topology(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _study(tmp_path_factory.mktemp("topology"), "topology", TOPOLOGY)


def test_topology_study_writes_data_page_and_reproducible_scenarios(topology: Path) -> None:
    report = read_json(topology / "topology.json")
    rows = read_csv(topology / "topology-runs.csv.gz")
    assert len(rows) == 2 * 40 and {r["n"] for r in rows} == {7}
    assert report["per_n"]["7"]["runs"] == 80 and len(report["graphs"]["7"]) == 40
    assert (topology.parent / "PAGE.md").read_text().startswith("# Rigid graphs")
    for name in ("topology-j-vs-gprime.png", "topology-rho.png"):
        assert (topology / name).stat().st_size > 1000
    assert report["checked"]
    for checked in report["checked"]:  # the ODE of `shapeform simulate FILE --json`
        for role in ("fewer", "more"):
            path = topology / "counterexamples" / f"n7-i{checked['instance']}-{role}.toml"
            metrics = sf.simulate(sf.load(path)).metrics
            assert metrics["cost_J"] == pytest.approx(checked["ode"][role], rel=1e-9)
            assert metrics["cost_J"] == pytest.approx(checked[role]["cost_J"], rel=1e-3)


def test_the_same_seed_gives_the_same_data_with_two_workers(topology: Path, tmp_path: Path) -> None:
    again = _study(tmp_path, "topology", TOPOLOGY, workers=2)
    assert (again / "topology-runs.csv.gz").read_bytes() == (
        topology / "topology-runs.csv.gz"
    ).read_bytes()


def test_page_regenerates_from_the_data_alone(topology: Path) -> None:
    page = topology.parent / "PAGE.md"
    before = page.read_text()
    page.unlink()
    assert cli.main(["page", "--out", str(topology), "--page", str(page)]) == 0
    assert page.read_text() == before


def test_rigid_study_end_to_end(tmp_path: Path) -> None:
    out = _study(tmp_path, "rigid", RIGID)
    rows = read_csv(out / "rigid-runs.csv")
    assert len(rows) == 2 * 3 * 3  # instances x k in {0, 1, 3} x intact/edge/agent
    report = read_json(out / "rigid.json")
    assert [s["extra"] for s in report["summary"]] == [0, 1, 3]
    assert all(c["rel_diff"] < 1e-3 for c in report["crosscheck"])
    minimal_edge_lost = [r for r in rows if r["extra"] == 0 and r["kind"] == "edge-lost"]
    assert not any(r["rigid_after"] for r in minimal_edge_lost)  # a minimal graph less an edge
    assert "## 1. Beyond minimally rigid graphs" in (tmp_path / "PAGE.md").read_text()


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["topology", "--sizes", "13"], r"--sizes: expected integers in 4..12"),
        (["topology", "--sizes", "6,7", "--instances", "1,2,3"], r"--instances: expected 1 or 2"),
        (["rigid", "--loss-time", "90"], r"--loss-time: expected 0 < s < --duration \(60\)"),
        (["topology", "--workers", "0"], r"--workers: expected 1..64"),
        (["page", "--out", "/nonexistent-study"], r"no topology.json or rigid.json"),
    ],
)
def test_bad_flags_exit_2_naming_the_flag(args, match, capsys, tmp_path: Path) -> None:
    argv = list(args)
    if args[0] != "page":
        argv += ["--out", str(tmp_path / "d"), "--page", str(tmp_path / "P.md")]
    assert cli.main(argv) == 2
    import re

    assert re.search(match, capsys.readouterr().err)


def _brute(g: np.ndarray, j: np.ndarray) -> dict[str, int]:
    out = {"comparable": 0, "concordant": 0, "counterexamples": 0, "robust": 0}
    for a, b in product(range(len(g)), repeat=2):
        if g[a] < g[b]:
            out["comparable"] += 1
            out["concordant"] += int(j[a] < j[b])
            out["counterexamples"] += int(j[a] > j[b])
            out["robust"] += int(j[a] > (1 + MARGIN) * j[b])
    return out


@pytest.mark.parametrize("seed", range(5))
def test_pair_counts_and_strongest_counterexample_equal_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = rng.integers(3, 7, size=60)
    j = np.round(rng.lognormal(size=60), 1)  # rounded: ties happen
    assert pair_counts(g, j) == _brute(g, j)
    best = strongest_counterexample(g, j)
    ratios = [(j[a] / j[b], a, b) for a, b in product(range(60), repeat=2) if g[a] < g[b]]
    top = max(ratios)
    assert best is not None and best[2] == pytest.approx(top[0])
    assert g[best[0]] < g[best[1]] and j[best[0]] / j[best[1]] == pytest.approx(top[0])


def test_spearman_and_bootstrap() -> None:
    x = np.arange(10.0)
    assert spearman(x, x**3) == pytest.approx(1.0)
    assert spearman(x, -x) == pytest.approx(-1.0)
    assert spearman(np.ones(5), x[:5]) is None
    ci = bootstrap_ci(np.linspace(0, 1, 50), np.random.default_rng(0))
    assert ci is not None
    lo, hi = ci
    assert lo < 0.5 < hi and hi - lo < 0.3
