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
from jaxtyping import Array, Float

from ._validate import check_nonnegative, check_positive, is_concrete

__all__ = ["PIGains", "SpeedProfile", "drive_force"]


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
