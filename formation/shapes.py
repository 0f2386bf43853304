"""Shapes: squared edge lengths from points, realisability, collinearity, similarity.

DESIGN.md §1: ``Sbar_k`` is the desired squared length of edge ``k`` (any scale). A
geometry has the shape when ``r = s Sbar`` for some ``s > 0``. For ``n >= 4`` equal edge
lengths do not imply similarity (flipped realisations), hence :func:`similarity_error`;
:func:`fit_similar` gives the nearest similar copy and each agent's distance from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from shapeform.formation.errors import CollinearError, ShapeError, UnrealizableShapeError
from shapeform.formation.rigidity import edge_vectors

__all__ = [
    "shape_from_points",
    "check_not_collinear",
    "realize_shape",
    "similarity_error",
    "Similarity",
    "fit_similar",
    "SimilarFit",
]

#: Relative tolerance on the smaller singular value of centred points for collinearity.
COLLINEAR_RTOL = 1e-9
#: A realisation is accepted when every squared length matches to this relative error.
REALIZE_RTOL = 1e-6
#: A mirror image is flagged only when it fits better than the direct match by this much
#: (shapes with a mirror symmetry, e.g. an equilateral triangle, fit both equally).
MIRROR_MARGIN = 1e-6


def shape_from_points(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(m,) desired squared edge lengths ``Sbar_k = |p[h_k] - p[t_k]|^2``."""
    e = edge_vectors(points, edges)
    return e[:, 0] ** 2 + e[:, 1] ** 2


def check_not_collinear(points: np.ndarray, *, what: str) -> None:
    """Raise CollinearError when ``points`` (n, 2) lie on one line (paper Assumption 1)."""
    c = points - points.mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    if sv[0] == 0.0 or sv[-1] <= COLLINEAR_RTOL * sv[0]:
        raise CollinearError(
            f"{what} are collinear; the paper's Assumption 1 requires a non-collinear geometry"
        )


def realize_shape(
    sbar: np.ndarray, edges: np.ndarray, n: int, *, seed: int = 0, tries: int = 8
) -> np.ndarray:
    """A planar realisation ``p`` (n, 2) with ``|p[h_k] - p[t_k]|^2 = Sbar_k``, by least squares.

    Raises UnrealizableShapeError (with the best residual) when no start converges, and
    ShapeError for non-positive lengths.
    """
    sbar = np.asarray(sbar, dtype=float)
    if np.any(sbar <= 0):
        k = int(np.flatnonzero(sbar <= 0)[0])
        raise ShapeError(f"shape_sq[{k}] = {sbar[k]:g}, but squared lengths must be positive")
    # Imported here, not at module level: scipy.optimize is ~20 MB and ~0.3 s of every
    # process's start-up (agents, coordinator, router) that never calls it.
    from scipy.optimize import least_squares

    rng = np.random.default_rng(seed)
    scale = float(np.sqrt(np.mean(sbar)))

    def residual(x: np.ndarray) -> np.ndarray:
        e = edge_vectors(x.reshape(n, 2), edges)
        return (e[:, 0] ** 2 + e[:, 1] ** 2) / sbar - 1.0

    best = np.inf
    for _ in range(tries):
        sol = least_squares(
            residual, rng.standard_normal(2 * n) * scale, xtol=1e-14, ftol=1e-14, gtol=1e-14
        )
        err = float(np.max(np.abs(sol.fun)))
        best = min(best, err)
        if err < REALIZE_RTOL:
            return sol.x.reshape(n, 2)
    raise UnrealizableShapeError(
        f"no planar geometry has these squared edge lengths (best relative residual {best:.3g} "
        f"after {tries} least-squares starts; triangle inequalities violated?)"
    )


@dataclass(frozen=True)
class Similarity:
    """Procrustes distance of a geometry to a shape: error in [0, 1], and whether a mirror
    fits best."""

    error: float
    mirrored: bool


def _procrustes_fit(zc: np.ndarray, pc: np.ndarray, *, reflect: bool) -> np.ndarray:
    """The similar copy ``s pc Q`` (centred) nearest ``zc`` in least squares: Q the best
    rotation (a reflection first with ``reflect``), s the best scale (Kabsch/Umeyama)."""
    p = pc * np.array([1.0, -1.0]) if reflect else pc
    u, _, vt = np.linalg.svd(p.T @ zc)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    q = u @ np.diag([1.0, d]) @ vt
    rotated = p @ q
    scale = float(np.sum(rotated * zc) / np.sum(p**2))
    return scale * rotated


def _procrustes(zc: np.ndarray, pc: np.ndarray, *, reflect: bool) -> float:
    """``min |zc - s pc Q| / |zc|`` over scale s and rotation (or reflection) Q, from the
    fitted copy itself: the shorter form ``|zc|^2 - corr^2 / |pc|^2`` cancels, and its
    square root turned rounding noise of 1e-16 into errors of 1e-8 (two OpenBLAS kernels
    disagreed there)."""
    resid = zc - _procrustes_fit(zc, pc, reflect=reflect)
    return float(np.sqrt(np.sum(resid**2) / np.sum(zc**2)))


def similarity_error(z: np.ndarray, points: np.ndarray) -> Similarity:
    """Procrustes distance from ``z`` (n, 2) to the shape of ``points`` over all agents.

    Minimises over scale, rotation and translation; a mirror image counts as similar and
    is flagged. ``error = min |z_c - s p_c Q| / |z_c|`` (0 = similar).
    """
    zc = z - z.mean(axis=0)
    pc = points - points.mean(axis=0)
    direct = _procrustes(zc, pc, reflect=False)
    mirror = _procrustes(zc, pc, reflect=True)
    if mirror < direct - MIRROR_MARGIN:
        return Similarity(error=mirror, mirrored=True)
    return Similarity(error=direct, mirrored=False)


@dataclass(frozen=True)
class SimilarFit:
    """The similar copy of a shape nearest a geometry, and each agent's distance from it."""

    positions: np.ndarray  # (n, 2): the fitted copy, in the geometry's frame and units
    deviation: np.ndarray  # (n,): |z_i - positions_i|, in the geometry's units (m)
    mirrored: bool  # the copy is a mirror image of the shape (as in ``similarity_error``)

    @property
    def max_deviation(self) -> float:
        """The largest distance of any agent from the fitted copy (m for vehicles)."""
        return float(self.deviation.max())


def fit_similar(z: np.ndarray, points: np.ndarray) -> SimilarFit:
    """The best-fitting similar copy of ``points`` (n, 2) to ``z`` (n, 2), in z's units.

    Least squares over scale, rotation and translation (a mirror image when it fits better
    by ``MIRROR_MARGIN``, as :func:`similarity_error` decides): the tolerance of a formation
    in metres, where the relative shape error means little (GPS, a few cm of wander).

    Parameters
    ----------
    z : (n, 2) array
        The geometry (positions, m for vehicles).
    points : (n, 2) array
        The desired shape, at any scale and pose.

    Returns
    -------
    SimilarFit
        The fitted copy, each agent's distance from it, and whether it is mirrored.
    """
    z = np.asarray(z, dtype=float)
    centre = z.mean(axis=0)
    zc = z - centre
    pc = np.asarray(points, dtype=float) - np.mean(points, axis=0)
    mirrored = similarity_error(z, points).mirrored
    fitted = _procrustes_fit(zc, pc, reflect=mirrored) + centre
    return SimilarFit(fitted, np.linalg.norm(z - fitted, axis=1), mirrored)
