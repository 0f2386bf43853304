"""Batched Euler runs of the varying-scale law over many graphs on the same agents.

``python -m studies.rigidity topology`` (docs/RIGIDITY.md) runs every minimally rigid graph on ``n``
agents from one initial geometry to one shape: thousands of runs of a few agents each.
One :class:`formation.control.FormationLaw` per graph spends ~100 us a tick in small
sparse-matrix calls, so here the same Euler law (:func:`formation.simulate.simulate_euler`)
is evaluated for all graphs at once on the *all-pairs frame*: pair ``p = (a, b)``, ``a < b``,
of the ``n`` agents, ``P = n(n-1)/2`` pairs, edges oriented ``a -> b``. Each graph's
``D_hat`` is built by :func:`formation.scales.shape_matrix_d_hat` (the one construction)
and embedded in a dense ``(P, P)`` block; a graph's edges and complement are masks over the
pairs. The weights are :meth:`formation.laws.VaryingScaleOperator.weights` written for a
batch (DESIGN.md §1): ``w = [d; 0] - (c/s_D)(D + D^T) r_hat + (c s_N/s_D^2) D^T S_hat``
(``"unit"``), times ``s_D^2`` (``"paper"``) or over ``|r|`` (``"size-free"``).
tests/studies/test_batch.py checks the runs against ``simulate_euler`` with one
``FormationLaw`` per graph. Metrics follow :mod:`formation.metrics`: ``J`` a left Riemann
sum of ``L = |R^T (r - s* Sbar)|^2``, the shape error ``|r - s Sbar| / |r|`` at the best-fit
scale, ``time_to_converge`` the first sample after which it stays below the tolerance.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import Any

import numpy as np
from shapeform.formation import FormationError, build_graph
from shapeform.formation.laws import check_normalization
from shapeform.formation.metrics import CONVERGED_TOL
from shapeform.formation.scales import shape_matrix_d_hat
from shapeform.formation.shapes import shape_from_points, similarity_error

__all__ = ["INTEGRATORS", "PairFrame", "BatchResult", "simulate_batch"]

#: ``"euler"``: the lockstep law (``formation.simulate.simulate_euler``); ``"adaptive"``:
#: Heun's method with step-size control, for the continuous law's cost.
INTEGRATORS = ("euler", "adaptive")
#: Adaptive steps: the largest local position error accepted per step, m.
STEP_ATOL = 1e-5
#: Adaptive steps: at most this many per run (a stalled step size ends the run early).
MAX_STEPS = 1_000_000


@dataclass(frozen=True, eq=False)
class PairFrame:
    """The graphs of a batch on the all-pairs frame of ``n`` agents.

    pairs : (P, 2) ``[a, b]``, ``a < b``; incidence : (P, n), -1 at ``a``, +1 at ``b``;
    edge_mask : (B, P) the graph's edges; sbar : (B, P) desired squared lengths on its
    edges, 0 elsewhere; d : (B, P, P) ``D_hat`` embedded (rows of non-edges are 0);
    d_t : its transpose; dt_s : (B, P) ``D_hat^T S_hat``.
    """

    n: int
    pairs: np.ndarray
    incidence: np.ndarray
    edge_mask: np.ndarray
    sbar: np.ndarray
    d: np.ndarray
    d_t: np.ndarray
    dt_s: np.ndarray

    @classmethod
    def build(
        cls, n: int, graphs: Sequence[Sequence[Sequence[int]]], points: np.ndarray
    ) -> PairFrame:
        """The frame of ``graphs`` (each 0-based pairs; any edge set, rigid or not) with
        ``Sbar`` from the desired ``points``: (n, 2) shared, or (B, n, 2) one per graph."""
        points = np.broadcast_to(np.asarray(points, dtype=float), (len(graphs), n, 2))
        pairs = np.array(list(combinations(range(n), 2)), dtype=np.int64)
        index = {(int(a), int(b)): p for p, (a, b) in enumerate(pairs)}
        size = (len(graphs), len(pairs))
        mask, sbar = np.zeros(size, dtype=bool), np.zeros(size)
        d = np.zeros((len(graphs), len(pairs), len(pairs)))
        for b, edges in enumerate(graphs):
            g = build_graph(n, [sorted(e) for e in edges], check_rigidity=False)
            s = shape_from_points(points[b], g.edges)
            to_pair = np.array([index[int(a), int(c)] for a, c in np.sort(g.tri_edges, axis=1)])
            mask[b, to_pair[: g.m]] = True
            sbar[b, to_pair[: g.m]] = s
            d[b][np.ix_(to_pair, to_pair)] = shape_matrix_d_hat(g, s).toarray()
        incidence = np.zeros((len(pairs), n))
        incidence[np.arange(len(pairs)), pairs[:, 0]] = -1.0
        incidence[np.arange(len(pairs)), pairs[:, 1]] = 1.0
        d_t = np.ascontiguousarray(d.transpose(0, 2, 1))
        dt_s = np.einsum("bpq,bp->bq", d, sbar)
        return cls(n, pairs, incidence, mask, sbar, d, d_t, dt_s)


@dataclass(frozen=True)
class BatchResult:
    """Per graph (B,): ``cost_j``, final ``shape_error``, ``final_scale`` (best fit),
    ``time_to_converge`` (s, NaN when the run ends above the tolerance), ``similarity_error``
    and ``mirrored`` (Procrustes to the desired points), ``route_lengths`` (B, n) m,
    ``z_final`` (B, n, 2) m and ``saturation_fraction`` (share of agent-ticks saturated)."""

    cost_j: np.ndarray
    shape_error: np.ndarray
    final_scale: np.ndarray
    time_to_converge: np.ndarray
    similarity_error: np.ndarray
    mirrored: np.ndarray
    route_lengths: np.ndarray
    z_final: np.ndarray
    saturation_fraction: np.ndarray


def _weights(frame: PairFrame, r: np.ndarray, normalize: str) -> tuple[np.ndarray, np.ndarray]:
    """``(w, d)`` (B, P) each: the varying-scale weights and ``d = r - s* Sbar`` on the edges."""
    dr = np.einsum("bpq,bq->bp", frame.d, r)
    dtr = np.einsum("bpq,bq->bp", frame.d_t, r)
    s_n = np.sum(r * dr, axis=1)
    s_d = np.sum(frame.sbar * dr, axis=1)
    d = np.where(frame.edge_mask, r - (s_n / s_d)[:, None] * frame.sbar, 0.0)
    c = np.sum(frame.sbar * d, axis=1)
    w = (-c / s_d)[:, None] * (dr + dtr) + (c * s_n / (s_d * s_d))[:, None] * frame.dt_s + d
    if normalize == "paper":
        w *= (s_d * s_d)[:, None]
    elif normalize == "size-free":
        w /= np.sqrt(np.sum(np.where(frame.edge_mask, r * r, 0.0), axis=1))[:, None]
    return w, d


def _rt_apply(frame: PairFrame, w: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``R_hat^T w`` (B, n, 2) from pair weights ``w`` (B, P) and pair vectors ``e`` (B, P, 2)."""
    return np.matmul(frame.incidence.T, w[:, :, None] * e)


