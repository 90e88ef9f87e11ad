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
    """Gravity per unit mass: point mass (eq. 6) plus the J2 term of MODEL.md 9.

    g = -(mu / r^3) [x f1, y f1, z f3] with k = 1.5 J2 (R / r)^2,
    f1 = 1 + k (1 - 5 z^2 / r^2), f3 = 1 + k (3 - 5 z^2 / r^2); minus the
    gradient of the potential in :func:`gravity_potential`. With
    ``earth.j2 = None`` (the default, the paper's model) only -mu r / |r|^3 is
    computed; with ``earth.j2 = 0`` k is 0, f1 = f3 = 1 exactly and the result
    is the same to the last bit.
    """
    rn = safe_norm(r, axis)
    scale = -earth.mu / (rn * rn * rn)
    if earth.j2 is None:
        return _expand(scale, axis) * r
    sq = dot(r, r, axis)
    inv_sq = 1.0 / jnp.where(sq > 0, sq, 1.0)
    k = 1.5 * earth.j2 * earth.radius**2 * inv_sq
    z2 = _c(r, 2, axis) ** 2 * inv_sq
    f1 = scale * (1.0 + k * (1.0 - 5.0 * z2))
    f3 = scale * (1.0 + k * (3.0 - 5.0 * z2))
    return jnp.stack([f1 * _c(r, 0, axis), f1 * _c(r, 1, axis), f3 * _c(r, 2, axis)], axis=axis)


def gravity_potential(r: Float[Array, "... 3"], earth: Earth, axis: int = -1) -> Float[Array, "..."]:
    """V(r) = -mu / r + (mu J2 R^2 / (2 r^3)) (3 z^2 / r^2 - 1), with gravity = -grad V (J/kg)."""
    rn = safe_norm(r, axis)
    if earth.j2 is None:
        return -earth.mu / rn
    sq = dot(r, r, axis)
    inv_sq = 1.0 / jnp.where(sq > 0, sq, 1.0)
    j2_term = 0.5 * earth.j2 * earth.radius**2 * inv_sq * (3.0 * _c(r, 2, axis) ** 2 * inv_sq - 1.0)
    return -earth.mu / rn * (1.0 - j2_term)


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
    """U(r) = V(r) - omega^2 (x^2 + y^2)/2, with specific_force = -grad U (V: :func:`gravity_potential`)."""
    x, y = _c(r, 0, axis), _c(r, 1, axis)
    return gravity_potential(r, earth, axis) - 0.5 * earth.omega**2 * (x * x + y * y)


def effective_potential_increment(
    r_ref: Float[Array, "N 3"], dr: Float[Array, "N 3"], earth: Earth
) -> Float[Array, " N"]:
    """U(r_ref + dr) - U(r_ref) without cancellation (J/kg), (N, 3) arrays.

    U is 6e7 J/kg at the anchor and a metre moves it by 10 J/kg, so the
    difference of two evaluations would lose half the digits. Every term is
    differenced in closed form instead: with s = 1/|r| and u = z/|r|,
    V = -mu s + (mu J2 R^2 / 2) s^3 (3 u^2 - 1) and
    Delta(a b) = Delta(a) b + a_ref Delta(b).
    """
    dlen, n_ref, n_new = norm_increment(r_ref, dr)
    ds = -dlen / (n_new * n_ref)  # 1/|r| - 1/|r_ref|
    s_ref, s_new = 1.0 / n_ref, 1.0 / n_new
    point_mass = -earth.mu * ds
    x, dxy = r_ref[:, :2], dr[:, :2]
    centrifugal = -0.5 * earth.omega**2 * jnp.sum(dxy * (2.0 * x + dxy), axis=-1)
    if earth.j2 is None:
        return point_mass + centrifugal
    z_ref, dz = r_ref[:, 2], dr[:, 2]
    u_ref, u_new = z_ref * s_ref, (z_ref + dz) * s_new
    du = (dz * n_ref - z_ref * dlen) / (n_new * n_ref)  # u - u_ref
    ds3 = ds * (s_new * s_new + s_new * s_ref + s_ref * s_ref)
    d_shape = 3.0 * du * (u_new + u_ref)  # Delta(3 u^2 - 1)
    j2 = 0.5 * earth.mu * earth.j2 * earth.radius**2 * (ds3 * (3.0 * u_new**2 - 1.0) + s_ref**3 * d_shape)
    return point_mass + j2 + centrifugal


def norm_increment(a: Float[Array, "N 3"], b: Float[Array, "N 3"]):
    """(|a + b| - |a|, |a|, |a + b|), the first without cancellation: (2 a.b + |b|^2) / (|a + b| + |a|)."""
    na = safe_norm(a)
    nab = safe_norm(a + b)
    num = 2.0 * jnp.sum(a * b, axis=-1) + jnp.sum(b * b, axis=-1)
    den = nab + na
    return jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 0.0), na, nab


def third_body_tide(
    r: Float[Array, "... 3"], r_body: Float[Array, "3"], mu_body, axis: int = -1
) -> Float[Array, "... 3"]:
    """Tidal acceleration of a third body at ``r_body`` (MODEL.md 9), per unit mass (m/s^2).

    mu_b ((r_b - r)/|r_b - r|^3 - r_b/|r_b|^3): the body's pull at r less its pull
    on the Earth's centre (the frame's origin falls toward the body too). The
    two terms nearly cancel (for the Sun at r = 1e8 m, to 3 digits), so it is
    evaluated in Battin's form, -(mu_b/|r_b - r|^3) (r + f(q) r_b) with
    q = r.(r - 2 r_b)/|r_b|^2 and f(q) = (1 + q)^(3/2) - 1 = q (3 + 3q + q^2)/(1 + (1 + q)^(3/2)),
    which has no cancellation.
    """
    shape = [1] * jnp.ndim(r)
    shape[axis] = 3
    rb = jnp.reshape(r_body, shape)
    rb2 = jnp.sum(r_body * r_body)
    q = dot(r, r - 2.0 * rb, axis) / rb2
    s = (1.0 + q) * jnp.sqrt(1.0 + q)  # (1 + q)^(3/2); a sqrt vectorises, a pow does not
    f = q * (3.0 + 3.0 * q + q * q) / (1.0 + s)
    inv_d3 = 1.0 / (rb2**1.5 * s)  # |r_b - r|^2 = |r_b|^2 (1 + q)
    return -_expand(mu_body * inv_d3, axis) * (r + _expand(f, axis) * rb)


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
