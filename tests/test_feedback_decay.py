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
        assert abs(swing.decay_times_s[level] - expected) < 0.5 * PERIOD, (level, swing.decay_times_s[level] / HOUR)


def test_a_steady_sinusoid_does_not_decay_and_a_short_window_says_so():
    t, x = _sinusoid(np.inf)
    starts, env = swing_envelope(t, x, PERIOD)
    assert starts[-1] <= t[-1] - PERIOD + 1e-6 and starts[-1] > t[-1] - PERIOD - HOUR
    np.testing.assert_allclose(env, 5e4, rtol=1e-3)  # the mean drops out
    assert decay_time(starts, env / env[0], 0.1) is None
    t, x = _sinusoid(300 * HOUR, span=1000 * HOUR)  # 1 % needs 1382 h, the envelope ends at 900 h
    swing = swing_decay(t, x, 0.0, PERIOD)
    assert swing.decay_times_s[0.1] is not None and swing.decay_times_s[0.01] is None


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
