"""``formation.shapes.fit_similar``: the nearest similar copy of a shape, distances in metres.

Checked on cases with a known answer: an exact similar copy (zero deviation, any scale,
rotation, translation), its mirror image (flagged, zero deviation), one agent displaced
(the least-squares fit spreads the displacement; its agent's distance is the largest and
below the displacement), against a brute-force search over scale and angle, and in agreement
with ``similarity_error`` (the relative residual is the fitted distances' RMS over |z_c|).
"""

from __future__ import annotations

import numpy as np
import pytest
from shapeform.formation.shapes import fit_similar, similarity_error

SQUARE = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]])
TRIANGLE = np.array([[0.0, 0.0], [40.0, 0.0], [0.0, 40.0]])


def _pose(points: np.ndarray, *, scale: float, angle: float, shift: tuple[float, float]):
    c, s = np.cos(angle), np.sin(angle)
    return scale * points @ np.array([[c, s], [-s, c]]) + np.array(shift)


def test_an_exact_similar_copy_is_fitted_to_every_digit() -> None:
    z = _pose(TRIANGLE, scale=0.7, angle=1.1, shift=(120.0, -30.0))
    fit = fit_similar(z, TRIANGLE)
    assert fit.max_deviation < 1e-9 and not fit.mirrored
    np.testing.assert_allclose(fit.positions, z, atol=1e-9)


def test_a_mirror_image_is_flagged_and_fitted() -> None:
    mirror = _pose(TRIANGLE * np.array([1.0, -1.0]), scale=1.3, angle=0.4, shift=(5.0, 5.0))
    asym = np.array([[0.0, 0.0], [40.0, 0.0], [10.0, 25.0]])  # no mirror symmetry
    z = _pose(asym * np.array([1.0, -1.0]), scale=1.3, angle=0.4, shift=(5.0, 5.0))
    fit = fit_similar(z, asym)
    assert fit.mirrored and fit.max_deviation < 1e-9
    assert fit_similar(mirror, TRIANGLE).max_deviation < 1e-9  # symmetric: either fits


def test_one_agent_displaced_is_the_farthest_and_nearer_than_its_displacement() -> None:
    z = _pose(SQUARE, scale=1.0, angle=0.3, shift=(0.0, 0.0))
    z[2] += np.array([0.3, -0.4])  # 0.5 m off
    fit = fit_similar(z, SQUARE)
    assert int(np.argmax(fit.deviation)) == 2
    assert 0.2 < fit.max_deviation < 0.5


def test_the_fit_is_the_least_squares_optimum_of_a_brute_force_search() -> None:
    rng = np.random.default_rng(7)
    z = _pose(SQUARE, scale=0.8, angle=-0.6, shift=(3.0, 4.0)) + rng.normal(0, 0.5, (4, 2))
    fit = fit_similar(z, SQUARE)
    best = np.inf
    pc = SQUARE - SQUARE.mean(axis=0)
    for angle in np.linspace(-np.pi, np.pi, 721):
        rotated = _pose(pc, scale=1.0, angle=angle, shift=(0.0, 0.0))
        zc = z - z.mean(axis=0)
        scale = np.sum(rotated * zc) / np.sum(rotated**2)
        best = min(best, float(np.sum((zc - scale * rotated) ** 2)))
    assert np.sum(fit.deviation**2) <= best + 1e-9
    assert np.sum(fit.deviation**2) == pytest.approx(best, rel=1e-3)


def test_it_agrees_with_the_relative_similarity_error() -> None:
    rng = np.random.default_rng(3)
    z = _pose(TRIANGLE, scale=1.5, angle=2.0, shift=(-7.0, 1.0)) + rng.normal(0, 0.2, (3, 2))
    fit = fit_similar(z, TRIANGLE)
    zc = z - z.mean(axis=0)
    rel = np.sqrt(np.sum(fit.deviation**2) / np.sum(zc**2))
    assert rel == pytest.approx(similarity_error(z, TRIANGLE).error, rel=1e-9)
