"""Derivatives of the climb's outputs (issue 12, item 1c) against central finite differences,
the differentiable climb against the simulator, and the climb design study at tiny size.

One small, fast case (n = 10, a 1000 m/s climber over 15 000 km: one node
crossing and the R_min spheres around it, parked 1 h) at tight tolerances, so
that central differences resolve 1e-3. One compiled :func:`climb_jvp` gives
the tangents and the primal values the differences use (and serves the design
study's test); one compiled :func:`climb_value_and_grad` the reverse gradient.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tether_jax.design.climb import climb_case, design_climb, resimulate_climb
from tether_jax.simulation.objective import SMOOTH_MARGIN, climb_jvp, climb_value_and_grad
from tether_jax.simulation.traced import peak_margin

CASE = dict(
    distance=1.5e7,
    accel_distance=5e5,
    residual_time=3600.0,
    saves=100,
    solver="tsit5",
    rtol=1e-10,
    atol=1e-4,
)
SETUP = dict(n_segments=10, latitude=30.0, speed=1000.0, harmonics=2)
# name: (where the leaf is, finite-difference step: about 1e-4 relative)
LEAVES = {
    "mass": (lambda p, c: c.mass, 0.1),
    "cruise_speed": (lambda p, c: c.profile.base.cruise_speed, 0.1),
    "accel_distance": (
        lambda p, c: c.profile.base.accel_distance,
        2000.0,
    ),  # a weak dependence: a larger step
    "decel_time": (lambda p, c: c.profile.base.decel_time, 0.1),
    "sine_1": (lambda p, c: c.profile.sine, 1e-4),
    "cosine_2": (lambda p, c: c.profile.cosine, 1e-4),
    "design_stress": (lambda p, c: p.design_stress, 6e6),
    "density": (lambda p, c: p.density, 0.11),
}
OUT = ("residual_rms", "trip_time", "cw_lateral_end", "cw_vertical_end", "max_lateral")


@pytest.fixture(scope="module")
def case():
    return climb_case(**SETUP, **CASE)


def _move(params, climber, name, h):
    """(params, climber) with the leaf ``name`` moved by h (an array leaf: its first or last entry)."""
    where, _ = LEAVES[name]
    leaf = where(params, climber)
    if jnp.ndim(leaf):
        leaf = leaf.at[0 if name.endswith("_1") else -1].add(h)
    else:
        leaf = leaf + h
    if name in ("design_stress", "density"):
        return eqx.tree_at(lambda p: where(p, climber), params, leaf), climber
    return params, eqx.tree_at(lambda c: where(params, c), climber, leaf)


def _values(outputs, tangents=None):
    src = outputs if tangents is None else None
    if src is not None:
        return np.array(
            [
                float(src.residual_rms),
                float(src.trip_time),
                float(src.counterweight_lateral[-1]),
                float(src.counterweight_vertical[-1]),
                float(src.max_lateral),
            ]
        )
    t = tangents
    return np.array(
        [
            float(t["residual_rms"]),
            float(t["trip_time"]),
            float(t["counterweight_lateral"][-1]),
            float(t["counterweight_vertical"][-1]),
            float(t["max_lateral"]),
        ]
    )


def _zeros(tree):
    return jax.tree_util.tree_map(jnp.zeros_like, tree)


@pytest.fixture(scope="module")
def tangents(case):
    """The primal outputs and each leaf's tangent (one row per leaf of LEAVES)."""
    params, climber, problem = case
    rows = []
    for name in LEAVES:
        dp, dc = _move(_zeros(params), _zeros(climber), name, 1.0)
        outputs, t = climb_jvp(params, climber, problem, dp, dc)
        rows.append(_values(None, t))
    return outputs, np.array(rows)


