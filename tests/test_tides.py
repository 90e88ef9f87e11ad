"""Lunisolar tides (MODEL.md section 9): the tidal acceleration, its bookkeeping, its plumbing.

The answers come another way: the direct two-term formula in extended
precision, the quadrupole limit and its error's scaling, the work integral
against the Jacobi integral, an independent NumPy sum over the ephemeris'
bodies, and finite differences in time.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.integrate.state import SimState, TetherDeviation, initial_state, state_field
from tether_jax.physics import ephemeris, forces
from tether_jax.physics.dynamics import FreeArgs, make_reference
from tether_jax.physics.tides import Tides

TIDES = Tides.at("2026-03-20T00:00")
# One solver, chunk length and save count for every simulation here: one compilation serves them all.
RUN = dict(solver="tsit5", rtol=1e-10, chunk_duration=1800.0, saves_per_chunk=5)
MOON_DISTANCE = 3.84e8
SUN_DISTANCE = 1.496e11


def _direct_longdouble(r, rb, mu):
    """mu ((r_b - r)/|r_b - r|^3 - r_b/|r_b|^3) in 80-bit extended precision."""
    r, rb = r.astype(np.longdouble), rb.astype(np.longdouble)
    d = rb[None] - r
    return mu * (d / np.linalg.norm(d, axis=1)[:, None] ** 3 - rb / np.linalg.norm(rb) ** 3)


@pytest.mark.parametrize(
    ("mu", "distance"), [(ephemeris.MU_MOON, MOON_DISTANCE), (ephemeris.MU_SUN, SUN_DISTANCE)]
)
def test_tide_equals_the_direct_formula(mu, distance):
    rng = np.random.default_rng(0)
    rb = rng.normal(size=3)
    rb *= distance / np.linalg.norm(rb)
    r = rng.normal(scale=5e7, size=(50, 3))
    got = np.asarray(forces.third_body_tide(jnp.asarray(r), jnp.asarray(rb), mu))
    want = _direct_longdouble(r, rb, mu).astype(float)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.max(np.abs(want)))
    # and in the simulator's component-major layout
    got_cm = np.asarray(forces.third_body_tide(jnp.asarray(r.T), jnp.asarray(rb), mu, axis=0)).T
    np.testing.assert_allclose(got_cm, got, rtol=1e-15, atol=0)


def test_tide_tends_to_its_quadrupole():
    """|r| << |r_b|: a -> (mu/|r_b|^3)(3 (e_b.r) e_b - r), with an error of order |r|/|r_b| (octupole)."""
    rng = np.random.default_rng(1)
    rb = np.array([MOON_DISTANCE, 0.0, 0.0])
    direction = rng.normal(size=(20, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    errors = []
    for size in (4e7, 2e7, 1e7, 5e6):
        r = direction * size
        a = np.asarray(forces.third_body_tide(jnp.asarray(r), jnp.asarray(rb), ephemeris.MU_MOON))
        e = rb / np.linalg.norm(rb)
        quad = ephemeris.MU_MOON / np.linalg.norm(rb) ** 3 * (3 * (r @ e)[:, None] * e - r)
        rel = np.max(np.linalg.norm(a - quad, axis=1)) / np.max(np.linalg.norm(quad, axis=1))
        assert rel < 3 * size / np.linalg.norm(rb)
        errors.append(rel)
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 2.0, rtol=0.1)  # first order in |r| / |r_b|


_acceleration = eqx.filter_jit(lambda tides, r, t: tides.acceleration(r, jnp.asarray(t), tj.Earth()))


def test_tides_sum_the_bodies_of_the_ephemeris_in_the_rotating_frame():
    """Tides.acceleration = the two bodies' direct formula at their rotating-frame positions (NumPy)."""
    earth = tj.Earth()
    t = 7.3 * 3600.0
    r = np.random.default_rng(2).normal(scale=4e7, size=(8, 3))
    tt_days = TIDES.epoch_tt_days + t / 86400.0
    angle = ephemeris.gmst(TIDES.epoch_tt_days - TIDES.tt_minus_ut1 / 86400.0) + earth.omega * t
    want = np.zeros(r.shape, np.longdouble)
    for fn, mu in ((ephemeris.moon_position, ephemeris.MU_MOON), (ephemeris.sun_position, ephemeris.MU_SUN)):
        pos = np.asarray(fn(tt_days))
        c, s = np.cos(float(angle)), np.sin(float(angle))
        rb = np.array([c * pos[0] + s * pos[1], -s * pos[0] + c * pos[1], pos[2]])
        want += _direct_longdouble(r, rb, mu)
    got = np.asarray(_acceleration(TIDES, jnp.asarray(r), jnp.asarray(t)))
    np.testing.assert_allclose(got, want.astype(float), rtol=1e-11, atol=1e-11 * float(np.max(np.abs(want))))
    # the Moon and the Sun alone add up to both
    only = [
        _acceleration(Tides.at("2026-03-20T00:00", moon=m, sun=not m), jnp.asarray(r), jnp.asarray(t))
        for m in (True, False)
    ]
    np.testing.assert_allclose(np.asarray(only[0] + only[1]), got, rtol=1e-13, atol=1e-22)
    # the frame turns with the Earth: a day later the lunar tide pattern has moved by about 12 deg
    # (the Moon's daily motion), not by a whole turn
    a0 = np.asarray(_acceleration(TIDES, jnp.array([[4.2e7, 0, 0.0]]), jnp.asarray(0.0)))[0]
    a1 = np.asarray(_acceleration(TIDES, jnp.array([[4.2e7, 0, 0.0]]), jnp.asarray(86164.1)))[0]
    assert np.linalg.norm(a1 - a0) < 0.5 * np.linalg.norm(a0)


