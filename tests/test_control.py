"""The speed profile (36)-(37) and the PI law (38)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

from tether_jax.physics.control import PIGains, SpeedProfile, drive_force


@pytest.fixture
def profile():
    # The paper's Fig. 15 phases: T_a = 1000 s, T_c = 3600 s, T_d = 1000 s at 50 m/s.
    return SpeedProfile(
        distance=50.0 * (500 + 3600 + 500),
        cruise_speed=50.0,
        accel_distance=25e3,
        decel_time=1000.0,
        start_time=200.0,
    )


def test_phases_are_the_papers(profile):
    assert float(profile.accel_time) == pytest.approx(1000.0)
    assert float(profile.cruise_time) == pytest.approx(3600.0)
    assert float(profile.travel_time) == pytest.approx(5600.0)
    assert float(profile.end_time) == pytest.approx(5800.0)


def test_distance_is_the_integral_of_the_speed(profile):
    """travelled(t) equals a numerical quadrature of V, and the whole profile covers H_f exactly."""
    v = jax.jit(lambda t: profile.speed(t))
    for t in (150.0, 700.0, 1200.0, 3000.0, 4900.0, 5300.0, 5800.0, 9000.0):
        expect, _ = quad(lambda s: float(v(s)), 0.0, t, points=[200.0, 1200.0, 4800.0, 5800.0], limit=200)
        assert float(profile.travelled(t)) == pytest.approx(expect, rel=1e-9, abs=1e-6)
    assert float(profile.travelled(1e6)) == pytest.approx(float(profile.distance), rel=1e-14)


def test_speed_and_acceleration_are_continuous(profile):
    """V is C^1: no jump in the speed or the acceleration at the phase boundaries (36)."""
    acc = jax.grad(profile.speed)
    for tb in (200.0, 1200.0, 4800.0, 5800.0):
        for f in (profile.speed, acc):
            assert float(f(tb - 1e-6)) == pytest.approx(float(f(tb + 1e-6)), abs=1e-6)
    assert float(profile.speed(3000.0)) == 50.0
    assert float(acc(700.0)) == pytest.approx(50.0 * np.pi / 2000.0, rel=1e-9)  # peak v_c pi / (2 T_a)


def test_profile_refuses_what_does_not_fit():
    with pytest.raises(ValueError, match="accel_distance"):
        SpeedProfile(distance=40e3, accel_distance=25e3)  # H_a > H_f / 2
    with pytest.raises(ValueError, match="cruise time"):
        SpeedProfile(distance=60e3, decel_time=5000.0)  # T_c < 0
    with pytest.raises(ValueError, match="cruise_speed"):
        SpeedProfile(distance=60e3, cruise_speed=-1.0)
    with pytest.raises(ValueError, match="distance"):
        SpeedProfile(distance=0.0)


def test_pi_pushes_toward_the_target():
    """Slower than the target: more drive; the feed-forward adds as is (the sign of MODEL.md 7)."""
    gains = PIGains()
    base = float(drive_force(gains, 50.0, 50.0, 0.0, 123.0))
    assert base == pytest.approx(123.0)
    assert float(drive_force(gains, 50.0, 49.0, 0.0, 123.0)) == pytest.approx(123.0 + 0.1)
    assert float(drive_force(gains, 50.0, 50.0, 2.0, 123.0)) == pytest.approx(123.0 + 10.0)
    assert jnp.asarray(drive_force(gains, 50.0, 51.0, 0.0, 0.0)) < 0


def test_shaped_profile_keeps_the_distance_the_trip_time_and_a_smooth_speed():
    """ShapedSpeedProfile: zero-mean harmonics leave H_f and T unchanged; V is C1; travelled is V's integral."""
    from tether_jax.physics.control import ShapedSpeedProfile

    base = SpeedProfile(distance=2e6, cruise_speed=100.0, accel_distance=5e4, decel_time=500.0)
    shaped = ShapedSpeedProfile(base, [0.1, -0.05], [0.07, 0.03])
    assert float(shaped.travel_time) == float(base.travel_time)
    t_end = float(shaped.end_time)
    assert float(shaped.travelled(t_end)) == pytest.approx(2e6, rel=1e-12)
    for t in (300.0, 0.3 * t_end, 0.7 * t_end, t_end - 100.0):
        integral, _ = quad(lambda s: float(shaped.speed(s)), 0.0, t, limit=200, epsabs=1e-6)
        assert float(shaped.travelled(t)) == pytest.approx(integral, rel=1e-9)
    # Continuity of V and V' at the cruise's ends (the modulation and its slope vanish there).
    for edge in (float(base.accel_time), float(base.accel_time + base.cruise_time)):
        for h in (1e-3, -1e-3):
            assert float(shaped.speed(edge + h)) == pytest.approx(float(base.speed(edge + h)), rel=1e-8)
    with pytest.raises(ValueError, match="speed factor"):
        ShapedSpeedProfile(base, [2.0, 0.0], [0.0, 0.0])  # 1 + m(3/4) = 0
