"""Per-axis gains ``Pi = diag(a_1..a_2n)`` that steer the final scale to ``lambda``.

The paper (eq. mydzs_2, myfindPi-final) scales each agent's velocity per axis,
``u <- Pi u``, and argues from ``e_f - e_0 = H Pi (z_f - z_0)`` that positive gains exist.
That construction is a starting guess, not a proof (DESIGN.md §1). Here:

1. Reference run with ``Pi = I`` gives final positions ``z_ref`` and scale ``s_ref``.
2. Target: ``z_ref`` scaled about its centroid by ``sqrt(lambda / s_ref)`` (``r`` is
   quadratic in length). If agents moved on straight lines at per-axis speeds scaled by
   ``a``, the endpoint displacement would scale by ``a``: ``a_j = (z_t - z_0)_j / (z_ref - z_0)_j``,
   clipped to ``[A_MIN, A_MAX]`` (1 where the reference barely moves on that axis).
3. Correction by fast in-process simulation: ``a(beta) = a_guess ** beta`` and a bracketed
   root find on ``final_scale(beta) = lambda``; beta in ``[0, BETA_MAX]``.
Unreachable requests raise FinalScaleUnreachableError with the range that was reached.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from formation.control import FormationLaw
from formation.errors import FinalScaleUnreachableError
from formation.metrics import shape_error

__all__ = ["FinalScaleGains", "final_scale_gains", "A_MIN", "A_MAX", "BETA_MAX"]

A_MIN, A_MAX = 0.05, 20.0
BETA_MAX = 3.0


@dataclass(frozen=True)
class FinalScaleGains:
    """``axis_gains`` (n, 2), the final scale reached in simulation and the iterations spent."""

    axis_gains: np.ndarray
    final_scale: float
    reference_scale: float
    evaluations: int


def _initial_guess(z0: np.ndarray, z_ref: np.ndarray, s_ref: float, lam: float) -> np.ndarray:
    c = z_ref.mean(axis=0)
    z_t = c + np.sqrt(lam / s_ref) * (z_ref - c)
    den = z_ref - z0
    num = z_t - z0
    tiny = 1e-6 * max(float(np.max(np.abs(den))), 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.abs(den) > tiny, num / den, 1.0)
    return np.clip(np.where(ratio > 0, ratio, A_MIN), A_MIN, A_MAX)


def final_scale_gains(
    law: FormationLaw,
    z0: np.ndarray,
    lam: float,
    *,
    simulate: Callable[[FormationLaw], np.ndarray],
    rtol: float = 0.01,
) -> FinalScaleGains:
    """Find positive ``Pi`` so that the run of ``law`` from ``z0`` ends at scale ``lambda``.

    ``simulate(law) -> final positions (n, 2)`` runs the law (Euler at the scenario's
    rate for the distributed runtime to reproduce). The scale is hit to ``rtol`` relative.
    """
    evals = 0

    def final_scale(a: np.ndarray) -> float:
        nonlocal evals
        evals += 1
        return shape_error(simulate(law.with_axis_gains(a)), law.graph.edges, law.sbar)[1]

    ones = np.ones((law.graph.n, 2))
    z_ref = simulate(law.with_axis_gains(ones))
    evals += 1
    s_ref = shape_error(z_ref, law.graph.edges, law.sbar)[1]
    if abs(s_ref - lam) <= rtol * lam:
        return FinalScaleGains(ones, s_ref, s_ref, evals)
    log_a = np.log(_initial_guess(z0, z_ref, s_ref, lam))
    f = lambda beta: final_scale(np.exp(beta * log_a)) - lam  # noqa: E731
    lo, f_lo = 0.0, s_ref - lam
    reached = [s_ref]
    for hi in np.linspace(0.5, BETA_MAX, 6):
        f_hi = f(hi)
        reached.append(f_hi + lam)
        if np.sign(f_hi) != np.sign(f_lo):
            beta = brentq(f, lo, hi, xtol=1e-6, rtol=1e-6, maxiter=40)
            a = np.exp(beta * log_a)
            s_fin = final_scale(a)
            if abs(s_fin - lam) <= rtol * lam:
                return FinalScaleGains(a, s_fin, s_ref, evals)
            break
        lo, f_lo = hi, f_hi
    raise FinalScaleUnreachableError(
        f"final scale {lam:g} is unreachable with positive per-axis gains in [{A_MIN:g}, {A_MAX:g}]: "
        f"the reference run ends at {s_ref:.4g}, corrected runs reached {min(reached):.4g}..{max(reached):.4g}"
    )