def test_rotating_frame_follows_sidereal_time_over_a_month():
    """The frame turns at omega_E from GMST(epoch): the bodies' positions a month on match the
    ephemeris rotated by GMST at that date to 3e-5 rad (6 arcsec: the equinox of date precesses by
    50 arcsec a year against the frame that turns at omega_E; 4 arcsec in 30 days)."""
    earth = tj.Earth()
    for t in (0.0, 15.3 * 86400.0, 30 * 86400.0):
        tt = TIDES.epoch_tt_days + t / 86400.0
        ut1 = tt - TIDES.tt_minus_ut1 / 86400.0
        for (_, got), fn in zip(
            TIDES.body_positions(t, earth), (ephemeris.moon_position, ephemeris.sun_position), strict=True
        ):
            want = np.asarray(ephemeris.earth_fixed(fn(tt), ephemeris.gmst(ut1)))
            got = np.asarray(got)
            angle = np.arccos(np.clip(got @ want / (np.linalg.norm(got) * np.linalg.norm(want)), -1, 1))
            assert angle < 3e-5 and abs(np.linalg.norm(got) / np.linalg.norm(want) - 1) < 1e-14
    # and longitude moves the anchor meridian east: the bodies appear turned west by it
    east = Tides.at("2026-03-20T00:00", longitude_deg=90.0)
    a, b = (np.asarray(x.body_positions(0.0, earth)[0][1]) for x in (TIDES, east))
    np.testing.assert_allclose(b, [a[1], -a[0], a[2]], rtol=1e-12, atol=1e-3)


def test_tidal_acceleration_is_differentiable_in_time():
    r = jnp.array([[1e8 * 0.86, 0.0, 1e8 * 0.5]])
    earth = tj.Earth()
    f = jax.jit(lambda t: TIDES.acceleration(r, t, earth)[0])
    t0, h = 5000.0, 10.0
    d = np.asarray(jax.jit(lambda t: jax.jvp(f, (t,), (jnp.ones_like(t),))[1])(jnp.asarray(t0)))
    fd = (np.asarray(f(t0 + h)) - np.asarray(f(t0 - h))) / (2 * h)
    np.testing.assert_allclose(d, fd, rtol=1e-6, atol=1e-8 * float(np.max(np.abs(fd))))


@pytest.fixture(scope="module")
def tethered():
    p = tj.TetherParams(n_segments=10, tides=TIDES)
    return p, tj.solve_equilibrium(p, 30.0)


