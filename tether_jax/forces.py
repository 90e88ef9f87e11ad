"""The forces of MODEL.md section 3 as pure functions: the reference implementation.

Arrays of vectors hold their three Cartesian components along ``axis``: the
last axis by default (``(..., 3)``, node-major), or the first (``(3, N)``,
component-major). The simulator uses the component-major layout because XLA
vectorises its loops over contiguous rows (measured in docs/simulation.md);
the formulas are the same functions either way. Nothing here knows about solvers.
The simulator's native kernel (``_native/rk_step.cc``) repeats the free
tether's forces in C++; tests/test_native.py holds the two equal.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float

from .constants import Earth


def _c(v, i: int, axis: int):
    """Component ``i`` of the vectors in ``v`` (their components along ``axis``)."""
    return lax.index_in_dim(v, i, axis, keepdims=False)


def _expand(s, axis: int):
    """A per-vector scalar ``s`` broadcast against vectors whose components are along ``axis``."""
    return jnp.expand_dims(s, axis)


def dot(a, b, axis: int = -1):
    """a . b along ``axis``, written as three products (XLA fuses it; a reduce it would not)."""
    return _c(a, 0, axis) * _c(b, 0, axis) + _c(a, 1, axis) * _c(b, 1, axis) + _c(a, 2, axis) * _c(b, 2, axis)


def safe_norm(v: Float[Array, "... 3"], axis: int = -1) -> Float[Array, "..."]:
    """|v| along ``axis`` with a finite gradient at v = 0 (double-where)."""
    sq = dot(v, v, axis)
    positive = sq > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def gravity(r: Float[Array, "... 3"], earth: Earth, axis: int = -1) -> Float[Array, "... 3"]:
    """Point-mass gravity per unit mass, -mu r / |r|^3 (eq. 6)."""
    rn = safe_norm(r, axis)
    return _expand(-earth.mu / (rn * rn * rn), axis) * r


def _xy_mask(axis: int, ndim: int):
    shape = [1] * ndim
    shape[axis] = 3
    return jnp.array([1.0, 1.0, 0.0]).reshape(shape)


def centrifugal(r: Float[Array, "... 3"], earth: Earth, axis: int = -1) -> Float[Array, "... 3"]:
    """-omega x (omega x r) per unit mass for omega = omega_E e_z (eq. 4)."""
    return earth.omega**2 * r * _xy_mask(axis, jnp.ndim(r))


def coriolis(v: Float[Array, "... 3"], earth: Earth, axis: int = -1) -> Float[Array, "... 3"]:
    """-2 omega x v per unit mass (eq. 4)."""
    w = earth.omega
    vx, vy = _c(v, 0, axis), _c(v, 1, axis)
    return jnp.stack([2 * w * vy, -2 * w * vx, jnp.zeros_like(vx)], axis=axis)


def frame_acceleration(
    r: Float[Array, "... 3"], v: Float[Array, "... 3"], earth: Earth, axis: int = -1
) -> Float[Array, "... 3"]:
    """centrifugal(r) + coriolis(v), component by component (one expression for XLA)."""
    w = earth.omega
    x, y, vx, vy = _c(r, 0, axis), _c(r, 1, axis), _c(v, 0, axis), _c(v, 1, axis)
    return jnp.stack([w * w * x + 2 * w * vy, w * w * y - 2 * w * vx, jnp.zeros_like(x)], axis=axis)


def specific_force(r: Float[Array, "... 3"], earth: Earth, axis: int = -1) -> Float[Array, "... 3"]:
    """Static force per unit mass in the rotating frame: gravity + centrifugal."""
    return gravity(r, earth, axis) + centrifugal(r, earth, axis)


def effective_potential(r: Float[Array, "... 3"], earth: Earth, axis: int = -1) -> Float[Array, "..."]:
    """U(r) = -mu/|r| - omega^2 (x^2 + y^2)/2, with specific_force = -grad U."""
    x, y = _c(r, 0, axis), _c(r, 1, axis)
    return -earth.mu / safe_norm(r, axis) - 0.5 * earth.omega**2 * (x * x + y * y)


def spring_forces(
    d: Float[Array, "springs 3"],
    d_dot: Float[Array, "springs 3"],
    stiffness: Float[Array, " springs"],
    rest_length: Float[Array, " springs"],
    damping: Float[Array, " springs"],
    axis: int = -1,
) -> Float[Array, "springs 3"]:
    """Tension-only Kelvin-Voigt spring forces (eq. 7, 9).

    ``d_j = r_j - r_{j-1}``. Returns the force spring j exerts on its lower node
    j-1 (it pulls toward node j); node j feels the opposite. A slack spring
    (|d_j| < L_j) exerts nothing, damping included.
    """
    length = safe_norm(d, axis)
    taut = length >= rest_length
    inv_length = 1.0 / jnp.where(length > 0, length, 1.0)
    tension = stiffness * jnp.maximum(length - rest_length, 0.0)
    rate = dot(d_dot, d, axis) * inv_length
    magnitude = jnp.where(taut, tension + damping * rate, 0.0)
    return _expand(magnitude * inv_length, axis) * d


def _node_axis(axis: int) -> int:
    """The node axis of a (nodes, 3) or (3, nodes) array whose components are along ``axis``."""
    return 1 if axis == 0 else 0


def chain_differences(
    anchor: Float[Array, "3"], x: Float[Array, "N 3"], axis: int = -1
) -> Float[Array, "N 3"]:
    """d_j = x_j - x_{j-1} with x_0 the anchor (spring j joins nodes j-1, j)."""
    node = _node_axis(axis)
    below = lax.slice_in_dim(x, 0, x.shape[node] - 1, axis=node)
    return x - jnp.concatenate([jnp.expand_dims(anchor, node), below], axis=node)


def net_spring_force(f_spring: Float[Array, "N 3"], axis: int = -1) -> Float[Array, "N 3"]:
    """Force on node i from springs i and i+1: F_{i+1} - F_i (eq. 8, 10).

    There is no spring above the counterweight (the last node).
    """
    node = _node_axis(axis)
    above = lax.slice_in_dim(f_spring, 1, None, axis=node)
    zero = jnp.zeros_like(lax.slice_in_dim(f_spring, 0, 1, axis=node))
    return jnp.concatenate([above, zero], axis=node) - f_spring
