"""Minimally rigid graphs on labelled agents: enumeration, seeded samples, complement sizes.

For the paper's topology conjecture (its §7.2 and conclusion: "the underlying topology with
a smaller number of triangular complement edges may always cost less"), tested by
``python -m studies.rigidity topology`` (docs/RIGIDITY.md).

* :func:`laman_graphs` lists every labelled minimally rigid (Laman) graph on ``n`` agents
  by Henneberg's theorem: each one on ``n`` vertices is a type I move (a new vertex joined
  to two others) or a type II move (an edge ``(a, b)`` split by a new vertex also joined to
  a third ``c``) applied to one on ``n - 1`` vertices (Henneberg 1911; Laman 1970). The new
  vertex takes every label in turn, so labelled graphs are produced, each once after
  de-duplication. Counted: 1, 6, 100, 3355 for n = 3..6, checked in tests/studies/test_laman.py
  against a brute-force rank test of every edge subset and against OEIS A227117 up to
  isomorphism.
* :func:`henneberg_sample` draws distinct labelled graphs beyond that (n >= 7), each a random
  Henneberg construction (``formation.graph.henneberg_graph``) under a random relabelling.

A graph here is a tuple of sorted pairs ``(a, b)``, ``a < b``, 0-based, itself sorted.
"""

from __future__ import annotations

from collections.abc import Iterable
from itertools import combinations

import numpy as np
from shapeform.formation import GraphError, henneberg_graph

__all__ = [
    "Graph",
    "MAX_ENUMERATED",
    "canonical",
    "laman_graphs",
    "henneberg_sample",
    "complement_size",
]

Graph = tuple[tuple[int, int], ...]
#: Largest ``n`` :func:`laman_graphs` enumerates (n = 7 already has 213,222 labelled graphs).
MAX_ENUMERATED = 7


def canonical(edges: Iterable[Iterable[int]]) -> Graph:
    """The sorted tuple of sorted pairs: one spelling per labelled graph."""
    return tuple(sorted((min(a, b), max(a, b)) for a, b in (tuple(e) for e in edges)))


def _extensions(graph: Graph, size: int, v: int) -> Iterable[Graph]:
    """Every Henneberg move adding vertex ``v`` to ``graph`` (on the other ``size - 1`` labels)."""
    shift = [i if i < v else i + 1 for i in range(size - 1)]
    old = [(shift[a], shift[b]) for a, b in graph]
    others = [u for u in range(size) if u != v]
    for a, b in combinations(others, 2):  # type I
        yield canonical([*old, (a, v), (b, v)])
    for k, (a, b) in enumerate(old):  # type II: split (a, b), join a third vertex c
        rest = old[:k] + old[k + 1 :]
        for c in others:
            if c not in (a, b):
                yield canonical([*rest, (a, v), (b, v), (c, v)])


def laman_graphs(n: int) -> list[Graph]:
    """Every labelled minimally rigid graph on agents ``0..n-1``, sorted (3 <= n <= 7)."""
    if not 3 <= n <= MAX_ENUMERATED:
        raise GraphError(
            f"enumeration covers 3 <= n <= {MAX_ENUMERATED} agents, found {n}; "
            "sample larger ones with henneberg_sample"
        )
    level: set[Graph] = {((0, 1),)}
    for size in range(3, n + 1):
        level = {h for g in level for v in range(size) for h in _extensions(g, size, v)}
    return sorted(level)


def henneberg_sample(
    n: int, count: int, rng: np.random.Generator, *, max_draws: int | None = None
) -> list[Graph]:
    """Up to ``count`` distinct labelled minimally rigid graphs on ``n`` agents, in draw order.

    Each draw is :func:`formation.graph.henneberg_graph` with a type II share drawn from
    ``U(0, 0.6)`` and the labels permuted at random; repeats are skipped. Stops after
    ``max_draws`` draws (default ``20 * count``).
    """
    seen: set[Graph] = set()
    out: list[Graph] = []
    for _ in range(max_draws if max_draws is not None else 20 * count):
        if len(out) >= count:
            break
        edges = henneberg_graph(n, rng, p_split=float(rng.uniform(0.0, 0.6)))
        perm = rng.permutation(n)
        g = canonical([(int(perm[a]), int(perm[b])) for a, b in edges])
        if g not in seen:
            seen.add(g)
            out.append(g)
    return out


def complement_size(n: int, graph: Iterable[Iterable[int]]) -> int:
    """``|G'|``: agent pairs at hop distance exactly 2 (DESIGN.md §1, triangular complement)."""
    adj: list[set[int]] = [set() for _ in range(n)]
    for a, b in graph:
        adj[a].add(b)
        adj[b].add(a)
    pairs = {
        (min(a, b), max(a, b))
        for v in range(n)
        for a, b in combinations(sorted(adj[v]), 2)
        if b not in adj[a]
    }
    return len(pairs)
