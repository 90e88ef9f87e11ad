"""Earth's oblateness (J2, MODEL.md section 9): the force, its potential, and what it does.

Every check computes the answer another way: the gradient of the closed-form
potential, a polynomial root for the synchronous radius, the symmetries of an
axisymmetric field, an independent NumPy force balance, finite differences.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import forward_difference

import tether_jax as tj
from tether_jax.physics import forces
from tether_jax.physics.constants import J2_EARTH, MU_EARTH, OMEGA_EARTH, RADIUS_EARTH

EARTH_J2 = tj.Earth(j2=J2_EARTH)


def _points(n=64, seed=1):
    """Random points between the surface and 1e8 m, every octant."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u * rng.uniform(RADIUS_EARTH, 1e8, size=(n, 1))


def _numpy_gravity_j2(r, j2):
    """MODEL.md 9 written out in NumPy."""
    rn = np.linalg.norm(r, axis=1, keepdims=True)
    k = 1.5 * j2 * (RADIUS_EARTH / rn) ** 2
    z2 = (r[:, 2:3] / rn) ** 2
    f = np.hstack([1 + k * (1 - 5 * z2), 1 + k * (1 - 5 * z2), 1 + k * (3 - 5 * z2)])
    return -MU_EARTH / rn**3 * r * f


def test_gravity_is_minus_the_gradient_of_its_potential():
    r = jnp.asarray(_points())
    grad = jax.vmap(jax.grad(lambda x: forces.gravity_potential(x, EARTH_J2)))(r)
    g = forces.gravity(r, EARTH_J2)
    np.testing.assert_allclose(np.asarray(g), -np.asarray(grad), rtol=1e-13, atol=1e-18)
    np.testing.assert_allclose(np.asarray(g), _numpy_gravity_j2(np.asarray(r), J2_EARTH), rtol=1e-13)
    # and the J2 part is really there: at the surface it is 1.5 J2 of point-mass gravity
    g0 = forces.gravity(r, tj.Earth())
    assert np.max(np.abs(np.asarray(g - g0))) > 1e-4 * np.min(np.linalg.norm(np.asarray(g0), axis=1))
    # the same in the component-major layout the simulator uses
    np.testing.assert_array_equal(np.asarray(forces.gravity(r.T, EARTH_J2, axis=0)).T, np.asarray(g))


def test_potential_closed_form_and_default_is_point_mass():
    r = _points(16)
    rn = np.linalg.norm(r, axis=1)
    expect = -MU_EARTH / rn + MU_EARTH * J2_EARTH * RADIUS_EARTH**2 / (2 * rn**3) * (
        3 * (r[:, 2] / rn) ** 2 - 1
    )
    np.testing.assert_allclose(
        np.asarray(forces.gravity_potential(jnp.asarray(r), EARTH_J2)), expect, rtol=1e-14
    )
    # j2 = 0 (the J2 code path) is the paper's model (j2 = None, the default) to the last bit
    rj = jnp.asarray(r)
    rn = forces.safe_norm(rj)[:, None]
    point = -MU_EARTH / (rn * rn * rn) * rj
    np.testing.assert_array_equal(np.asarray(forces.gravity(rj, tj.Earth())), np.asarray(point))
    np.testing.assert_array_equal(np.asarray(forces.gravity(rj, tj.Earth(j2=0.0))), np.asarray(point))
    np.testing.assert_array_equal(
        np.asarray(forces.gravity_potential(rj, tj.Earth(j2=0.0))),
        np.asarray(forces.gravity_potential(rj, tj.Earth())),
    )


