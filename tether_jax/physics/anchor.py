"""Anchor motion on the Earth's surface, open-loop (MODEL.md 10; off by default).

An ocean platform moves the anchor by east and north offsets e(t), n(t) (m)
on the sphere of the anchor's radius R (R_E for the paper's anchor):

    r_0(t) = R (cos(theta0 + n/R) cos(e/(R cos theta0)),
                cos(theta0 + n/R) sin(e/(R cos theta0)),
                sin(theta0 + n/R)),

rotated about z by the anchor's longitude (zero for the equilibria of this
project), theta0 the anchor's latitude. :class:`AnchorMotion` writes the
offsets as a sine series on a window [t_a, t_b] with the sin^3 window of
:mod:`tether_jax.physics.profiles`:

    e(t) = sum_k (a_k phi_k(u) + b_k psi_k(u)),  u = (t - t_a)/(t_b - t_a) in [0, 1],
    phi_k(u) = sin^3(pi u) sin(k pi u),  psi_k(u) = sin^3(pi u) cos((k - 1) pi u),

and n(t) the same with its own coefficients (m). Each basis function and its
first two derivatives vanish at u = 0 and u = 1, so the offsets are C2, zero
with zero velocity before t_a (t_a >= 0: at t = 0 too) and after t_b (the
platform comes back). The coefficients are dynamic leaves: a gradient can
move them. The platform's bounds |e|, |n| <= D_max and
sqrt(e'^2 + n'^2) <= V_max (defaults 10 km, 2 m/s) are checked on
construction on a fine grid of the window (concrete coefficients only).

Spring 0 then joins r_0(t) to node 0: :func:`anchor_kinematics` gives
delta_0(t) = r_0(t) - r_0 in closed form (no 6e6 m cancellation),
r_0'(t) and r_0''(t) (by ``jax.jvp``). The anchor's power on the tether,
-(force of spring 0 on the anchor) . r_0'(t), rides on the climb state as
``ClimbState.anchor_work``; with it the Jacobi balance reads
d/dt H = drive + damping + damper + anchor power. With
``TetherSystem.anchor_motion = None`` (the default) nothing here is evaluated.

The feedback law (:mod:`tether_jax.physics.anchor_feedback`) carries the
offsets in the climb's state; the field then puts an :class:`AnchorPose`
(offsets and commanded rates at that instant) on the system, and
:func:`anchor_kinematics` takes the same sphere formula from it.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._base.validate import check_positive, check_range, is_concrete

__all__ = [
    "DEFAULT_MAX_ANCHOR_OFFSET",
    "DEFAULT_MAX_ANCHOR_SPEED",
    "AnchorMotion",
    "AnchorPose",
    "anchor_kinematics",
    "anchor_offset",
]

#: D_max, the platform's largest east or north offset (m)
DEFAULT_MAX_ANCHOR_OFFSET = 10e3
#: V_max, the platform's largest speed (m/s)
DEFAULT_MAX_ANCHOR_SPEED = 2.0
#: points of the grid the bounds are checked on
_CHECK_POINTS = 4001


def _series(u, sine, cosine):
    """sum_k a_k phi_k(u) + b_k psi_k(u) at scalar u in [0, 1] (the profiles' basis)."""
    k = jnp.arange(1, jnp.shape(sine)[-1] + 1, dtype=jnp.float64)
    w = jnp.sin(jnp.pi * u) ** 3
    return w * jnp.sum(sine * jnp.sin(k * jnp.pi * u) + cosine * jnp.cos((k - 1.0) * jnp.pi * u))


def _f64(x):
    return jnp.asarray(x, jnp.float64)


class AnchorMotion(eqx.Module):
    """Open-loop east/north offsets of the anchor (m), a sine series on [start_time, end_time].

    Attributes:
        east_sine, east_cosine: (K,) a_k, b_k of e(t) (m).
        north_sine, north_cosine: (K,) the same for n(t) (m).
        start_time, end_time: the window t_a >= 0, t_b > t_a (s); zero offset outside it.
        max_offset: D_max (m, static), the bound on |e| and |n|.
        max_speed: V_max (m/s, static), the bound on sqrt(e'^2 + n'^2).
    """

    east_sine: Float[Array, " K"] = eqx.field(converter=_f64)
    east_cosine: Float[Array, " K"] = eqx.field(converter=_f64)
    north_sine: Float[Array, " K"] = eqx.field(converter=_f64)
    north_cosine: Float[Array, " K"] = eqx.field(converter=_f64)
    start_time: Float[Array, ""] = eqx.field(converter=_f64, default=0.0)
    end_time: Float[Array, ""] = eqx.field(converter=_f64, default=86400.0)
    max_offset: float = eqx.field(static=True, default=DEFAULT_MAX_ANCHOR_OFFSET)
    max_speed: float = eqx.field(static=True, default=DEFAULT_MAX_ANCHOR_SPEED)

    def __check_init__(self):
        shapes = {
            jnp.shape(x) for x in (self.east_sine, self.east_cosine, self.north_sine, self.north_cosine)
        }
        if len(shapes) != 1 or len(next(iter(shapes))) != 1:
            raise ValueError(
                f"AnchorMotion coefficients must be 1-D of one length K, got shapes {sorted(shapes)}"
            )
        check_positive("AnchorMotion.max_offset", self.max_offset, "m")
        check_positive("AnchorMotion.max_speed", self.max_speed, "m/s")
        check_range("AnchorMotion.start_time", self.start_time, 0.0, np.inf, "s")
        if is_concrete(self.start_time) and is_concrete(self.end_time):
            t_a, t_b = float(self.start_time), float(self.end_time)
            if not (np.isfinite(t_b) and t_b > t_a):
                raise ValueError(
                    f"AnchorMotion.end_time = {t_b} is invalid: valid range is ({t_a}, inf) s "
                    "(after start_time)"
                )
        leaves = (
            self.east_sine,
            self.east_cosine,
            self.north_sine,
            self.north_cosine,
            self.start_time,
            self.end_time,
        )
        if all(is_concrete(x) for x in leaves):
            self._check_bounds()

    def _check_bounds(self):
        coeffs = np.concatenate(
            [np.asarray(x) for x in (self.east_sine, self.east_cosine, self.north_sine, self.north_cosine)]
        )
        if not np.all(np.isfinite(coeffs)):
            raise ValueError("AnchorMotion coefficients must be finite")
        t = jnp.linspace(self.start_time, self.end_time, _CHECK_POINTS)
        (e, n), (de, dn) = jax.vmap(self.offsets_and_rates)(t)
        offset = float(jnp.max(jnp.maximum(jnp.abs(e), jnp.abs(n))))
        if offset > self.max_offset:
            raise ValueError(
                f"AnchorMotion offset max(|e|, |n|) = {offset:.6g} m is invalid: valid range is "
                f"[0, {self.max_offset:.6g}] m (max_offset, D_max)"
            )
        speed = float(jnp.max(jnp.sqrt(de**2 + dn**2)))
        if speed > self.max_speed:
            raise ValueError(
                f"AnchorMotion speed max sqrt(e'^2 + n'^2) = {speed:.6g} m/s is invalid: valid range is "
                f"[0, {self.max_speed:.6g}] m/s (max_speed, V_max)"
            )

    @classmethod
    def still(cls, k: int, **kwargs) -> AnchorMotion:
        """No motion, with K = ``k`` zero coefficients (a starting point for a design)."""
        z = jnp.zeros(k)
        return cls(z, z, z, z, **kwargs)

    def offsets(self, t) -> tuple[Float[Array, ""], Float[Array, ""]]:
        """(e(t), n(t)) (m), zero outside the window."""
        t = jnp.asarray(t, jnp.float64)
        u = jnp.clip((t - self.start_time) / (self.end_time - self.start_time), 0.0, 1.0)
        return _series(u, self.east_sine, self.east_cosine), _series(u, self.north_sine, self.north_cosine)

    def offsets_and_rates(self, t):
        """((e, n), (e', n')) at t (m, m/s), the rates by ``jax.jvp``."""
        t = jnp.asarray(t, jnp.float64)
        return jax.jvp(self.offsets, (t,), (jnp.ones_like(t),))

    def max_offset_and_speed(self, points: int = _CHECK_POINTS) -> tuple[float, float]:
        """(max(|e|, |n|) in m, max sqrt(e'^2 + n'^2) in m/s) on a grid of the window (concrete only)."""
        t = jnp.linspace(self.start_time, self.end_time, points)
        (e, n), (de, dn) = jax.vmap(self.offsets_and_rates)(t)
        return float(jnp.max(jnp.maximum(jnp.abs(e), jnp.abs(n)))), float(jnp.max(jnp.sqrt(de**2 + dn**2)))


def _delta(anchor, east, north):
    """r_0(e, n) - r_0 for the anchor at ``anchor`` (3,), in closed form (m): no cancellation."""
    radius = jnp.sqrt(jnp.sum(anchor * anchor))
    horizontal = jnp.sqrt(anchor[0] ** 2 + anchor[1] ** 2)
    lat = jnp.arctan2(anchor[2], horizontal)
    lon = jnp.arctan2(anchor[1], anchor[0])
    nu = north / radius  # the latitude step
    phi = east / (radius * jnp.cos(lat))  # the longitude step
    s_half = jnp.sin(0.5 * nu)
    c_new = jnp.cos(lat + nu)
    # cos(lat + nu) cos(phi) - cos(lat) = -2 cos(lat + nu) sin^2(phi/2) - 2 sin(lat + nu/2) sin(nu/2)
    dx = -2.0 * c_new * jnp.sin(0.5 * phi) ** 2 - 2.0 * jnp.sin(lat + 0.5 * nu) * s_half
    dy = c_new * jnp.sin(phi)
    dz = 2.0 * jnp.cos(lat + 0.5 * nu) * s_half  # sin(lat + nu) - sin(lat)
    # Rotate the local (longitude-0) offset by the anchor's longitude.
    cl, sl = jnp.cos(lon), jnp.sin(lon)
    return radius * jnp.stack([cl * dx - sl * dy, sl * dx + cl * dy, dz])


class AnchorPose(eqx.Module):
    """The platform's offsets and velocity at one instant (m, m/s): what the climb field puts on
    the system for a feedback anchor (:mod:`tether_jax.physics.anchor_feedback`), whose offsets
    are part of the state rather than functions of t.

    Attributes:
        east, north: e, n (m).
        east_rate, north_rate: e', n' (m/s), the law's commanded velocity.
    """

    east: Float[Array, ""]
    north: Float[Array, ""]
    east_rate: Float[Array, ""]
    north_rate: Float[Array, ""]

    def kinematics(self, anchor):
        """(delta_0, r_0', r_0'') (m, m/s, m/s^2) of the anchor at rest at ``anchor`` (3,): the same
        sphere formula as the open loop, the rates by ``jax.jvp`` along (e', n'); r_0'' with
        e'' = n'' = 0 (only the sphere's curvature: the platform's acceleration is a derivative
        of the law the field has not yet evaluated; it enters only the friction parking's hold)."""
        rates = (self.east_rate, self.north_rate)

        def position_and_velocity(e, n):
            return jax.jvp(lambda a, b: _delta(anchor, a, b), (e, n), rates)

        (delta, velocity), (_, acceleration) = jax.jvp(position_and_velocity, (self.east, self.north), rates)
        return delta, velocity, acceleration


def anchor_offset(system, t) -> Float[Array, "3"]:
    """delta_0(t) = r_0(t) - r_0 (m) of ``system`` (a TetherSystem with ``anchor_motion``)."""
    if isinstance(system.anchor_motion, AnchorPose):
        return _delta(system.anchor, system.anchor_motion.east, system.anchor_motion.north)
    east, north = system.anchor_motion.offsets(t)
    return _delta(system.anchor, east, north)


def anchor_kinematics(system, t):
    """(delta_0(t), r_0'(t), r_0''(t)) (m, m/s, m/s^2): the anchor's offset, velocity and
    acceleration in the rotating frame, the derivatives by ``jax.jvp``.

    An :class:`AnchorPose` (a feedback anchor's state, put on by the climb field) needs no t.
    Raises ValueError when ``t`` is None for the open loop (the field then needs the time), and
    for a feedback law without its pose (its offsets are part of the climb's state).
    """
    motion = system.anchor_motion
    if isinstance(motion, AnchorPose):
        return motion.kinematics(system.anchor)
    if not isinstance(motion, AnchorMotion):
        raise ValueError(
            f"anchor_motion = {type(motion).__name__}: a feedback anchor's offsets are part of the climb's "
            "state (ClimbState.anchor_offset); only the climb field (climb_field, climb_energy) can place it"
        )
    if t is None:
        raise ValueError("this system has anchor_motion: the vector field and the energy need the time t")
    t = jnp.asarray(t, jnp.float64)
    one = jnp.ones_like(t)

    def position_and_velocity(s):
        return jax.jvp(lambda q: anchor_offset(system, q), (s,), (one,))

    (delta, velocity), (_, acceleration) = jax.jvp(position_and_velocity, (t,), (one,))
    return delta, velocity, acceleration
