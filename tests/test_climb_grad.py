"""Derivatives of the climb's outputs (issue 12, item 1c), against central finite differences.

One small, fast case (n = 10, a 1000 m/s climber over 15 000 km: one node
crossing and its two R_min spheres, parked 1 h) at tight tolerances, so that
the finite differences resolve 1e-3. One compiled ``jax.jvp`` gives both the
tangents and the primal values the differences use; one compiled
``jax.value_and_grad`` (the checkpointed reverse adjoint) gives the gradient.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.climb_dynamics import Climber
from tether_jax.climb_objective import SMOOTH_MARGIN, ClimbProblem, _peak_margin, climb_outputs
from tether_jax.control import ShapedSpeedProfile, SpeedProfile

N = 10
PARK = 3600.0
KW = dict(latitude_deg=30.0, residual_time=PARK, saves=40, solver="tsit5", rtol=1e-10, atol=1e-4, to_geo=False)
NAMES = ("mass", "cruise_speed", "accel_distance", "decel_time", "sine_1", "cosine_1", "design_stress", "density")
X0 = np.array([1000.0, 1000.0, 5e5, 1000.0, 0.0, 0.0, 60e9, 1100.0])
# Finite-difference steps: 1e-4 relative (the outputs have features on 1e-2 relative scales).
H = np.array([0.1, 0.1, 50.0, 0.1, 1e-4, 1e-4, 6e6, 0.11])
OUT = ("residual_rms", "trip_time", "cw_lateral_end", "cw_vertical_end", "max_lateral")


def _case(x):
    p = tj.TetherParams(n_segments=N)
    p = eqx.tree_at(lambda p: (p.design_stress, p.density), p, (x[6], x[7]))
    base = SpeedProfile(distance=1.5e7, cruise_speed=x[1], accel_distance=x[2], decel_time=x[3])
    profile = ShapedSpeedProfile(base, jnp.stack([x[4], 0.0]), jnp.stack([x[5], 0.0]))
    return p, Climber(profile, mass=x[0])


def _outputs(x, problem):
    p, climber = _case(x)
    o = climb_outputs(p, climber, problem)
    values = jnp.stack(
        [o.residual_rms, o.trip_time, o.counterweight_lateral[-1], o.counterweight_vertical[-1], o.max_lateral]
    )
    return values, (o.smooth_max_lateral, o.switches, o.successful)


@pytest.fixture(scope="module")
def forward():
    problem = ClimbProblem(**KW)
    f = jax.jit(lambda x, v: jax.jvp(lambda x: _outputs(x, problem), (x,), (v,), has_aux=True))
    return lambda x, v: tuple(np.asarray(a) if not isinstance(a, tuple) else a for a in f(jnp.asarray(x), jnp.asarray(v)))


@pytest.fixture(scope="module")
def tangents(forward):
    """Every direction's tangent (one row each) and the primal at X0."""
    rows = []
    for i in range(len(NAMES)):
        value, tangent, aux = forward(X0, np.eye(len(NAMES))[i])
        rows.append(tangent)
    return value, np.array(rows), aux


def test_forward_mode_matches_central_differences(forward, tangents):
    value, jac, (smooth, switches, ok) = tangents
    assert bool(ok) and int(switches) == 1, "the case must cross one node (a solve boundary at a moving time)"
    for i, name in enumerate(NAMES):
        e = np.eye(len(NAMES))[i] * H[i]
        fd = (forward(X0 + e, e)[0] - forward(X0 - e, e)[0]) / (2 * H[i])
        for j, out in enumerate(OUT):
            if out == "max_lateral" and not bool(smooth):
                continue
            # Scale: the output's own size per unit of the parameter's step, so
            # that an output that does not depend on a parameter compares to 0.
            scale = max(abs(fd[j]), abs(jac[i, j]), 1e-6 * abs(value[j]) / H[i])
            tol = 2e-2 if out == "max_lateral" else 1e-3  # a maximum over the steps: see the docs
            assert abs(jac[i, j] - fd[j]) <= tol * scale, (name, out, jac[i, j], fd[j])


def test_trip_time_derivatives_are_the_closed_form(tangents):
    """T = 2 H_a / v + (H_f - H_a) / v + T_d / 2: dT/dv = -(H_a + H_f) / v^2, dT/dH_a = 1 / v, dT/dT_d = 1/2."""
    _, jac, _ = tangents
    v, ha, hf = X0[1], X0[2], 1.5e7
    t = OUT.index("trip_time")
    np.testing.assert_allclose(jac[1:4, t], [-(ha + hf) / v**2, 1 / v, 0.5], rtol=1e-12)
    assert np.all(jac[[0, 4, 5, 6, 7], t] == 0)


def test_reverse_mode_gradient_equals_forward_mode(tangents):
    """The checkpointed reverse adjoint's gradient of the residual equals the forward-mode tangents."""
    problem = ClimbProblem(adjoint="reverse", checkpoints=16, **KW)
    value, grad = jax.jit(jax.value_and_grad(lambda x: _outputs(x, problem)[0][0]))(jnp.asarray(X0))
    v0, jac, _ = tangents
    assert float(value) == pytest.approx(float(v0[0]), rel=1e-12)
    np.testing.assert_allclose(np.asarray(grad), jac[:, 0], rtol=1e-6, atol=1e-9 * np.max(np.abs(jac[:, 0])))


def test_outputs_equal_the_simulator(tangents):
    """climb_outputs and tj.climb integrate the same vector field: the same counterweight at the end."""
    value, _, _ = tangents
    p, climber = _case(X0)
    eq = tj.solve_equilibrium(p, 30.0)
    c = tj.climb(
        p, eq, climber, residual_time=PARK, solver="tsit5", rtol=1e-10, atol=1e-4, progress=False, native=False
    )
    assert c.ts[-1] == pytest.approx(float(climber.profile.end_time) + PARK)
    end = c.track["counterweight_displacement"][-1]
    lateral, vertical = end[1], float(end @ np.asarray(c.vertical))
    scale = np.max(np.abs(c.track["counterweight_displacement"]))
    np.testing.assert_allclose([value[2], value[3]], [lateral, vertical], atol=1e-5 * scale)
    np.testing.assert_allclose(value[4], np.max(c.track["max_lateral"]), rtol=1e-3)


def test_a_maximum_with_two_equal_peaks_is_flagged():
    """The derivative of a maximum is that of its peak only while one peak leads: a tie says so."""
    u = np.linspace(0.0, 1.0, 201)
    one = jnp.asarray(np.sin(np.pi * u) * (1 + 0.3 * u))
    two = jnp.asarray(np.abs(np.sin(2 * np.pi * u)))
    assert float(_peak_margin(one, jnp.max(one))) == pytest.approx(1.0)
    assert float(_peak_margin(two, jnp.max(two))) < SMOOTH_MARGIN
