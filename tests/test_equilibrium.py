"""Physics checks of the uniform-stress equilibrium (MODEL.md section 4)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import central_difference

import tether_jax as tj

MU, OMEGA = 3.986004418e14, 7.2921150e-5
SMALL = dict(n_segments=40)


def numpy_nodal_forces(eq, params):
    """Net static force on every moving node, written independently in NumPy."""
    x = np.asarray(eq.positions)
    anchor = np.asarray(eq.anchor)
    m = np.asarray(eq.masses)
    K = np.asarray(eq.stiffness)
    L = np.asarray(eq.rest_lengths)
    chain = np.vstack([anchor, x])
    d = np.diff(chain, axis=0)
    length = np.linalg.norm(d, axis=1)
    T = (K * np.maximum(length - L, 0.0) / length)[:, None] * d  # pulls node j-1 up
    f = -T.copy()
    f[:-1] += T[1:]
    r = np.linalg.norm(x, axis=1)[:, None]
    f += m[:, None] * (-MU * x / r**3 + OMEGA**2 * x * np.array([1.0, 1.0, 0.0]))
    return f, T


@pytest.fixture(scope="module")
def params():
    return tj.TetherParams(**SMALL)


@pytest.mark.parametrize("lat", [0.0, 17.0, 35.0, -35.0])
def test_force_balance_and_design_stress(params, lat):
    eq = tj.solve_equilibrium(params, lat)
    f, T = numpy_nodal_forces(eq, params)
    anchor_tension = float(params.design_stress * params.anchor_area)
    assert np.max(np.linalg.norm(f, axis=1)) < 1e-9 * anchor_tension
    # every spring at the design stress: |T_j| = sigma0 A_j, |d_j| = L_j (1 + sigma0/E)
    np.testing.assert_allclose(np.linalg.norm(T, axis=1), float(params.design_stress) * eq.areas, rtol=1e-10)
    d = np.diff(np.vstack([eq.anchor, eq.positions]), axis=0)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), eq.rest_lengths * (1 + 0.06), rtol=1e-12)
    # the library's own residual agrees
    assert float(eq.max_force_residual) < 1e-9


def test_counterweight_closure(params):
    eq = tj.solve_equilibrium(params, 25.0)
    top = np.asarray(eq.positions[-1])
    g = -MU * top / np.linalg.norm(top) ** 3 + OMEGA**2 * top * np.array([1, 1, 0])
    expected = float(params.design_stress * eq.areas[-1]) / np.linalg.norm(g)
    np.testing.assert_allclose(float(eq.counterweight_mass), expected, rtol=1e-12)
    # and the last spring points along the counterweight's specific force
    d = top - np.asarray(eq.positions[-2])
    cos = d @ g / (np.linalg.norm(d) * np.linalg.norm(g))
    assert cos > 1 - 1e-20 or abs(1 - cos) < 1e-13


def test_equator_is_straight_radial(params):
    eq = tj.solve_equilibrium(params, 0.0)
    x = np.asarray(eq.positions)
    assert abs(float(eq.droop_angle_deg)) < 1e-12
    assert np.max(np.abs(x[:, 1:])) < 1e-6  # metres, on a 1e8 m tether
    assert np.all(np.diff(x[:, 0]) > 0)
    np.testing.assert_allclose(eq.anchor, [6378.137e3, 0, 0])


def test_meridian_plane_and_hemisphere(params):
    eq = tj.solve_equilibrium(params, 30.0)
    x = np.asarray(eq.positions)
    assert np.all(x[:, 1] == 0.0)
    assert np.all(x[:, 2] > 0)  # on the anchor's side of the equatorial plane
    assert 0 < float(eq.droop_angle_deg) < 60.0


def test_southern_anchor_mirrors_northern(params):
    north = tj.solve_equilibrium(params, 22.5)
    south = tj.solve_equilibrium(params, -22.5)
    mirror = np.array([1.0, 1.0, -1.0])
    np.testing.assert_allclose(south.positions, north.positions * mirror, rtol=1e-12, atol=1e-6)
    np.testing.assert_allclose(south.areas, north.areas, rtol=1e-12)
    np.testing.assert_allclose(float(south.droop_angle_deg), float(north.droop_angle_deg), rtol=1e-12)
    np.testing.assert_allclose(float(south.counterweight_mass), float(north.counterweight_mass), rtol=1e-12)


def test_droop_increases_with_latitude(params):
    lats = jnp.array([0.0, 10.0, 20.0, 30.0, 40.0])
    eqs = jax.vmap(lambda lat: tj.solve_equilibrium(params, lat, throw=False))(lats)
    assert np.all(np.diff(np.asarray(eqs.droop_angle_deg)) > 0)


def test_vmap_matches_loop(params):
    lats = jnp.array([-30.0, 0.0, 12.0, 44.0])
    batched = jax.vmap(lambda lat: tj.solve_equilibrium(params, lat, throw=False))(lats)
    for i, lat in enumerate(lats):
        one = tj.solve_equilibrium(params, float(lat))
        np.testing.assert_allclose(batched.positions[i], one.positions, rtol=1e-13, atol=1e-6)
        np.testing.assert_allclose(batched.mass_ratio[i], one.mass_ratio, rtol=1e-13)


def continuum_area(params, points):
    """A(r) = A_1 exp(rho (U(r) - U(r_0)) / (sigma0 (1 + sigma0/E))), MODEL.md section 4."""
    pts = np.asarray(points)

    def U(p):
        return -MU / np.linalg.norm(p, axis=-1) - 0.5 * OMEGA**2 * (p[..., 0] ** 2 + p[..., 1] ** 2)

    s, e = float(params.design_stress), float(params.strain)
    return float(params.anchor_area) * np.exp(float(params.density) * (U(pts) - U(pts[0])) / (s * (1 + e)))


@pytest.mark.parametrize("lat, ns", [(0.0, [50, 100, 200, 400]), (20.0, [200, 400, 800])])
def test_areas_converge_to_continuum_taper_second_order(lat, ns):
    errors = []
    for n in ns:
        p = tj.TetherParams(n_segments=n)
        eq = tj.solve_equilibrium(p, lat)
        x = np.vstack([eq.anchor, eq.positions])
        # boundary j sits at the anchor, halfway between consecutive nodes, and at the top
        boundaries = np.vstack([x[0], 0.5 * (x[1:-2] + x[2:-1]), x[-1]])
        a = continuum_area(p, boundaries)
        errors.append(np.max(np.abs(np.asarray(eq.areas) / a - 1)))
    order = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert errors[-1] < 2e-4
    np.testing.assert_allclose(order, 2.0, atol=0.05)


def test_pearson_taper_at_geo_paper_defaults():
    # MODEL.md: at 60 GPa and E = 1000 GPa the area at GEO is about 2.31 A_1.
    eq = tj.solve_equilibrium(tj.TetherParams(n_segments=200), 0.0)
    r_geo = (MU / OMEGA**2) ** (1 / 3)
    x = np.asarray(eq.positions[:, 0])
    boundary_x = np.concatenate([[float(eq.anchor[0])], 0.5 * (x[:-2] + x[1:-1]), [x[-1]]])
    ratio = np.interp(r_geo, boundary_x, np.asarray(eq.areas)) / 5e-6
    assert ratio == pytest.approx(2.31, abs=0.01)
    assert np.max(eq.areas) / eq.areas[0] == pytest.approx(ratio, rel=1e-3)


def test_paper_mass_ratio_full_size():
    eq = tj.solve_equilibrium(tj.TetherParams(), 0.0)
    assert float(eq.mass_ratio) == pytest.approx(0.742, abs=0.001)
    assert float(eq.max_force_residual) < 1e-9


def test_full_size_converges_over_latitude_range():
    p = tj.TetherParams()
    top = float(tj.max_latitude(p)) - 0.5
    lats = jnp.linspace(-top, top, 41)
    eqs = jax.vmap(lambda lat: tj.solve_equilibrium(p, lat, throw=False))(lats)
    assert bool(jnp.all(eqs.feasible))
    assert float(jnp.max(eqs.max_force_residual)) < 1e-9


def test_max_latitude_is_tangency(params):
    lim = float(tj.max_latitude(params))
    assert 40 < lim < 60
    eq = tj.solve_equilibrium(params, lim - 1e-6)
    assert float(eq.droop_angle_deg) == pytest.approx(90.0 - lim, abs=1e-4)
    with pytest.raises(tj.LatitudeError, match=f"{lim:.4f}"):
        tj.solve_equilibrium(params, lim + 0.5)
    with pytest.raises(tj.LatitudeError):
        tj.solve_equilibrium(params, -(lim + 0.5))


def test_max_latitude_grows_with_stress():
    lims = [float(tj.max_latitude(tj.TetherParams(design_stress=s, **SMALL))) for s in (20e9, 40e9, 70e9)]
    assert lims[0] < lims[1] < lims[2]


def test_throw_false_reports_infeasible(params):
    eq = tj.solve_equilibrium(params, 80.0, throw=False)
    assert not bool(eq.feasible)


FIELDS = ["design_stress", "youngs_modulus", "density", "anchor_area", "length"]


def test_gradients_match_finite_differences(params):
    """Forward (jacfwd) and reverse (grad) implicit derivatives vs central differences."""
    lat = 28.0
    base = np.array([float(getattr(params, f)) for f in FIELDS])

    def outputs(scale):
        p = params
        for i, f in enumerate(FIELDS):
            p = eqx_set(p, f, base[i] * scale[i])
        eq = tj.solve_equilibrium(p, lat)
        return jnp.stack([eq.counterweight_mass, eq.droop_angle_deg, eq.positions[-1, 2]])

    ones = jnp.ones(len(FIELDS))
    jac = np.asarray(jax.jacfwd(outputs)(ones))
    grad_rev = np.asarray(jax.grad(lambda s: outputs(s)[0])(ones))
    np.testing.assert_allclose(grad_rev, jac[0], rtol=1e-9)
    for i, field in enumerate(FIELDS):
        e = np.zeros(len(FIELDS))
        e[i] = 1.0
        fd = central_difference(lambda h, e=e: np.asarray(outputs(ones + h * e)), 0.0, 1e-4)
        np.testing.assert_allclose(jac[:, i], fd, rtol=2e-5, atol=1e-9 * np.max(np.abs(fd)), err_msg=field)


def test_gradient_wrt_latitude(params):
    f = lambda lat: tj.solve_equilibrium(params, lat).droop_angle_deg
    g = jax.grad(f)(25.0)
    fd = central_difference(f, 25.0, 1e-3)
    np.testing.assert_allclose(g, fd, rtol=1e-6)


def test_gradient_of_max_latitude(params):
    f = lambda s: tj.max_latitude(eqx_set(params, "design_stress", s))
    g = jax.grad(f)(params.design_stress)
    fd = central_difference(f, 60e9, 1e7)
    np.testing.assert_allclose(g, fd, rtol=1e-4)


def test_jit_compiles_once(params):
    import equinox as eqx

    @eqx.filter_jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def mass(p, lat):
        return tj.solve_equilibrium(p, lat).counterweight_mass

    a = mass(params, jnp.asarray(10.0))
    b = mass(eqx_set(params, "density", 1200.0), jnp.asarray(20.0))
    assert float(a) > 0 and float(b) > 0


def eqx_set(params, field, value):
    import equinox as eqx

    return eqx.tree_at(lambda p: getattr(p, field), params, jnp.asarray(value))


def test_traced_infeasible_latitude_raises_under_jit_vmap(params):
    import equinox as eqx

    f = eqx.filter_jit(jax.vmap(lambda lat: tj.solve_equilibrium(params, lat).counterweight_mass))
    assert np.all(np.asarray(f(jnp.array([10.0, 20.0]))) > 0)
    with pytest.raises(Exception, match="beyond the maximum reachable latitude"):
        f(jnp.array([10.0, 80.0])).block_until_ready()


def test_feasible_flag_matches_max_latitude_everywhere(params):
    lim = float(tj.max_latitude(params))
    lats = jnp.concatenate([jnp.linspace(-89.0, 89.0, 37), jnp.array([lim - 0.05, lim + 0.05])])
    eqs = jax.vmap(lambda lat: tj.solve_equilibrium(params, lat, throw=False))(lats)
    expected = np.abs(np.asarray(lats)) < lim
    np.testing.assert_array_equal(np.asarray(eqs.feasible), expected)


def test_max_latitude_of_a_too_coarse_tether_says_why():
    # 0.5 rho (L/n) |g(R_E)| = 13.4 GPa > 10 GPa: node 1 has no positive area for n < 54.
    coarse = tj.TetherParams(n_segments=40, design_stress=10e9)
    with pytest.raises(tj.NoEquilibriumError, match="n = 40 segments.*at least 54"):
        tj.max_latitude(coarse)
    assert np.isnan(float(tj.max_latitude(coarse, throw=False)))