def test_potential_increment_has_no_cancellation():
    """U(r + dr) - U(r) in closed form against the same difference in extended precision."""
    r = _points(32, seed=3)
    rng = np.random.default_rng(4)
    dr = rng.normal(scale=50.0, size=r.shape)
    inc = np.asarray(forces.effective_potential_increment(jnp.asarray(r), jnp.asarray(dr), EARTH_J2))

    def u_long(x):
        x = x.astype(np.longdouble)
        rn = np.sqrt(np.sum(x * x, axis=1))
        v = -MU_EARTH / rn + MU_EARTH * J2_EARTH * RADIUS_EARTH**2 / (2 * rn**3) * (
            3 * (x[:, 2] / rn) ** 2 - 1
        )
        return v - 0.5 * OMEGA_EARTH**2 * (x[:, 0] ** 2 + x[:, 1] ** 2)

    expect = u_long(r.astype(np.longdouble) + dr.astype(np.longdouble)) - u_long(r)
    eps = np.finfo(np.longdouble).eps
    # the reference's own error: a few eps of |U| ~ 6e7 J/kg
    tol = 20 * eps * 6e7 + 1e-12 * np.abs(expect)
    assert np.all(np.abs(inc - expect.astype(float)) < tol + 1e-9 * np.abs(expect))


def test_synchronous_radius_solves_the_closed_form():
    """omega^2 r = (mu / r^2)(1 + 1.5 J2 (R / r)^2): a quintic, solved by NumPy."""
    roots = np.roots([OMEGA_EARTH**2, 0, 0, -MU_EARTH, 0, -1.5 * MU_EARTH * J2_EARTH * RADIUS_EARTH**2])
    r_sync = max(x.real for x in roots if abs(x.imag) < 1e-6 * abs(x))
    assert float(EARTH_J2.geo_radius) == pytest.approx(r_sync, rel=1e-14)
    # the equilibrium of the specific force on the x axis is there
    f = forces.specific_force(jnp.array([r_sync, 0.0, 0.0]), EARTH_J2)
    assert abs(float(f[0])) < 1e-14 * MU_EARTH / r_sync**2
    # J2 moves the synchronous radius out by about J2 (R / r)^2 / 2 (about 520 m)
    r0 = float(tj.Earth().geo_radius)
    assert float(tj.Earth(j2=0.0).geo_radius) == r0
    assert r_sync - r0 == pytest.approx(0.5 * J2_EARTH * (RADIUS_EARTH / r0) ** 2 * r0, rel=1e-3)
    assert float(tj.Earth().geo_radius) == (MU_EARTH / OMEGA_EARTH**2) ** (1 / 3)


def test_field_is_axisymmetric_and_mirror_symmetric():
    """The symmetries that keep the equilibrium in the meridian plane (a one-angle root find)."""
    r = jnp.asarray(_points(32, seed=5))
    g = np.asarray(forces.specific_force(r, EARTH_J2))
    for mirror in (np.diag([1.0, -1.0, 1.0]), np.diag([1.0, 1.0, -1.0])):
        np.testing.assert_allclose(
            np.asarray(forces.specific_force(r @ mirror, EARTH_J2)), g @ mirror, rtol=1e-14, atol=1e-20
        )
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    np.testing.assert_allclose(
        np.asarray(forces.specific_force(r @ rot.T, EARTH_J2)), g @ rot.T, rtol=1e-12, atol=1e-15
    )
    # in the meridian plane (y = 0) the field has no y component: no force out of the plane
    rm = np.asarray(r).copy()
    rm[:, 1] = 0.0
    assert np.all(np.asarray(forces.specific_force(jnp.asarray(rm), EARTH_J2))[:, 1] == 0.0)


# One n for the equilibrium tests here and in tests/test_studies.py: their compilations are shared.
STUDY_N, STUDY_LAT, STUDY_STRESS = 20, 20.0, 60e9


@pytest.fixture(scope="module")
def params_j2():
    return tj.TetherParams(n_segments=STUDY_N, earth=EARTH_J2)


