"""The forces of MODEL.md section 3 as pure functions: the one source of truth.

Arrays of vectors have shape ``(..., 3)``. Nothing here knows about solvers.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .constants import Earth


def safe_norm(v: Float[Array, "... 3"]) -> Float[Array, "..."]:
    """|v| along the last axis with a finite gradient at v = 0 (double-where)."""
    sq = jnp.sum(v * v, axis=-1)
    positive = sq > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def gravity(r: Float[Array, "... 3"], earth: Earth) -> Float[Array, "... 3"]:
    """Point-mass gravity per unit mass, -mu r / |r|^3 (eq. 6)."""
    rn = safe_norm(r)[..., None]
    return -earth.mu * r / rn**3


def centrifugal(r: Float[Array, "... 3"], earth: Earth) -> Float[Array, "... 3"]:
    """-omega x (omega x r) per unit mass for omega = omega_E e_z (eq. 4)."""
    return earth.omega**2 * r * jnp.array([1.0, 1.0, 0.0])


def coriolis(v: Float[Array, "... 3"], earth: Earth) -> Float[Array, "... 3"]:
    """-2 omega x v per unit mass (eq. 4)."""
    w = earth.omega
    return jnp.stack([2 * w * v[..., 1], -2 * w * v[..., 0], jnp.zeros_like(v[..., 2])], axis=-1)


def specific_force(r: Float[Array, "... 3"], earth: Earth) -> Float[Array, "... 3"]:
    """Static force per unit mass in the rotating frame: gravity + centrifugal."""
    return gravity(r, earth) + centrifugal(r, earth)


def effective_potential(r: Float[Array, "... 3"], earth: Earth) -> Float[Array, "..."]:
    """U(r) = -mu/|r| - omega^2 (x^2 + y^2)/2, with specific_force = -grad U."""
    return -earth.mu / safe_norm(r) - 0.5 * earth.omega**2 * (r[..., 0] ** 2 + r[..., 1] ** 2)


def spring_forces(
    d: Float[Array, "springs 3"],
    d_dot: Float[Array, "springs 3"],
    stiffness: Float[Array, " springs"],
    rest_length: Float[Array, " springs"],
    damping: Float[Array, " springs"],
) -> Float[Array, "springs 3"]:
    """Tension-only Kelvin-Voigt spring forces (eq. 7, 9).

    ``d_j = r_j - r_{j-1}``. Returns the force spring j exerts on its lower node
    j-1 (it pulls toward node j); node j feels the opposite. A slack spring
    (|d_j| < L_j) exerts nothing, damping included.
    """
    length = safe_norm(d)
    taut = length >= rest_length
    unit = d / jnp.where(length > 0, length, 1.0)[:, None]
    tension = stiffness * jnp.maximum(length - rest_length, 0.0)
    rate = jnp.sum(d_dot * unit, axis=-1)
    magnitude = jnp.where(taut, tension + damping * rate, 0.0)
    return magnitude[:, None] * unit


def chain_differences(anchor: Float[Array, "3"], x: Float[Array, "N 3"]) -> Float[Array, "N 3"]:
    """d_j = x_j - x_{j-1} with x_0 the anchor (spring j joins nodes j-1, j)."""
    return x - jnp.concatenate([anchor[None, :], x[:-1]], axis=0)


def net_spring_force(f_spring: Float[Array, "N 3"]) -> Float[Array, "N 3"]:
    """Force on node i from springs i and i+1: F_{i+1} - F_i (eq. 8, 10).

    There is no spring above the counterweight (the last node).
    """
    above = jnp.concatenate([f_spring[1:], jnp.zeros_like(f_spring[:1])], axis=0)
    return above - f_spring
