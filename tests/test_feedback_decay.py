"""Active anchor feedback in the parked window (issue 21 item 3): the decay measure and the runs.

Independent criteria: the envelope against a decaying sinusoid with a known rate (exp(-t/tau)
crosses a level L at tau ln(1/L)); a steady sinusoid does not decay; the fixed anchor and zero gains
leave the swing (the tether's own damping is weak: no decay from nothing); the feedback makes the
lateral decay time finite with the platform inside D_max and V_max and its work book negative.
"""

from __future__ import annotations

import numpy as np
import pytest

import tether_jax as tj
from tether_jax.studies.feedback_decay import (
    decay_time,
    feedback_decay,
    scan_gains,
    swing_decay,
    swing_envelope,
)

HOUR = 3600.0
PERIOD = 100 * HOUR


def _sinusoid(tau, span=2000 * HOUR, mean=3e3, phase=0.7):
    t = np.arange(0.0, span, 0.25 * HOUR)
    decay = np.exp(-t / tau) if np.isfinite(tau) else np.ones_like(t)
    return t, mean + 5e4 * decay * np.cos(2 * np.pi * t / PERIOD + phase)


@pytest.mark.parametrize("tau", [150 * HOUR, 300 * HOUR])
def test_envelope_of_a_decaying_sinusoid_crosses_at_tau_ln_10(tau):
    t, x = _sinusoid(tau)
    swing = swing_decay(t, x, 0.0, PERIOD, levels=(0.1, 0.01))
    assert swing.envelope[0] == 1.0
    for level in (0.1, 0.01):
        expected = tau * np.log(1 / level)
        # the half peak-to-peak over one forward period follows exp(-s/tau) to within a fraction of P
        assert abs(swing.decay_times_s[level] - expected) < 0.5 * PERIOD, (
            level,
            swing.decay_times_s[level] / HOUR,
        )


def test_a_steady_sinusoid_does_not_decay_and_a_short_window_says_so():
    t, x = _sinusoid(np.inf)
    starts, env = swing_envelope(t, x, PERIOD)
    assert starts[-1] <= t[-1] - PERIOD + 1e-6 and starts[-1] > t[-1] - PERIOD - HOUR
    np.testing.assert_allclose(env, 5e4, rtol=1e-3)  # the mean drops out
    assert decay_time(starts, env / env[0], 0.1) is None
    t, x = _sinusoid(300 * HOUR, span=1000 * HOUR)  # 1 % needs 1382 h, the envelope ends at 900 h
    swing = swing_decay(t, x, 0.0, PERIOD)
    assert swing.decay_times_s[0.1] is not None and swing.decay_times_s[0.01] is None


def test_the_detrended_envelope_leaves_out_a_drifting_mean():
    t, x = _sinusoid(150 * HOUR)
    drift = x + 2e4 * t / (1000 * HOUR)  # 20 km per 1000 h: 2 % of the swing per window
    swing = swing_decay(t, drift, 0.0, PERIOD)
    assert swing.decay_times_s[0.01] is None  # the drift within each window stays in the plain envelope
    expected = 150 * HOUR * np.log(100)
    assert abs(swing.detrended_decay_times_s[0.01] - expected) < 0.5 * PERIOD


def test_bad_inputs_are_one_line_errors():
    t, x = _sinusoid(300 * HOUR, span=300 * HOUR)
    p = tj.TetherParams(n_segments=10)
    for call, word in (
        (lambda: swing_envelope(t, x, -1.0), "period"),
        (lambda: swing_envelope(t, x, 400 * HOUR), "period"),
        (lambda: swing_envelope(t, x[:-1], PERIOD), "shapes"),
        (lambda: decay_time(t, x, 1.5), "levels"),
        (lambda: swing_decay(t, x, 0.0, PERIOD, levels=(0.0,)), "levels"),
        (lambda: swing_decay(t, 0 * x, 0.0, PERIOD), "zero"),
        (lambda: feedback_decay(p, {"east_gian": 1e-6}), "east_gian"),
        (lambda: feedback_decay(p, {}, parked_time=-1.0), "parked_time"),
        (lambda: feedback_decay(p, {}, max_dt=0.0), "max_dt"),
        (lambda: feedback_decay(p, {"east_return": -1.0}), "east_return"),
        (lambda: scan_gains(p, []), "candidates"),
    ):
        with pytest.raises(ValueError, match=word) as info:
            call()
        assert "\n" not in str(info.value)


#: n = 10, the paper's climber at 30 deg, 50 m/s, parked 400 h, ros2w at 400 s steps; the lateral
#: law with k_0e = 20 k_e (above the 16 k_e the rotated equilibrium asks, docs/suppression.md)
CASE = dict(parked_time=400 * HOUR, max_dt=400.0)
GAINS = dict(east_gain=6e-7, east_return=1.2e-5)


@pytest.fixture(scope="module")
def runs():
    p = tj.TetherParams(n_segments=10)
    zero = feedback_decay(p, {}, **CASE)  # the fixed anchor and the law with zero gains
    return zero, feedback_decay(p, GAINS, fixed=zero, **CASE)


@pytest.mark.slow
def test_no_decay_from_nothing(runs):
    zero, _ = runs
    for swings in (zero.fixed, zero.feedback):
        for which in ("lateral", "vertical"):
            swing = swings[which]
            assert np.min(swing.envelope) > 0.5, (which, np.min(swing.envelope))
            assert all(v is None for v in swing.decay_times_s.values())
    assert zero.anchor["max_offset_km"] == 0.0 and zero.anchor["work_J"] == 0.0


@pytest.mark.slow
def test_feedback_makes_the_lateral_decay_time_finite_within_the_bounds(runs):
    zero, fb = runs
    lateral = fb.feedback["lateral"]
    assert lateral.decay_times_s[0.1] is not None and lateral.decay_times_s[0.1] < 300 * HOUR
    assert lateral.reference_m > 0.5 * zero.fixed["lateral"].reference_m  # the same swing to start from
    assert 0.0 < fb.anchor["max_offset_km"] <= 10.0 and 0.0 < fb.anchor["max_speed_m_s"] <= 2.0
    assert fb.anchor["work_J"] < 0.0  # the platform took energy out of the swing
    assert fb.fixed is zero.fixed and fb.wall_s["fixed"] == zero.wall_s["fixed"]  # reused, not re-run
    summary = fb.summary()
    assert summary["feedback_lateral_time_to_10pct_h"] == pytest.approx(lateral.decay_times_s[0.1] / HOUR)