@pytest.mark.parametrize("lat", [0.0, 30.0, -30.0])
def test_equilibrium_with_j2_balances_every_node(params_j2, lat):
    """The one-angle root find balances the full 3(n+1) system with J2 (NumPy forces)."""
    eq = tj.solve_equilibrium(params_j2, lat)
    x = np.asarray(eq.positions)
    chain = np.vstack([np.asarray(eq.anchor), x])
    d = np.diff(chain, axis=0)
    length = np.linalg.norm(d, axis=1)
    tension = (np.asarray(eq.stiffness) * (length - np.asarray(eq.rest_lengths)) / length)[:, None] * d
    f = -tension.copy()
    f[:-1] += tension[1:]
    f += np.asarray(eq.masses)[:, None] * (
        _numpy_gravity_j2(x, J2_EARTH) + OMEGA_EARTH**2 * x * np.array([1.0, 1.0, 0.0])
    )
    anchor_tension = float(params_j2.design_stress * params_j2.anchor_area)
    assert np.max(np.linalg.norm(f, axis=1)) < 1e-9 * anchor_tension
    assert np.all(x[:, 1] == 0.0)
    # J2 changes the answer (the test would pass vacuously otherwise)
    eq0 = tj.solve_equilibrium(tj.TetherParams(n_segments=STUDY_N), lat)
    assert abs(float(eq.counterweight_mass / eq0.counterweight_mass) - 1) > 1e-5


def _with_j2(params, j2):
    return eqx.tree_at(lambda p: p.earth, params, tj.Earth(j2=j2))


# The study's derivatives (tether_jax.studies.j2) against one-sided second-order differences of the library at
# J2 = 0 (a negative J2 is refused); the
# same n and cases as tests/test_studies.py, so that the compiled derivatives serve both.


def test_j2_derivatives_of_the_equilibrium_match_finite_differences():
    """d/dJ2 at 0 of droop, counterweight, tether mass (implicit differentiation) and of the maximum latitude."""
    from tether_jax.studies.j2 import equilibrium_rows, max_latitude_rows

    base = tj.TetherParams(n_segments=STUDY_N)
    h = 2e-5
    rows = equilibrium_rows(base, latitudes=(STUDY_LAT,))
    for name, get in (
        ("droop_angle_deg", lambda eq: eq.droop_angle_deg),
        ("counterweight_mass_kg", lambda eq: eq.counterweight_mass),
        ("tether_mass_kg", lambda eq: eq.tether_mass),
    ):
        row = next(r for r in rows if r["quantity"] == name)
        fd = forward_difference(
            lambda x, get=get: get(tj.solve_equilibrium(_with_j2(base, x), STUDY_LAT)), 0.0, h
        )
        assert row["derivative"] == pytest.approx(float(fd), rel=1e-5), name
        assert abs(row["derivative"]) > 0
    (lim,) = max_latitude_rows(base, stresses=(STUDY_STRESS,))
    fd = forward_difference(lambda x: tj.max_latitude(_with_j2(base, x)), 0.0, h)
    assert lim["derivative"] == pytest.approx(float(fd), rel=1e-4)
    assert lim["with_j2"] < lim["without"]  # J2 lowers the maximum latitude


def test_j2_derivatives_of_the_mode_periods_match_finite_differences():
    """d(period)/dJ2 at 0 by eigenvalue perturbation through the equilibrium, against one-sided differences."""
    from tether_jax.studies.j2 import mode_rows

    base = tj.TetherParams(n_segments=STUDY_N)
    rows = mode_rows(base, latitudes=(STUDY_LAT,), n_modes=3)
    fd = forward_difference(lambda x: np.asarray(tj.mode_periods(_with_j2(base, x), STUDY_LAT, 3)), 0.0, 1e-4)
    np.testing.assert_allclose([r["derivative"] for r in rows], fd, rtol=2e-4)
    assert all(abs(r["derivative"]) > 0 for r in rows)


def test_jacobi_integral_conserved_with_j2():
    """J2 is static in the rotating frame: the Jacobi integral (with the J2 potential) is conserved."""
    p = tj.TetherParams(n_segments=STUDY_N, earth=EARTH_J2)
    eq = tj.solve_equilibrium(p, 30.0)
    sim = tj.simulate(p, eq, 2 * 3600.0, counterweight_offset=np.array([300.0, 500.0, -200.0]), rtol=1e-10)
    assert sim.jacobi_drift < 1e-7
    # started at the J2 equilibrium at rest, it stays there
    rest = tj.simulate(p, eq, 2 * 3600.0, rtol=1e-10)  # the same solve settings: one compilation
    assert float(np.max(np.abs(np.asarray(rest.displacements)))) < 1e-6
