"""The anchor's feedback law: the platform's velocity a law of measured quantities (MODEL.md 10).

An ocean platform moves the anchor by east and north offsets e, n (m) on the
sphere of the anchor's radius (the open loop's formula,
:mod:`tether_jax.physics.anchor`), but here e, n are part of the climb's state
(``ClimbState.anchor_offset``) and their rates are a law of what a platform can
measure: the counterweight's displacement from equilibrium and its velocity,
its lateral (east, y) component y_c, y_c' and its in-plane one along the climb
geometry's "vertical" unit vector z_c, z_c':

    u_e = w(t) (k_e y_c + c_e y_c') - k_0e e,
    u_n = w(t) (k_n z_c + c_n z_c') - k_0n n,

w(t) the active window [t_a, t_b] with C2 smoothstep ramps of ``ramp_time``
at both ends (zero outside it; the return terms -k_0 e, -k_0 n act always and
bring the platform back). Sign: the force of spring 0 on the anchor points
toward node 1, whose lateral offset has the counterweight's sign in the
tether's lowest modes, so positive k_e moves the platform after the swing and
its power -F . r_0' on the tether is negative: it takes energy out (measured,
``tests/test_anchor_feedback.py``). The rate gains c shift the phase
(-F . r_0' averages to zero over a cycle for velocity feedback alone).

The bounds hold by construction and smoothly (everything here is C2 in the
state, the gains and the window, so a gradient passes):

1. the offset barrier: as |e| nears D_max the outward part of u_e is removed,
   u_e <- u_e - b(|e|) p(u_e sgn e) sgn e, with b the C2 smoothstep from 0 at
   |e| = (1 - :data:`BARRIER_WIDTH`) D_max to 1 at D_max and
   p(x) = (x + sqrt(x^2 + w^2)) / 2 >= max(x, 0) a smooth positive part
   (w = :data:`_SOFT` V_max): at |e| >= D_max the rate points inward, so
   |e| <= D_max; n likewise;
2. the speed saturation: (e', n') = V_max tanh(|u|/V_max) u/|u| (|u| a safe
   norm), so sqrt(e'^2 + n'^2) < V_max. It scales u by a positive factor, so
   the barrier's inward rate stays inward.

Defaults D_max = 10 km, V_max = 2 m/s (:data:`DEFAULT_MAX_ANCHOR_OFFSET`,
:data:`DEFAULT_MAX_ANCHOR_SPEED`). The gains, the window and the ramp time are
dynamic leaves; D_max and V_max are static. The climb field evaluates the law
(:meth:`AnchorFeedback.pose`) and puts the resulting
:class:`tether_jax.physics.anchor.AnchorPose` on the system; the anchor's work
book (``ClimbState.anchor_work``) and the Jacobi balance are the open loop's.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._base.validate import check_finite, check_nonnegative, check_positive, check_range, is_concrete
from .anchor import DEFAULT_MAX_ANCHOR_OFFSET, DEFAULT_MAX_ANCHOR_SPEED, AnchorPose

__all__ = ["BARRIER_WIDTH", "AnchorFeedback", "saturate"]

#: the barrier acts on the outer BARRIER_WIDTH x D_max of the offset range
BARRIER_WIDTH = 0.1
#: the smooth positive part's and the safe norm's width, in units of V_max
_SOFT = 1e-3


def _f64(x):
    return jnp.asarray(x, jnp.float64)


def _smoothstep(x):
    """The C2 step 10 x^3 - 15 x^4 + 6 x^5 of x clipped to [0, 1]."""
    x = jnp.clip(x, 0.0, 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def _barrier(u, x, max_offset, soft):
    """u with its outward part (along sgn x) removed smoothly as |x| nears ``max_offset``."""
    b = _smoothstep((jnp.abs(x) - (1.0 - BARRIER_WIDTH) * max_offset) / (BARRIER_WIDTH * max_offset))
    side = jnp.sign(x)  # b = 0 near x = 0, so the sign's jump never shows
    out = u * side
    positive = 0.5 * (out + jnp.sqrt(out * out + soft * soft))
    return u - b * positive * side


def saturate(u_e, u_n, east, north, max_offset, max_speed):
    """The bounded rates (e', n') of the command (u_e, u_n) at offsets (e, n): the barrier, then
    the speed saturation (see the module docstring); both smooth, both held by construction."""
    soft = _SOFT * max_speed
    u_e = _barrier(u_e, east, max_offset, soft)
    u_n = _barrier(u_n, north, max_offset, soft)
    size = jnp.sqrt(u_e * u_e + u_n * u_n + soft * soft)  # safe norm: > 0, smooth at u = 0
    factor = max_speed * jnp.tanh(size / max_speed) / size
    return factor * u_e, factor * u_n


class AnchorFeedback(eqx.Module):
    """The platform's velocity as a law of the counterweight's measured motion (see the module docstring).

    Attributes:
        east_gain, east_rate_gain: k_e (1/s) and c_e (-) on the counterweight's lateral (y)
            displacement and velocity.
        north_gain, north_rate_gain: k_n (1/s), c_n (-) on its "vertical" component
            (:attr:`tether_jax.physics.climber.ClimbGeometry.vertical`).
        east_return, north_return: k_0e, k_0n >= 0 (1/s), the pull back to the rest position.
        start_time, end_time: the active window t_a >= 0, t_b > t_a (s).
        ramp_time: the smooth on and off ramps' length (s, > 0).
        max_offset: D_max (m, static), the bound on |e| and |n|.
        max_speed: V_max (m/s, static), the bound on sqrt(e'^2 + n'^2).
    """

    east_gain: Float[Array, ""] = eqx.field(converter=_f64, default=0.0)
    east_rate_gain: Float[Array, ""] = eqx.field(converter=_f64, default=0.0)
    north_gain: Float[Array, ""] = eqx.field(converter=_f64, default=0.0)
    north_rate_gain: Float[Array, ""] = eqx.field(converter=_f64, default=0.0)
    east_return: Float[Array, ""] = eqx.field(converter=_f64, default=0.0)
    north_return: Float[Array, ""] = eqx.field(converter=_f64, default=0.0)
    start_time: Float[Array, ""] = eqx.field(converter=_f64, default=0.0)
    end_time: Float[Array, ""] = eqx.field(converter=_f64, default=np.inf)
    ramp_time: Float[Array, ""] = eqx.field(converter=_f64, default=600.0)
    max_offset: float = eqx.field(static=True, default=DEFAULT_MAX_ANCHOR_OFFSET)
    max_speed: float = eqx.field(static=True, default=DEFAULT_MAX_ANCHOR_SPEED)

    def __check_init__(self):
        for name in ("east_gain", "east_rate_gain", "north_gain", "north_rate_gain"):
            check_finite(f"AnchorFeedback.{name}", getattr(self, name))
        check_nonnegative("AnchorFeedback.east_return", self.east_return, "1/s")
        check_nonnegative("AnchorFeedback.north_return", self.north_return, "1/s")
        check_positive("AnchorFeedback.max_offset", self.max_offset, "m")
        check_positive("AnchorFeedback.max_speed", self.max_speed, "m/s")
        check_positive("AnchorFeedback.ramp_time", self.ramp_time, "s")
        check_range("AnchorFeedback.start_time", self.start_time, 0.0, np.inf, "s")
        if is_concrete(self.start_time) and is_concrete(self.end_time):
            t_a, t_b = float(self.start_time), float(self.end_time)
            if np.isnan(t_b) or not t_b > t_a:
                raise ValueError(
                    f"AnchorFeedback.end_time = {t_b} is invalid: valid range is ({t_a}, inf] s (after start_time)"
                )

    @classmethod
    def off(cls, **kwargs) -> AnchorFeedback:
        """Zero gains: the platform stays at rest (the fixed anchor)."""
        return cls(**kwargs)

    def window(self, t) -> Float[Array, ""]:
        """w(t) in [0, 1]: 0 outside [t_a, t_b], 1 inside but for the C2 ramps of ``ramp_time``."""
        t = jnp.asarray(t, jnp.float64)
        on = _smoothstep((t - self.start_time) / self.ramp_time)
        off = jnp.where(
            jnp.isfinite(self.end_time), _smoothstep((self.end_time - t) / self.ramp_time), 1.0
        )
        return on * off

    def rates(self, t, east, north, lateral, lateral_rate, vertical, vertical_rate):
        """(e', n') (m/s): the law at time t, offsets (e, n) (m), and the counterweight's measured
        lateral and vertical displacement (m) and velocity (m/s), bounded (:func:`saturate`)."""
        w = self.window(t)
        u_e = w * (self.east_gain * lateral + self.east_rate_gain * lateral_rate) - self.east_return * east
        u_n = w * (self.north_gain * vertical + self.north_rate_gain * vertical_rate) - self.north_return * north
        return saturate(u_e, u_n, east, north, self.max_offset, self.max_speed)

    def pose(self, t, offsets, displacement, velocity, vertical) -> AnchorPose:
        """The :class:`AnchorPose` at time t of the platform at ``offsets`` (2,) = (e, n) (m), the
        counterweight at ``displacement`` (3,) from equilibrium with ``velocity`` (3,), and the
        geometry's ``vertical`` unit vector (3,)."""
        east, north = offsets[0], offsets[1]
        de, dn = self.rates(
            t,
            east,
            north,
            displacement[1],
            velocity[1],
            jnp.dot(displacement, vertical),
            jnp.dot(velocity, vertical),
        )
        return AnchorPose(east, north, de, dn)
