"""The equilibrium of a given taper (tether_jax/equilibrium/taper.py): against the uniform-stress solver, an
independent NumPy force balance, finite differences, and a parked climber's load."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.design.taper import _evaluate
from tether_jax.equilibrium.taper import climber_weights, solve_taper

MU, OMEGA = 3.986004418e14, 7.2921150e-5
N = 12


@pytest.fixture(scope="module")
def params():
    return tj.TetherParams(n_segments=N)


def numpy_balance(eq, params, extra_masses=None):
    """Net static force on every moving node and the spring tensions, written independently in NumPy."""
    x = np.asarray(eq.positions)
    chain = np.vstack([np.asarray(eq.anchor), x])
    d = np.diff(chain, axis=0)
    length = np.linalg.norm(d, axis=1)
    a = np.asarray(eq.areas)
    rest = np.asarray(params.spring_rest_lengths)
    k = float(params.youngs_modulus) * a / rest
    t = (k * (length - rest) / length)[:, None] * d
    seg = float(params.length) / params.n_segments
    m = np.append(0.5 * float(params.density) * seg * (a[:-1] + a[1:]), float(eq.counterweight_mass))
    if extra_masses is not None:
        m = m + extra_masses
    f = -t.copy()
    f[:-1] += t[1:]
    r = np.linalg.norm(x, axis=1)[:, None]
    f += m[:, None] * (-MU * x / r**3 + OMEGA**2 * x * np.array([1.0, 1.0, 0.0]))
    return f, np.linalg.norm(t, axis=1)


@pytest.mark.parametrize("lat", [0.0, 30.0, -25.0])
def test_uniform_stress_areas_reproduce_solve_equilibrium(params, lat):
    ref = tj.solve_equilibrium(params, lat)
    eq = solve_taper(params, ref.areas, lat)
    scale = np.linalg.norm(np.asarray(ref.positions), axis=1)[:, None]
    assert np.max(np.abs(np.asarray(eq.positions - ref.positions)) / scale) < 1e-13
    np.testing.assert_allclose(eq.tensions, float(params.design_stress) * np.asarray(ref.areas), rtol=1e-12)
    np.testing.assert_allclose(float(eq.counterweight_mass), float(ref.counterweight_mass), rtol=1e-12)
    np.testing.assert_allclose(float(eq.tether_mass), float(ref.tether_mass), rtol=1e-13)
    np.testing.assert_allclose(float(eq.droop_angle_deg), float(ref.droop_angle_deg), rtol=1e-10, atol=1e-12)


def _wavy(params, lat, amp=0.15):
    """A taper that is not uniform-stress: the uniform one times a smooth wave."""
    ref = tj.solve_equilibrium(params, lat)
    s = np.linspace(0.0, 1.0, params.n_segments + 1)
    return jnp.asarray(np.asarray(ref.areas) * (1.0 + amp * np.sin(3 * np.pi * s)))


@pytest.mark.parametrize("lat", [0.0, 35.0])
def test_force_balance_at_every_node(params, lat):
    areas = _wavy(params, lat)
    eq = solve_taper(params, areas, lat, anchor_tension=300e3)
    f, t = numpy_balance(eq, params)
    assert np.max(np.linalg.norm(f, axis=1)) < 1e-9 * 300e3
    np.testing.assert_allclose(t, eq.tensions, rtol=1e-9)  # Hooke's law gives back the tensions
    assert float(eq.tensions[0]) == pytest.approx(300e3, rel=1e-12)
    # the stresses are not uniform: the wave shows in them
    assert np.ptp(np.asarray(eq.stresses)) > 0.05 * float(np.mean(eq.stresses))
    assert bool(eq.feasible)


def test_area_gradients_against_central_differences(params):
    """The mass gradient (reverse mode) and the stress Jacobian (forward mode) that the taper design
    uses, against central differences of solve_taper."""
    lat = 30.0
    areas = _wavy(params, lat)
    tension = float(params.design_stress * params.anchor_area)
    climber = (jnp.asarray(0.0), jnp.asarray(0.0))
    args = (jnp.asarray(1.0), jnp.asarray(lat), jnp.asarray(tension), climber, jnp.asarray(60e9))
    mass, grad, cons, jac = _evaluate(params, areas, *args)

    def outputs(a):
        eq = solve_taper(params, a, lat, tension)
        return np.append(float(eq.total_mass), 1.0 - np.asarray(eq.stresses) / 60e9)

    np.testing.assert_allclose(outputs(areas), np.append(float(mass), cons), rtol=1e-13, atol=1e-15)
    direction = jnp.asarray(np.random.default_rng(0).normal(size=N + 1)) * areas
    h = 1e-4
    fd = (outputs(areas + h * direction) - outputs(areas - h * direction)) / (2 * h)
    np.testing.assert_allclose(grad @ direction, fd[0], rtol=1e-6)
    np.testing.assert_allclose(jac @ direction, fd[1:], rtol=1e-6, atol=1e-9)
    for i in (0, N // 2, N):  # single areas, the anchor's and the top's included
        hi = 1e-4 * float(areas[i])
        e = jnp.zeros(N + 1).at[i].set(hi)
        fd_i = (outputs(areas + e) - outputs(areas - e)) / (2 * hi)
        np.testing.assert_allclose(grad[i], fd_i[0], rtol=1e-6)
        np.testing.assert_allclose(jac[:, i], fd_i[1:], rtol=1e-6, atol=1e-6 * np.abs(jac[:, i]).max())


def test_parked_climber_is_balanced(params):
    lat, m, height = 20.0, 2000.0, 0.17 * 1e8
    areas = _wavy(params, lat, amp=0.05)
    eq = solve_taper(params, areas, lat, climber_mass=m, climber_height=height)
    w = np.asarray(climber_weights(params, height))
    assert np.count_nonzero(w) == 2 and w.sum() == pytest.approx(1.0, rel=1e-14)
    np.testing.assert_allclose(eq.climber_loads, m * w, rtol=1e-14)
    f, t = numpy_balance(eq, params, extra_masses=m * w)
    assert np.max(np.linalg.norm(f, axis=1)) < 1e-9 * float(eq.tensions[0])
    # below GEO the climber's weight pulls inward: the tension above it grows by about m |g|
    free = solve_taper(params, areas, lat)
    assert float(eq.tensions[-1]) > float(free.tensions[-1])
    assert float(eq.counterweight_mass) > float(free.counterweight_mass)


def test_climber_at_the_ends(params):
    """At the anchor the ground carries it; at the top it replaces counterweight kilogram for kilogram."""
    lat, m = 10.0, 500.0
    areas = _wavy(params, lat)
    free = solve_taper(params, areas, lat)
    base = solve_taper(params, areas, lat, climber_mass=m, climber_height=0.0)
    np.testing.assert_allclose(base.positions, free.positions, rtol=1e-15)
    top = solve_taper(params, areas, lat, climber_mass=m, climber_height=float(params.length))
    np.testing.assert_allclose(float(top.counterweight_mass), float(free.counterweight_mass) - m, rtol=1e-10)
    np.testing.assert_allclose(top.positions, free.positions, rtol=1e-13)


def test_bad_input_is_refused_before_compiling(params):
    good = jnp.full(N + 1, 5e-6)
    with pytest.raises(ValueError, match=r"areas must have shape \(13,\)"):
        solve_taper(params, jnp.ones(N), 0.0)
    with pytest.raises(ValueError, match=r"areas\[3\] = -1.0 is invalid"):
        solve_taper(params, good.at[3].set(-1.0), 0.0)
    with pytest.raises(ValueError, match="climber_height"):
        solve_taper(params, good, 0.0, climber_mass=1.0, climber_height=2e8)
    with pytest.raises(ValueError, match="anchor_tension"):
        solve_taper(params, good, 0.0, anchor_tension=-1.0)
    with pytest.raises(ValueError, match="latitude_deg"):
        solve_taper(params, good, 95.0)
