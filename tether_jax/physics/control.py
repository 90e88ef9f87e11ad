"""The climber's speed profile and its PI controller (MODEL.md section 7; paper eq. 36-38).

The profile V(t) is the speed along the tether the controller tracks: a
half-sine ramp up over T_a = 2 H_a / v_c, a cruise at v_c for
T_c = (H_f - H_a) / v_c - T_d / 2, and a half-sine ramp down over T_d (36)-(37),
so that the distance travelled is exactly H_f. The controller's drive force
along the tether tangent t is

    F_p = F_ff + K_P (V - V_e) + K_I * integral(V - V_e) dt            (38)

with V_e the elevator's speed relative to the tether and the feed-forward
F_ff = -m_e (specific force on the elevator) . t. The paper prints the error as
V_e - V, which pushes the wrong way (MODEL.md section 7); this is the sign that
tracks. The integral is a state variable of the simulation.

Everything here is a pure function of its arguments, written with ``jnp.where``
(no Python control flow on traced values), so it is jit-, vmap- and
grad-compatible.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._base.validate import check_nonnegative, check_positive, is_concrete

__all__ = ["PIGains", "ShapedSpeedProfile", "SpeedProfile", "drive_force"]


class SpeedProfile(eqx.Module):
    """The three-phase half-sine speed profile (36)-(37), with its travel distance.

    Attributes:
        distance: H_f, the distance to travel along the tether (m).
        cruise_speed: v_c (m/s).
        accel_distance: H_a, the distance covered while accelerating (the paper's
            "atmosphere height"), so T_a = 2 H_a / v_c (m). Default 25 km
            (T_a = 1000 s at 50 m/s).
        decel_time: T_d, the duration of the ramp down (s); the paper's 1000 s,
            equivalently T_d = pi v_c / (2 a_max).
        start_time: when the climber leaves (s); parked before.
    """

    distance: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    cruise_speed: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=50.0)
    accel_distance: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=25e3)
    decel_time: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=1000.0)
    start_time: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.0)

    def __check_init__(self):
        check_positive("SpeedProfile.distance", self.distance, "m")
        check_positive("SpeedProfile.cruise_speed", self.cruise_speed, "m/s")
        check_positive("SpeedProfile.accel_distance", self.accel_distance, "m")
        check_positive("SpeedProfile.decel_time", self.decel_time, "s")
        check_nonnegative("SpeedProfile.start_time", self.start_time, "s")
        if is_concrete(self.distance) and is_concrete(self.accel_distance) and jnp.ndim(self.distance) == 0:
            hf, ha = float(self.distance), float(self.accel_distance)
            if ha > hf / 2:
                raise ValueError(
                    f"SpeedProfile.accel_distance = {ha} is invalid: valid range is (0, {hf / 2}] m "
                    f"(at most half the distance H_f = {hf} m)"
                )
            tc = float(self.cruise_time)
            if tc < 0:
                vc, td = float(self.cruise_speed), float(self.decel_time)
                raise ValueError(
                    f"SpeedProfile.decel_time = {td} s is invalid: the cruise time (H_f - H_a)/v_c - T_d/2 "
                    f"= {tc:.6g} s is negative; valid range is (0, {2 * (hf - ha) / vc:.6g}] s at "
                    f"v_c = {vc} m/s"
                )

    @property
    def accel_time(self) -> Float[Array, ""]:
        """T_a = 2 H_a / v_c (s)."""
        return 2.0 * self.accel_distance / self.cruise_speed

    @property
    def cruise_time(self) -> Float[Array, ""]:
        """T_c = (H_f - H_a) / v_c - T_d / 2 (s), eq. (37)."""
        return (self.distance - self.accel_distance) / self.cruise_speed - 0.5 * self.decel_time

    @property
    def travel_time(self) -> Float[Array, ""]:
        """T_a + T_c + T_d (s): the climb time."""
        return self.accel_time + self.cruise_time + self.decel_time

    @property
    def end_time(self) -> Float[Array, ""]:
        """The arrival time, start_time + T_a + T_c + T_d (s)."""
        return self.start_time + self.travel_time

    def speed(self, t) -> Float[Array, ""]:
        """V(t), eq. (36): zero before the start and after arrival (m/s)."""
        tau = t - self.start_time
        ta, tc, td, vc = self.accel_time, self.cruise_time, self.decel_time, self.cruise_speed
        tac = ta + tc
        up = 0.5 * vc * (1.0 - jnp.cos(jnp.pi * tau / ta))
        down = 0.5 * vc * (1.0 - jnp.cos(jnp.pi * (tau - tac + td) / td))
        v = jnp.where(tau < ta, up, jnp.where(tau <= tac, vc, down))
        return jnp.where((tau <= 0) | (tau >= tac + td), 0.0, v)

    def travelled(self, t) -> Float[Array, ""]:
        """The distance the profile has covered by time t, the integral of V (m)."""
        tau = t - self.start_time
        ta, tc, td, vc = self.accel_time, self.cruise_time, self.decel_time, self.cruise_speed
        tac = ta + tc
        s_up = 0.5 * vc * (tau - ta / jnp.pi * jnp.sin(jnp.pi * tau / ta))
        s_cruise = 0.5 * vc * ta + vc * (tau - ta)
        u = tau - tac
        # Phase 3: V = vc (1 + cos(pi u / td)) / 2.
        s_down = 0.5 * vc * ta + vc * tc + 0.5 * vc * (u + td / jnp.pi * jnp.sin(jnp.pi * u / td))
        s = jnp.where(tau < ta, s_up, jnp.where(tau <= tac, s_cruise, s_down))
        return jnp.where(tau <= 0, 0.0, jnp.where(tau >= tac + td, self.distance, s))


def _harmonics(u, sine, cosine):
    """m(u) = sin^2(pi u) (sum_k s_k sin(2 pi k u) + sum_k c_k cos(2 pi (k + 1) u)), k = 1..K, and its integral from 0.

    Every term has zero mean over [0, 1] (the sine terms are odd about u = 1/2;
    sin^2(pi u) cos(2 pi j u) integrates to 0 for j >= 2), and m and m' vanish
    at u = 0 and u = 1. Written as sums of plain harmonics,
    sin^2(pi u) sin(2 pi k u) = sin(2 pi k u)/2 - (sin(2 pi (k+1) u) + sin(2 pi (k-1) u))/4,
    and likewise for the cosines, so the integral is closed-form.
    """
    k = jnp.arange(1, jnp.shape(sine)[-1] + 1, dtype=jnp.float64)
    j = k + 1.0
    tau = 2.0 * jnp.pi
    uu = jnp.asarray(u)[..., None]
    value = jnp.sin(jnp.pi * uu) ** 2 * (
        sine * jnp.sin(tau * k * uu) + cosine * jnp.cos(tau * j * uu)
    )

    def int_sin(m):  # integral of sin(2 pi m u) from 0 to u (m >= 0)
        safe = jnp.where(m > 0, m, 1.0)
        return jnp.where(m > 0, (1.0 - jnp.cos(tau * safe * uu)) / (tau * safe), 0.0)

    def int_cos(m):  # integral of cos(2 pi m u) from 0 to u (m >= 1)
        return jnp.sin(tau * m * uu) / (tau * m)

    integral = sine * (0.5 * int_sin(k) - 0.25 * (int_sin(k + 1) + int_sin(k - 1))) + cosine * (
        0.5 * int_cos(j) - 0.25 * (int_cos(j + 1) + int_cos(j - 1))
    )
    return jnp.sum(value, axis=-1), jnp.sum(integral, axis=-1)


class ShapedSpeedProfile(eqx.Module):
    """The half-sine profile (36)-(37) with its cruise shaped by smooth zero-mean harmonics (issue 12).

    During the cruise, V(t) = v_c (1 + m(u)), u = (t - start - T_a) / T_c in
    [0, 1], with m(u) = sin^2(pi u) (sum_k s_k sin(2 pi k u) + sum_k c_k
    cos(2 pi (k + 1) u)), k = 1..K: the ramps, the distance H_f, the trip
    time and the arrival are the base profile's exactly (every term has zero
    mean over the cruise), and V is continuous with a continuous derivative
    (m and m' vanish at both ends of the cruise). The coefficients are
    dynamic leaves: the climb design study differentiates with respect to them.

    Attributes:
        base: the half-sine :class:`SpeedProfile` (its four parameters and start time).
        sine: (K,) coefficients s_k.
        cosine: (K,) coefficients c_k.
    """

    base: SpeedProfile
    sine: Float[Array, " K"] = eqx.field(converter=lambda x: jnp.asarray(x, jnp.float64))
    cosine: Float[Array, " K"] = eqx.field(converter=lambda x: jnp.asarray(x, jnp.float64))

    def __check_init__(self):
        if not isinstance(self.base, SpeedProfile):
            raise ValueError(f"ShapedSpeedProfile.base must be a SpeedProfile, got {type(self.base).__name__}")
        if jnp.ndim(self.sine) != 1 or jnp.shape(self.sine) != jnp.shape(self.cosine):
            raise ValueError(
                f"ShapedSpeedProfile.sine and .cosine must be 1-D of one length K, got shapes "
                f"{jnp.shape(self.sine)} and {jnp.shape(self.cosine)}"
            )
        if is_concrete(self.sine) and is_concrete(self.cosine):
            s, c = np.asarray(self.sine), np.asarray(self.cosine)
            if not (np.all(np.isfinite(s)) and np.all(np.isfinite(c))):
                raise ValueError("ShapedSpeedProfile.sine and .cosine must be finite")
            low = float(np.min(np.asarray(self.modulation(np.linspace(0.0, 1.0, 2001)))))
            if low <= -0.9:
                raise ValueError(
                    f"ShapedSpeedProfile coefficients sine = {s.tolist()}, cosine = {c.tolist()} are invalid: "
                    f"the cruise speed factor 1 + m(u) falls to {1 + low:.3g}; it must stay above 0.1 "
                    "(the climber must keep moving up)"
                )

    @classmethod
    def flat(cls, base: SpeedProfile, k: int) -> ShapedSpeedProfile:
        """The base profile itself, as a shaped one with K = ``k`` zero coefficients."""
        return cls(base, jnp.zeros(k), jnp.zeros(k))

    def modulation(self, u):
        """m(u), the cruise's relative speed change at u in [0, 1]."""
        return _harmonics(u, self.sine, self.cosine)[0]

    distance = property(lambda self: self.base.distance)
    cruise_speed = property(lambda self: self.base.cruise_speed)
    accel_distance = property(lambda self: self.base.accel_distance)
    decel_time = property(lambda self: self.base.decel_time)
    start_time = property(lambda self: self.base.start_time)
    accel_time = property(lambda self: self.base.accel_time)
    cruise_time = property(lambda self: self.base.cruise_time)
    travel_time = property(lambda self: self.base.travel_time)
    end_time = property(lambda self: self.base.end_time)

    def _u(self, t):
        u = (t - self.base.start_time - self.base.accel_time) / self.base.cruise_time
        return u, (u > 0) & (u < 1)

    def speed(self, t) -> Float[Array, ""]:
        """V(t) (m/s): the base profile's, times 1 + m(u) during the cruise."""
        u, cruising = self._u(t)
        m, _ = _harmonics(jnp.clip(u, 0.0, 1.0), self.sine, self.cosine)
        return self.base.speed(t) * (1.0 + jnp.where(cruising, m, 0.0))

    def travelled(self, t) -> Float[Array, ""]:
        """The distance the profile has covered by time t (m): the base's plus v_c T_c times the integral of m."""
        u, _ = self._u(t)
        _, integral = _harmonics(jnp.clip(u, 0.0, 1.0), self.sine, self.cosine)
        return self.base.travelled(t) + self.base.cruise_speed * self.base.cruise_time * integral


class PIGains(eqx.Module):
    """The PI controller's gains (38). Defaults: the paper's K_P = 0.1 N s/m, K_I = 5 N/m."""

    kp: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.1)
    ki: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=5.0)

    def __check_init__(self):
        check_nonnegative("PIGains.kp", self.kp, "N s/m")
        check_nonnegative("PIGains.ki", self.ki, "N/m")


def drive_force(gains: PIGains, target_speed, relative_speed, integral, feed_forward) -> Float[Array, "..."]:
    """F_p = F_ff + K_P (V - V_e) + K_I * integral (N), eq. (38) with the tracking sign.

    Args:
        gains: the PI gains.
        target_speed: V(t) along the tether's tangent (m/s; negative descends).
        relative_speed: V_e, the elevator's speed relative to the tether along the tangent (m/s).
        integral: the state variable integral(V - V_e) dt (m).
        feed_forward: F_ff (N).
    """
    return feed_forward + gains.kp * (target_speed - relative_speed) + gains.ki * integral
