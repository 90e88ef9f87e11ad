"""A climber speed profile that may pause and reverse (MODEL.md 10; issue 21 item 1).

:class:`ReversingSpeedProfile` is the half-sine profile (36)-(37) stretched in
time by 1 + s (the trip time T = T_0 (1 + s), 0 <= s <= the stated bound,
default +10 %), plus a displacement perturbation that vanishes at both ends
of the trip window:

    H(t) = H_0(t_0 + tau / (1 + s)) + v_c T sum_k (a_k phi_k(u) + b_k psi_k(u)),
    u = tau / T,  tau = t - t_0,
    phi_k(u) = sin^3(pi u) sin(k pi u),  psi_k(u) = sin^3(pi u) cos((k - 1) pi u),  k = 1..K,

and V = dH/dt. Every basis function and its first two derivatives vanish at
u = 0 and u = 1, so the distance H_f is the base profile's exactly, V(t) is as
smooth at the start and arrival as the base, and nothing limits V from below:
with coefficients of order 1 the climber pauses and backs up (Williams &
Ockels 2010). The coefficients and s are dynamic leaves a gradient can move.
The PI drive tracks V as it tracks any profile (MODEL.md 7); its work is in
the climb's books (``ElevatorState.drive_work``). The native climb kernel has
only the half-sine profile built in: a climb with this profile steps with the
pure-JAX solvers (``climb_solvers`` sends every other profile type there).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._base.validate import check_range, is_concrete
from .control import SpeedProfile

__all__ = ["DEFAULT_MAX_TRIP_INCREASE", "ReversingSpeedProfile"]

#: the default bound on the trip time's increase over the base profile's (a fraction: +10 %)
DEFAULT_MAX_TRIP_INCREASE = 0.1


def _basis(u, sine, cosine):
    """sum_k a_k phi_k(u) + b_k psi_k(u) (see the module docstring), at scalar u."""
    k = jnp.arange(1, jnp.shape(sine)[-1] + 1, dtype=jnp.float64)
    w = jnp.sin(jnp.pi * u) ** 3
    return w * jnp.sum(sine * jnp.sin(k * jnp.pi * u) + cosine * jnp.cos((k - 1.0) * jnp.pi * u))


class ReversingSpeedProfile(eqx.Module):
    """The base profile stretched by 1 + ``stretch`` in time, plus a zero-net-distance perturbation.

    Attributes:
        base: the half-sine :class:`SpeedProfile` (distance, cruise speed, ramps, start time).
        sine: (K,) a_k, dimensionless (the displacement in units of v_c T).
        cosine: (K,) b_k, the same.
        stretch: s >= 0, the trip time's relative increase over the base's.
        max_trip_increase: the bound on s (static; default +10 %), checked on construction.
    """

    base: SpeedProfile
    sine: Float[Array, " K"] = eqx.field(converter=lambda x: jnp.asarray(x, jnp.float64))
    cosine: Float[Array, " K"] = eqx.field(converter=lambda x: jnp.asarray(x, jnp.float64))
    stretch: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.0)
    max_trip_increase: float = eqx.field(static=True, default=DEFAULT_MAX_TRIP_INCREASE)

    def __check_init__(self):
        if not isinstance(self.base, SpeedProfile):
            raise ValueError(
                f"ReversingSpeedProfile.base must be a SpeedProfile, got {type(self.base).__name__}"
            )
        if jnp.ndim(self.sine) != 1 or jnp.shape(self.sine) != jnp.shape(self.cosine):
            raise ValueError(
                f"ReversingSpeedProfile.sine and .cosine must be 1-D of one length K, got shapes "
                f"{jnp.shape(self.sine)} and {jnp.shape(self.cosine)}"
            )
        bound = float(self.max_trip_increase)
        if not (np.isfinite(bound) and bound >= 0):
            raise ValueError(
                f"ReversingSpeedProfile.max_trip_increase = {bound} is invalid: valid range is [0, inf)"
            )
        check_range("ReversingSpeedProfile.stretch", self.stretch, 0.0, bound)
        if is_concrete(self.sine) and is_concrete(self.cosine):
            if not (
                np.all(np.isfinite(np.asarray(self.sine))) and np.all(np.isfinite(np.asarray(self.cosine)))
            ):
                raise ValueError("ReversingSpeedProfile.sine and .cosine must be finite")

    @classmethod
    def flat(cls, base: SpeedProfile, k: int, **kwargs) -> ReversingSpeedProfile:
        """The base profile itself, with K = ``k`` zero coefficients."""
        return cls(base, jnp.zeros(k), jnp.zeros(k), **kwargs)

    distance = property(lambda self: self.base.distance)
    cruise_speed = property(lambda self: self.base.cruise_speed)
    accel_distance = property(lambda self: self.base.accel_distance)
    start_time = property(lambda self: self.base.start_time)

    @property
    def accel_time(self) -> Float[Array, ""]:
        """The acceleration ramp's duration in this profile's (stretched) time (s). The step plans
        put their fine ramp steps there: without it (until 2026-12-17) a design's ramp ran at the
        100 s steps, and the energy books were off by 2.5e7 J by t = 900 s at n = 100 and 1000."""
        return self.base.accel_time * (1.0 + self.stretch)

    @property
    def decel_time(self) -> Float[Array, ""]:
        """The deceleration ramp's duration in this profile's (stretched) time (s)."""
        return self.base.decel_time * (1.0 + self.stretch)

    @property
    def travel_time(self) -> Float[Array, ""]:
        """T = T_0 (1 + s) (s), at most T_0 (1 + max_trip_increase)."""
        return self.base.travel_time * (1.0 + self.stretch)

    @property
    def end_time(self) -> Float[Array, ""]:
        return self.base.start_time + self.travel_time

    def _perturbation(self, t):
        """The added distance v_c T sum_k (...) at time t (m); zero outside the trip window."""
        travel = self.travel_time
        u = jnp.clip((t - self.base.start_time) / travel, 0.0, 1.0)
        return self.base.cruise_speed * travel * _basis(u, self.sine, self.cosine)

    def _base_time(self, t):
        return self.base.start_time + (t - self.base.start_time) / (1.0 + self.stretch)

    def travelled(self, t) -> Float[Array, ""]:
        """H(t), the distance covered by time t (m)."""
        return self.base.travelled(self._base_time(t)) + self._perturbation(t)

    def speed(self, t) -> Float[Array, ""]:
        """V(t) = dH/dt (m/s); may be zero or negative during the trip, zero outside it."""
        t = jnp.asarray(t, jnp.float64)
        base = self.base.speed(self._base_time(t)) / (1.0 + self.stretch)
        inside = (t > self.base.start_time) & (t < self.end_time)
        _, extra = jax.jvp(self._perturbation, (t,), (jnp.ones_like(t),))
        return base + jnp.where(inside, extra, 0.0)
