"""What the two studies of docs/RIGIDITY.md share: seeded instances, the law's settings,
the scenario text that reproduces one run, and the parallel map over instances.

An *instance* is one desired shape (points, centred, RMS radius 1 m, no two agents closer
than :data:`MIN_GAP` m) and one initial geometry: the shape under a random similarity
(scale in [0.8, 1.25], any rotation, a shift up to 1 m) plus Gaussian noise of
``sigma`` times the radius, ``sigma`` cycling through :data:`NOISE_LEVELS`. Everything is
drawn from ``numpy.random.default_rng([seed, n, index])``, so one instance never depends on
how many others run, or on which worker runs it.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

if TYPE_CHECKING:
    from studies.rigidity.batch import BatchResult, PairFrame

__all__ = [
    "MIN_GAP",
    "NOISE_LEVELS",
    "Settings",
    "Instance",
    "make_instance",
    "scenario_toml",
    "parallel_map",
    "SIMILAR_TOL",
]

#: No two desired points (and no two initial positions) closer than this, m.
MIN_GAP = 0.15
#: Initial noise, as a fraction of the shape's RMS radius (1 m): near, middling, far.
NOISE_LEVELS = (0.1, 0.25, 0.5)
#: A run that ends with a Procrustes distance below this has the shape (not a flip).
SIMILAR_TOL = 1e-2

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class Settings:
    """The law and run shared by every graph of a study (DESIGN.md §1, §3).

    Runs integrate the continuous law (:func:`studies.rigidity.batch.simulate_batch`,
    ``integrator="adaptive"``: Heun with step control, steps up to ``max_step`` s; its J
    agrees with ``shapeform simulate``'s ODE solver to ~1e-4). ``max_speed`` 1000 m/s is
    "no limit" that a scenario file can still say; ``rate_hz`` is only the scenario files'
    sample rate. ``time_tol``: the shape error below which a run counts as converged for
    the time to converge (1 %: the law's last approach is slow, and J is settled by then).
    """

    normalize: str = "unit"
    gain: float = 1.0
    duration: float = 60.0
    max_step: float = 0.1
    max_speed: float = 1000.0
    rate_hz: float = 50.0
    time_tol: float = 1e-2

    @property
    def steps(self) -> int:
        """``duration / max_step``: the run's length in largest steps."""
        return int(round(self.duration / self.max_step))

    def run(
        self, frame: PairFrame, z0: np.ndarray, points: np.ndarray, duration: float | None = None
    ) -> BatchResult:
        """:func:`studies.rigidity.batch.simulate_batch` of ``frame`` with these settings."""
        from studies.rigidity.batch import simulate_batch

        steps = self.steps if duration is None else int(round(duration / self.max_step))
        return simulate_batch(
            frame,
            z0,
            points,
            normalize=self.normalize,
            gain=self.gain,
            max_speed=self.max_speed,
            dt=self.max_step,
            ticks=steps,
            tol=self.time_tol,
            integrator="adaptive",
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "scale": "varying",
            "normalize": self.normalize,
            "gain": self.gain,
            "duration": self.duration,
            "max_speed": self.max_speed,
            "integrator": "adaptive Heun (studies.rigidity.batch), steps <= max_step",
            "max_step": self.max_step,
            "time_tol": self.time_tol,
        }


@dataclass(frozen=True)
class Instance:
    """Desired ``points`` (n, 2) and initial ``z0`` (n, 2), m; ``sigma`` the noise level."""

    n: int
    index: int
    seed: int
    sigma: float
    points: np.ndarray
    z0: np.ndarray


def _spread(rng: np.random.Generator, n: int) -> np.ndarray:
    while True:
        p = rng.uniform(-1.0, 1.0, (n, 2))
        p -= p.mean(axis=0)
        p /= np.sqrt(np.mean(np.sum(p * p, axis=1)))
        gaps = np.linalg.norm(p[:, None] - p[None], axis=2)[np.triu_indices(n, 1)]
        if gaps.min() >= MIN_GAP:
            return p


def make_instance(seed: int, n: int, index: int) -> Instance:
    """Instance ``index`` of ``n`` agents under ``seed`` (see the module docstring)."""
    rng = np.random.default_rng([seed, n, index])
    points = _spread(rng, n)
    sigma = NOISE_LEVELS[index % len(NOISE_LEVELS)]
    while True:
        theta = rng.uniform(0.0, 2 * np.pi)
        rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
        z0 = rng.uniform(0.8, 1.25) * points @ rot.T + rng.uniform(-1.0, 1.0, 2)
        z0 = z0 + sigma * rng.standard_normal((n, 2))
        gaps = np.linalg.norm(z0[:, None] - z0[None], axis=2)[np.triu_indices(n, 1)]
        if gaps.min() >= MIN_GAP:
            return Instance(n, index, seed, sigma, points, z0)


def _pairs(rows: Iterable[Iterable[float]], digits: int = 9) -> str:
    return "[" + ", ".join(f"[{x:.{digits}g}, {y:.{digits}g}]" for x, y in rows) + "]"


def scenario_toml(
    name: str,
    comment: str,
    edges: Sequence[Sequence[int]],
    inst: Instance,
    settings: Settings,
    *,
    rigidity: str | None = None,
) -> str:
    """A scenario file (DESIGN.md §3) that reproduces one run with ``shapeform simulate FILE
    --json`` (the ODE solver): 1-based edges, shape as points, 17 significant digits."""
    lines = [f"# {comment}", f'name = "{name}"', "", "[formation]", f"agents = {inst.n}"]
    if rigidity is not None:
        lines.append(f'rigidity = "{rigidity}"')
    lines += [
        "edges = [" + ", ".join(f"[{a + 1}, {b + 1}]" for a, b in edges) + "]",
        f"shape_points = {_pairs(inst.points, 17)}",
        f"initial = {_pairs(inst.z0, 17)}",
        "",
        "[control]",
        'scale = "varying"',
        f'normalize = "{settings.normalize}"',
        f"gain = {settings.gain!r}",
        f"rate_hz = {settings.rate_hz!r}",
        f"max_speed = {settings.max_speed!r}",
        f"duration = {settings.duration!r}",
        "",
    ]
    return "\n".join(lines)


def _single_threaded_blas() -> None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def parallel_map(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    workers: int,
    progress: Callable[[int, int], None] | None = None,
) -> list[R]:
    """``[fn(x) for x in items]`` in ``workers`` processes (spawned, one BLAS thread each),
    in the order of ``items``; ``workers <= 1`` runs in this process."""
    if workers <= 1:
        out = []
        for k, item in enumerate(items):
            out.append(fn(item))
            if progress is not None:
                progress(k + 1, len(items))
        return out
    _single_threaded_blas()
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(fn, item) for item in items]
        results = []
        for k, fut in enumerate(futures):
            results.append(fut.result())
            if progress is not None:
                progress(k + 1, len(items))
        return results