def _shape_error(frame: PairFrame, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rg = np.where(frame.edge_mask, r, 0.0)
    s = np.sum(rg * frame.sbar, axis=1) / np.sum(frame.sbar * frame.sbar, axis=1)
    err = np.linalg.norm(rg - s[:, None] * frame.sbar, axis=1) / np.linalg.norm(rg, axis=1)
    return err, s


def simulate_batch(
    frame: PairFrame,
    z0: np.ndarray,
    points: np.ndarray,
    *,
    normalize: str = "unit",
    gain: float = 1.0,
    max_speed: float = np.inf,
    dt: float,
    ticks: int,
    tol: float = CONVERGED_TOL,
    integrator: str = "euler",
) -> BatchResult:
    """``ticks`` steps of ``dt`` of every graph in ``frame`` from ``z0``, the varying-scale
    law ``u = sat(-k R_hat^T w)`` (Pi = I). ``z0`` and the desired ``points`` (for the
    similarity error) are (n, 2) shared, or (B, n, 2) one per graph. ``integrator``:
    ``"euler"`` (the lockstep law of ``simulate_euler``; its ``J`` is first order in ``dt``,
    5-20 % above the continuous law's at 50 Hz on the study's starts) or ``"adaptive"``
    (Heun with step control over ``ticks * dt`` s, steps up to ``dt``: the continuous law,
    as ``simulate_ode`` integrates it; tests/studies/test_batch.py)."""
    check_normalization(normalize)
    if integrator not in INTEGRATORS:
        raise FormationError(f"integrator must be one of {INTEGRATORS}, found {integrator!r}")
    b = frame.edge_mask.shape[0]
    z = np.broadcast_to(np.asarray(z0, dtype=float), (b, frame.n, 2)).copy()
    points = np.broadcast_to(np.asarray(points, dtype=float), (b, frame.n, 2))
    law = {"normalize": normalize, "gain": gain, "max_speed": max_speed}
    with np.errstate(all="ignore"):  # a diverging run turns NaN and is reported so
        if integrator == "euler":
            out = _run(frame, z, dt=dt, ticks=ticks, tol=tol, **law)
        else:
            out = _run_adaptive(frame, z, duration=ticks * dt, dt_max=dt, tol=tol, **law)
    cost, route, err, scale, t_conv, saturated, z = out
    finite = np.all(np.isfinite(z), axis=(1, 2)) & np.isfinite(cost)
    t_conv = np.where(finite, t_conv, np.nan)
    sims = [
        similarity_error(zb, pb) if ok else None
        for zb, pb, ok in zip(z, points, finite, strict=True)
    ]
    return BatchResult(
        cost_j=np.where(finite, cost, np.nan),
        shape_error=np.where(finite, err, np.nan),
        final_scale=np.where(finite, scale, np.nan),
        time_to_converge=t_conv,
        similarity_error=np.array([np.nan if s is None else s.error for s in sims]),
        mirrored=np.array([s is not None and s.mirrored for s in sims]),
        route_lengths=np.where(finite[:, None], route, np.nan),
        z_final=z,
        saturation_fraction=saturated,
    )


def _field(
    frame: PairFrame, z: np.ndarray, *, normalize: str, gain: float, max_speed: float
) -> tuple[np.ndarray, ...]:
    """``(u, L, shape_error, scale, saturated)`` at positions ``z`` (B, n, 2)."""
    e = np.matmul(frame.incidence, z)  # (B, P, 2): z_b - z_a
    r = 0.5 * np.sum(e * e, axis=2)
    err, scale = _shape_error(frame, r)
    w, d = _weights(frame, r, normalize)
    g = _rt_apply(frame, d, e)
    u = -gain * _rt_apply(frame, w, e)
    speed = np.linalg.norm(u, axis=2)
    over = speed > max_speed
    if np.any(over):
        u[over] *= (max_speed / speed[over])[:, None]
    return u, np.sum(g * g, axis=(1, 2)), err, scale, over


def _run(
    frame: PairFrame, z: np.ndarray, *, dt: float, ticks: int, tol: float, **law: Any
) -> tuple[np.ndarray, ...]:
    """Euler, ``z += dt u(z)``, ``J`` a left Riemann sum (the lockstep law); ``z`` (B, n, 2)
    is advanced in place."""
    b = z.shape[0]
    cost = np.zeros(b)
    route = np.zeros((b, frame.n))
    last_above = np.full(b, -1)
    saturated = np.zeros(b)
    for k in range(ticks + 1):
        u, loss, err, scale, over = _field(frame, z, **law)
        last_above[err >= tol] = k
        if k == ticks:
            break
        cost += dt * loss
        saturated += np.sum(over, axis=1)
        step = dt * u
        route += np.linalg.norm(step, axis=2)
        z += step
    t_conv = np.where(last_above < ticks, (last_above + 1) * dt, np.nan)
    return cost, route, err, scale, t_conv, saturated / (max(ticks, 1) * frame.n), z


def _run_adaptive(
    frame: PairFrame, z: np.ndarray, *, duration: float, dt_max: float, tol: float, **law: Any
) -> tuple[np.ndarray, ...]:
    """Heun's method with an embedded Euler error estimate (``|dt (u(z + dt u) - u)| / 2``,
    the largest over agents and graphs, kept below :data:`STEP_ATOL` m per step), steps up
    to ``dt_max``; ``J`` by the trapezoidal rule. ``z`` (B, n, 2) is advanced in place."""
    b = z.shape[0]
    cost, route, saturated = np.zeros(b), np.zeros((b, frame.n)), np.zeros(b)
    u, loss, err, scale, over = _field(frame, z, **law)
    t_conv = np.where(err < tol, 0.0, np.nan)
    t, h, steps = 0.0, dt_max / 64, 0
    while t < duration * (1 - 1e-12) and steps < MAX_STEPS:
        h = min(h, duration - t)
        u1 = _field(frame, z + h * u, **law)[0]
        est = float(np.nanmax(0.5 * h * np.linalg.norm(u1 - u, axis=2), initial=0.0))
        if est > STEP_ATOL and h > dt_max * 1e-6:
            h *= max(0.2, 0.9 * np.sqrt(STEP_ATOL / est))
            continue
        step = 0.5 * h * (u + u1)
        z += step
        route += np.linalg.norm(step, axis=2)
        u, loss_new, err, scale, over = _field(frame, z, **law)
        cost += 0.5 * h * (loss + loss_new)
        loss, t, steps = loss_new, t + h, steps + 1
        saturated += np.sum(over, axis=1)
        t_conv = np.where(err >= tol, np.nan, np.where(np.isnan(t_conv), t, t_conv))
        h = min(dt_max, h * min(2.0, 0.9 * np.sqrt(STEP_ATOL / max(est, 1e-300))))
    return cost, route, err, scale, t_conv, saturated / (max(steps, 1) * frame.n), z