def test_field_with_tides_adds_exactly_the_tidal_acceleration(tethered):
    p, eq = tethered
    system = eq.system(p)
    ref = make_reference(system, eq.positions)
    y = initial_state(eq, counterweight_offset=np.array([100.0, -50.0, 30.0]))
    y = SimState(y.tether, jnp.zeros(()))
    t = 3600.0
    with_tides = state_field(t, y, FreeArgs(system, ref))
    without = state_field(t, SimState(y.tether), FreeArgs(system.without_tides(), ref))
    r = np.asarray(eq.positions) + np.asarray(y.tether.displacements)
    a_tide = np.asarray(TIDES.acceleration(jnp.asarray(r), t, p.earth))
    np.testing.assert_allclose(
        np.asarray(with_tides.tether.velocities) - np.asarray(without.tether.velocities),
        a_tide,
        rtol=1e-6,
        atol=1e-12,
    )
    # the work rate is sum m a_tide . v
    v = np.asarray(y.tether.velocities)
    assert float(with_tides.tidal_work) == pytest.approx(
        float(np.sum(np.asarray(eq.masses)[:, None] * a_tide * v))
    )
    # without tides the field ignores t
    a = state_field(0.0, SimState(y.tether), FreeArgs(system.without_tides(), ref))
    np.testing.assert_array_equal(np.asarray(a.tether.velocities), np.asarray(without.tether.velocities))


def test_jacobi_integral_changes_by_the_tidal_work(tethered):
    """H(t) - H(0) = the work of the tides, integrated alongside the state (undamped); damped, less."""
    p, eq = tethered
    sim = tj.simulate(p, eq, 6 * 3600.0, **RUN)
    e, w = np.asarray(sim.energy), np.asarray(sim.tidal_work)
    assert np.max(np.abs(w)) > 1e3  # the tides do work (J) ...
    assert np.max(np.abs(sim.energy_residual)) < 1e-8 * np.max(np.abs(e))  # ... and it is all of dH
    damped = dataclasses.replace(p, damping_time=jnp.asarray(50.0))
    sim_d = tj.simulate(damped, eq, 6 * 3600.0, **RUN)
    loss = -sim_d.energy_residual  # energy dissipated by Kelvin-Voigt damping
    assert loss[-1] > 0 and np.all(np.diff(loss) > -1e-9 * np.max(np.abs(sim_d.energy)))


def test_equilibrium_and_modes_ignore_tides(tethered):
    p, eq = tethered
    # tides are a forcing: the equilibrium and the modes are the tide-free ones
    plain = dataclasses.replace(p, tides=None)
    eq0 = tj.solve_equilibrium(plain, 30.0)
    np.testing.assert_array_equal(np.asarray(eq.positions), np.asarray(eq0.positions))
    m1, m0 = tj.modal_analysis(p, eq, 3), tj.modal_analysis(plain, eq0, 3)
    np.testing.assert_array_equal(m1.periods_h, m0.periods_h)


def test_resume_with_tides_gives_the_same_run(tethered, tmp_path):
    p, eq = tethered
    kw = dict(checkpoint_dir=tmp_path / "ck", **RUN)
    whole = tj.simulate(p, eq, 3600.0, **RUN)

    def stop(k, record):
        if k == 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        tj.simulate(p, eq, 3600.0, on_chunk=stop, **kw)
    resumed = tj.simulate(p, eq, 3600.0, **kw)
    assert resumed.stats["chunks_done"] == 2
    np.testing.assert_array_equal(np.asarray(resumed.tidal_work), np.asarray(whole.tidal_work))
    np.testing.assert_array_equal(np.asarray(resumed.displacements), np.asarray(whole.displacements))
    # another epoch is another run: its checkpoint is refused
    other = dataclasses.replace(p, tides=Tides.at("2026-03-21T00:00"))
    with pytest.raises(tj.CheckpointError):
        tj.simulate(other, eq, 3600.0, **kw)
    moon_only = dataclasses.replace(p, tides=Tides.at("2026-03-20T00:00", sun=False))
    with pytest.raises(tj.CheckpointError):
        tj.simulate(moon_only, eq, 3600.0, **kw)


def test_tides_validation():
    with pytest.raises(ValueError, match="neither"):
        Tides.at(moon=False, sun=False)
    with pytest.raises(ValueError, match="longitude_deg"):
        Tides.at(longitude_deg=400.0)
    with pytest.raises(ValueError, match="must be a Tides"):
        tj.TetherParams(tides="moon")
    p = tj.TetherParams(n_segments=10)
    eq = tj.solve_equilibrium(p, 30.0)  # compiled already (the tides are stripped from the static solve)
    y = SimState(TetherDeviation(jnp.zeros((11, 3)), jnp.zeros((11, 3))), jnp.zeros(()))
    with pytest.raises(ValueError, match="tidal_work"):
        tj.simulate(p, eq, 60.0, y0=y)
