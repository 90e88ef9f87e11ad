"""The climb's start in traced JAX, and the statistics of its outputs (issue 12).

:func:`tether_jax.simulation.objective.climb_outputs` needs, as traceable and
differentiable functions of the equilibrium, what :mod:`tether_jax.simulation.climbing`
computes in NumPy before a run: the climb geometry, the distance to the GEO
radius and the settled start state; and smooth statistics of saved series.
Units SI.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..equilibrium.chain import Equilibrium
from ..integrate.state import TetherDeviation
from ..physics import forces
from ..physics.climber import Climber, ClimbGeometry, ClimbState, ElevatorState
from ..physics.elevator import Coupling, coupling_forces, node_tangents, static_offset

__all__ = ["distance_to_radius", "peak_margin", "rms_amplitude", "start_state", "traced_geometry"]


def _points(eq: Equilibrium):
    return jnp.concatenate([eq.anchor[None], eq.positions], axis=0)


def traced_geometry(eq: Equilibrium) -> ClimbGeometry:
    """:func:`tether_jax.physics.climber.climb_geometry` in JAX (traceable, differentiable)."""
    pts = _points(eq)
    arc = jnp.cumsum(forces.safe_norm(jnp.diff(pts, axis=0)))
    u = (pts[-1] - pts[0]) / forces.safe_norm(pts[-1] - pts[0])
    vertical = jnp.stack([-u[2], jnp.zeros_like(u[0]), u[0]])
    vertical = jnp.where(eq.latitude_deg < 0, -vertical, vertical)
    return ClimbGeometry(node_tangents(eq.anchor, eq.positions), arc, vertical / forces.safe_norm(vertical))


def distance_to_radius(eq: Equilibrium, radius):
    """:func:`tether_jax.physics.climber.distance_to_radius` in JAX (the crossing spring by a mask)."""
    pts = _points(eq)
    above = forces.safe_norm(pts) >= radius
    j = jnp.maximum(jnp.argmax(above), 1)
    a, c = pts[j - 1], pts[j] - pts[j - 1]
    qa, qb, qc = jnp.dot(c, c), 2 * jnp.dot(a, c), jnp.dot(a, a) - radius**2
    lam = (-qb + jnp.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
    arc0 = jnp.concatenate([jnp.zeros(1), jnp.cumsum(forces.safe_norm(jnp.diff(pts, axis=0)))])
    return arc0[j - 1] + lam * forces.safe_norm(c)


def start_state(eq: Equilibrium, system, climber: Climber, coupling: Coupling, tides: bool) -> ClimbState:
    """:func:`tether_jax.climb.initial_climb_state` (settled, one climber) in JAX, and its contact spring."""
    pts = _points(eq)
    arc0 = jnp.concatenate([jnp.zeros(1), jnp.cumsum(forces.safe_norm(jnp.diff(pts, axis=0)))])
    s0 = climber.start_distance
    k = jnp.clip(jnp.searchsorted(arc0, s0, side="right") - 1, 0, arc0.shape[0] - 2)
    ra, rb = pts[k], pts[k + 1]
    r0 = ra + (s0 - arc0[k]) / (arc0[k + 1] - arc0[k]) * (rb - ra)
    cf = coupling_forces(r0, ra, rb, system.stiffness[k], system.rest_lengths[k], coupling.r_min, 0.0)
    load = climber.mass * forces.specific_force(r0, system.earth)
    r0 = r0 + static_offset(r0, ra, rb, cf["tension"], coupling.r_min, load)
    zeros = jnp.zeros_like(eq.positions)
    elevator = ElevatorState(r0[None], jnp.zeros((1, 3)), jnp.zeros(1), jnp.zeros(1))
    return ClimbState(
        TetherDeviation(zeros, zeros), elevator, jnp.zeros(()), jnp.zeros(()) if tides else None
    ), k


def _trapezoid_mean(x, u):
    w = jnp.diff(u)
    return jnp.sum(0.5 * (x[1:] + x[:-1]) * w) / (u[-1] - u[0])


def rms_amplitude(x, u):
    """sqrt(2) x the RMS of x about its (trapezoid) mean over the window: a sinusoid's amplitude."""
    dev = x - _trapezoid_mean(x, u)
    return jnp.sqrt(2.0 * _trapezoid_mean(dev * dev, u))


def peak_margin(series, top):
    """Relative gap between ``top`` and the largest local peak of ``series`` that is not its own."""
    i = jnp.argmax(series)
    left = jnp.concatenate([jnp.full(1, -jnp.inf), series[:-1]])
    right = jnp.concatenate([series[1:], jnp.full(1, -jnp.inf)])
    peaks = (series >= left) & (series >= right)
    idx = jnp.arange(series.shape[0])
    # The maximum's own peak spans the saves down to the neighbouring minima: exclude them.
    falling_right = jnp.cumprod(jnp.where(idx > i, series <= jnp.roll(series, 1), True))
    falling_left = jnp.cumprod(jnp.where(idx < i, series <= jnp.roll(series, -1), True)[::-1])[::-1]
    own = (falling_right > 0) & (falling_left > 0)
    other = jnp.max(jnp.where(peaks & ~own, series, -jnp.inf))
    other = jnp.where(jnp.isfinite(other), other, 0.0)
    return jax.lax.stop_gradient((top - other) / top)
