"""In-process reference simulation: an adaptive ODE solver, or explicit Euler at ``1/rate_hz``.

Euler, ``z_{k+1} = z_k + dt u(z_k)``, is exactly the discrete law the distributed lockstep
mode executes. The ODE path (LSODA, which switches to a stiff method when needed: the
``"paper"`` normalisation is stiff) integrates ``J`` and the route lengths inside the state,
so they come from the solver's own steps rather than from a coarse sample.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from shapeform.formation.control import FormationLaw
from shapeform.formation.errors import IntegrationError

__all__ = [
    "Trajectory",
    "observed_samples",
    "simulate_euler",
    "simulate_ode",
    "trajectory_from_samples",
]


@dataclass(frozen=True)
class Trajectory:
    """A run sampled at times ``t``.

    t : (K,) s; z : (K, n, 2) m; scale : (K,) the law's Theta; loss : (K,) L(t);
    saturated : (K, n) speed saturation hit; cost_j : integral of L dt; route_lengths : (n,) m.
    """

    t: np.ndarray
    z: np.ndarray
    scale: np.ndarray
    loss: np.ndarray
    saturated: np.ndarray
    cost_j: float
    route_lengths: np.ndarray
    integrator: str


def trajectory_from_samples(
    law: FormationLaw, t: np.ndarray, z: np.ndarray, *, integrator: str
) -> Trajectory:
    """Trajectory metrics from samples (K, n, 2) of a discrete run: left Riemann ``J``,
    polyline routes.

    Used for Euler runs and for runs observed on the bus or in a recording, so that all
    three are measured by one function.
    """
    scale = np.empty(len(t))
    loss = np.empty(len(t))
    sat = np.zeros((len(t), law.graph.n), dtype=bool)
    for k in range(len(t)):
        scale[k], w = law.weights(z[k])
        loss[k] = law.mismatch(z[k], scale[k])
        sat[k] = law.velocity(z[k], w)[1]
    dt = np.diff(t)
    steps = np.linalg.norm(np.diff(z, axis=0), axis=2)
    return Trajectory(
        t=t,
        z=z,
        scale=scale,
        loss=loss,
        saturated=sat,
        cost_j=float(np.sum(loss[:-1] * dt)),
        route_lengths=steps.sum(axis=0),
        integrator=integrator,
    )


def observed_samples(
    positions: Mapping[tuple[int, int], tuple[float, float]], *, ticks: int, initial: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(z, filled)`` of a run observed as ``positions[(k, agent)] = (x, y)`` (agents 1..n,
    ticks 0..``ticks``): z (ticks+1, n, 2), filled (ticks+1, n) where a State was missing.

    A missing State is carried forward from the agent's previous one; before an agent's
    first State (it went live late: a realtime agent that overran tick 0), its first
    observed position, never ``initial`` (a vehicle's position is the autopilot's, which
    need not be the scenario's); an agent never observed stays at ``initial`` (n, 2)."""
    n = len(initial)
    z = np.empty((ticks + 1, n, 2))
    filled = np.zeros((ticks + 1, n), dtype=bool)
    first: dict[int, int] = {}
    for k, a in positions:
        if 0 <= k <= ticks and k < first.get(a, ticks + 1):
            first[a] = k
    for a in range(1, n + 1):
        k0 = first.get(a)
        prev = tuple(initial[a - 1]) if k0 is None else positions[(k0, a)]
        for k in range(ticks + 1):
            p = positions.get((k, a))
            if p is None:
                filled[k, a - 1] = True
                p = prev
            prev = p
            z[k, a - 1] = p
    return z, filled


def simulate_euler(law: FormationLaw, z0: np.ndarray, *, duration: float, dt: float) -> Trajectory:
    """Explicit Euler with step ``dt`` for ``round(duration/dt)`` ticks (the lockstep law)."""
    ticks = int(round(duration / dt))
    z = np.empty((ticks + 1, law.graph.n, 2))
    z[0] = z0
    for k in range(ticks):
        _, w = law.weights(z[k])
        u, _ = law.velocity(z[k], w)
        z[k + 1] = z[k] + dt * u
    return trajectory_from_samples(law, np.arange(ticks + 1) * dt, z, integrator="euler")


def simulate_ode(
    law: FormationLaw,
    z0: np.ndarray,
    *,
    duration: float,
    sample_dt: float,
    rtol: float = 1e-8,
    atol: float = 1e-10,
) -> Trajectory:
    """Adaptive LSODA over ``[0, duration]``; ``J`` and routes integrated in the state."""
    n = law.graph.n

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        z = y[: 2 * n].reshape(n, 2)
        scale, w = law.weights(z)
        u, _ = law.velocity(z, w)
        out = np.empty_like(y)
        out[: 2 * n] = u.ravel()
        out[2 * n] = law.mismatch(z, scale)
        out[2 * n + 1 :] = np.sqrt(u[:, 0] ** 2 + u[:, 1] ** 2)
        return out

    y0 = np.concatenate([np.asarray(z0, dtype=float).ravel(), np.zeros(1 + n)])
    t_eval = np.linspace(0.0, duration, int(round(duration / sample_dt)) + 1)
    from scipy.integrate import solve_ivp  # at call time: see formation.shapes.realize_shape

    sol = solve_ivp(rhs, (0.0, duration), y0, method="LSODA", t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise IntegrationError(f"ODE solver failed: {sol.message}")
    z = sol.y[: 2 * n].T.reshape(-1, n, 2)
    sampled = trajectory_from_samples(law, sol.t, z, integrator="ode")
    return Trajectory(
        t=sampled.t,
        z=z,
        scale=sampled.scale,
        loss=sampled.loss,
        saturated=sampled.saturated,
        cost_j=float(sol.y[2 * n, -1]),
        route_lengths=sol.y[2 * n + 1 :, -1].copy(),
        integrator="ode",
    )
