"""Enumeration of minimally rigid graphs against independent counts.

Three independent checks of :func:`studies.rigidity.laman.laman_graphs` (Henneberg closure):
1. a brute force over every ``(2n-3)``-edge subset of ``K_n`` with the generic rank test
   (rank ``2n - 3`` at a random configuration);
2. Laman's count condition (Laman 1970, Pollaczek-Geiringer 1927): ``m = 2n - 3`` and every
   ``k >= 2`` agents span at most ``2k - 3`` edges;
3. the number of isomorphism classes against OEIS A227117 ("Number of minimally rigid
   graphs in 2D on n vertices": 1, 1, 1, 1, 3, 13, 70, ... for n = 1, 2, ...).
Labelled counts found: 1, 6, 100, 3355 for n = 3..6 (n = 5: the 120 seven-edge subsets of
K_5 less the 20 that hold a K_4 and leave the fifth agent one edge).
"""

from __future__ import annotations

from itertools import combinations, permutations

import numpy as np
import pytest
from shapeform.formation import GraphError, build_graph
from shapeform.formation.graph import rigidity_rank

from studies.rigidity.laman import (
    canonical,
    complement_size,
    henneberg_sample,
    laman_graphs,
)

LABELLED = {3: 1, 4: 6, 5: 100, 6: 3355}
A227117 = {3: 1, 4: 1, 5: 3, 6: 13}


def _brute_force(n: int) -> set[tuple[tuple[int, int], ...]]:
    pairs = list(combinations(range(n), 2))
    return {
        s
        for s in combinations(pairs, 2 * n - 3)
        if rigidity_rank(n, np.array(s), seed=n) == 2 * n - 3
    }


def _laman_counts_hold(n: int, graph: tuple[tuple[int, int], ...]) -> bool:
    if len(graph) != 2 * n - 3:
        return False
    for k in range(2, n + 1):
        for subset in combinations(range(n), k):
            inside = set(subset)
            if sum(a in inside and b in inside for a, b in graph) > 2 * k - 3:
                return False
    return True


def _isomorphism_classes(n: int, graphs: list[tuple[tuple[int, int], ...]]) -> int:
    perms = np.array(list(permutations(range(n))))
    iu = np.triu_indices(n, 1)
    weights = 1 << np.arange(len(iu[0]), dtype=np.int64)
    keys = set()
    for g in graphs:
        adj = np.zeros((n, n), dtype=np.int64)
        for a, b in g:
            adj[a, b] = adj[b, a] = 1
        relabelled = adj[perms[:, :, None], perms[:, None, :]]  # (n!, n, n)
        keys.add(int(np.min(relabelled[:, iu[0], iu[1]] @ weights)))
    return len(keys)


@pytest.mark.parametrize("n", [3, 4, 5, 6])
def test_enumeration_equals_brute_force_rank_test(n: int) -> None:
    graphs = laman_graphs(n)
    assert len(graphs) == LABELLED[n]
    assert len(set(graphs)) == len(graphs)
    assert set(graphs) == _brute_force(n)


@pytest.mark.parametrize("n", [4, 5, 6])
def test_every_enumerated_graph_satisfies_lamans_counts(n: int) -> None:
    assert all(_laman_counts_hold(n, g) for g in laman_graphs(n))


@pytest.mark.parametrize("n", [3, 4, 5, 6])
def test_isomorphism_classes_match_oeis_a227117(n: int) -> None:
    assert _isomorphism_classes(n, laman_graphs(n)) == A227117[n]


def test_complement_sizes_for_small_n() -> None:
    # n = 4 and 5: every minimally rigid graph has the same |G'| (no topology to compare);
    # n = 6 is the first with a choice, 5 or 6 - the paper's six-agent experiment.
    assert {complement_size(4, g) for g in laman_graphs(4)} == {1}
    assert {complement_size(5, g) for g in laman_graphs(5)} == {3}
    sizes = [complement_size(6, g) for g in laman_graphs(6)]
    assert (sizes.count(5), sizes.count(6)) == (540, 2815)


@pytest.mark.parametrize("n", [6, 9])
def test_complement_size_equals_the_graph_complement(n: int) -> None:
    for g in henneberg_sample(n, 30, np.random.default_rng(n)):
        assert complement_size(n, g) == build_graph(n, [list(e) for e in g]).complement.shape[0]


def test_henneberg_sample_is_distinct_minimally_rigid_and_seeded() -> None:
    a = henneberg_sample(8, 200, np.random.default_rng(1))
    b = henneberg_sample(8, 200, np.random.default_rng(1))
    assert a == b and len(a) == 200 and len(set(a)) == 200
    assert all(g == canonical(g) for g in a)
    for g in a[:50]:
        build_graph(8, [list(e) for e in g])  # raises unless minimally rigid


def test_enumeration_bounds_are_named() -> None:
    with pytest.raises(GraphError, match=r"3 <= n <= 7 agents, found 8"):
        laman_graphs(8)