def test_forward_mode_matches_central_differences(case, tangents):
    params, climber, problem = case
    outputs, jac = tangents
    assert bool(outputs.successful)
    assert int(outputs.switches) == 1, "the case must cross one node (a solve boundary at a moving time)"
    value = _values(outputs)
    zp, zc = _zeros(params), _zeros(climber)
    for i, (name, (_, h)) in enumerate(LEAVES.items()):
        up = climb_jvp(*_move(params, climber, name, h), problem, zp, zc)[0]
        down = climb_jvp(*_move(params, climber, name, -h), problem, zp, zc)[0]
        fd = (_values(up) - _values(down)) / (2 * h)
        for j, out in enumerate(OUT):
            if out == "max_lateral" and not bool(outputs.smooth_max_lateral):
                continue
            # Relative 1e-3; where an output hardly depends on the leaf x, the
            # error is measured against |output| / |x| (an elasticity error
            # below 1e-7: |x| is the leaf's size, 1 for the coefficients).
            size = max(abs(float(np.ravel(LEAVES[name][0](params, climber))[0])), 1.0)
            scale = max(abs(fd[j]), abs(jac[i, j]), 1e-4 * abs(value[j]) / size)
            assert abs(jac[i, j] - fd[j]) <= 1e-3 * scale, (name, out, jac[i, j], fd[j])


def test_trip_time_derivatives_are_the_closed_form(tangents):
    """T = 2 H_a / v + (H_f - H_a) / v + T_d / 2: dT/dv = -(H_a + H_f) / v^2, dT/dH_a = 1 / v, dT/dT_d = 1/2."""
    _, jac = tangents
    v, ha, hf = 1000.0, 5e5, 1.5e7
    t = OUT.index("trip_time")
    np.testing.assert_allclose(jac[1:4, t], [-(ha + hf) / v**2, 1 / v, 0.5], rtol=1e-12)
    assert np.all(jac[[0, 4, 5, 6, 7], t] == 0)


def test_reverse_mode_gradient_equals_forward_mode(case, tangents):
    """The checkpointed reverse adjoint's gradient of the residual equals the forward-mode tangents."""
    params, climber, problem = case
    problem = dataclasses.replace(problem, adjoint="reverse")
    outputs, (gp, gc) = climb_value_and_grad(params, climber, problem)
    fwd_outputs, jac = tangents
    assert float(outputs.residual_rms) == pytest.approx(float(fwd_outputs.residual_rms), rel=1e-12)
    grad = []
    for name in LEAVES:
        g = LEAVES[name][0](gp, gc)
        grad.append(float(g[0] if name.endswith("_1") else g[-1]) if jnp.ndim(g) else float(g))
    np.testing.assert_allclose(grad, jac[:, 0], rtol=1e-6, atol=1e-9 * np.max(np.abs(jac[:, 0])))


def test_outputs_equal_the_simulator(case, tangents):
    """climb_outputs and tj.climb integrate the same vector field: the same counterweight at the end."""
    params, climber, problem = case
    outputs, _ = tangents
    sim = resimulate_climb(params, climber, problem)
    scale = np.max(np.abs(sim["series"]["lateral_m"]))
    end = [sim["series"]["lateral_m"][-1], sim["series"]["vertical_m"][-1]]
    np.testing.assert_allclose(_values(outputs)[2:4], end, atol=1e-5 * scale)
    np.testing.assert_allclose(float(outputs.max_lateral), sim["max_lateral"], rtol=1e-3)
    # The objective from the simulator's own saves (other times, the same trapezoid means).
    assert sim["residual_rms"] == pytest.approx(float(outputs.residual_rms), rel=1e-3)


def test_a_maximum_with_two_equal_peaks_is_flagged():
    """The derivative of a maximum is that of its peak only while one peak leads: a tie says so."""
    u = np.linspace(0.0, 1.0, 201)
    one = jnp.asarray(np.sin(np.pi * u) * (1 + 0.3 * u))
    two = jnp.asarray(np.abs(np.sin(2 * np.pi * u)))
    assert float(peak_margin(one, jnp.max(one))) == pytest.approx(1.0)
    assert float(peak_margin(two, jnp.max(two))) < SMOOTH_MARGIN


def test_design_climb_lowers_the_residual_and_the_simulator_confirms_it(tangents):
    """Two L-BFGS-B iterations on the test case: the objective falls, and tj.climb re-simulates it."""
    r = design_climb(**SETUP, maxiter=2, bound=0.1, mode="forward", resimulate_segments=None, case=CASE)
    assert r["objective_final"] < r["objective_initial"]
    assert r["objective_resolved"] == pytest.approx(r["objective_final"], rel=1e-3)
    assert r["constraints"]["trip_time_h"] == pytest.approx(r["constraints"]["trip_time_paper_h"], rel=1e-12)
    assert r["constraints"]["min_speed_factor"] >= 1 - 4 * 0.1
    assert r["iterations"] <= 2 and r["wall_s"] > 0
