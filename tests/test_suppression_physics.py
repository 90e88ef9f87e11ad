"""The suppression means of MODEL.md 10 as physics terms (issue 21 item 1), at small n.

Each is checked by an independent criterion: the damper force against the
gradient of its Rayleigh dissipation function, Newton's third law, a slack
spring, the Jacobi balance of a short climb closing with the new energy books.
"""

from __future__ import annotations

import dataclasses

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.physics import forces
from tether_jax.physics.climber import climb_energy, climb_field
from tether_jax.physics.dampers import Dampers, harvested_energy, with_dampers
from tether_jax.physics.dynamics import displacement_accelerations, make_reference, tether_forces
from tether_jax.simulation.climb_setup import climb_args, initial_climb_state, paper_climber

N_SEG = 10


@pytest.fixture(scope="module")
def tether():
    p = tj.TetherParams(n_segments=N_SEG)
    eq = tj.solve_equilibrium(p, 30.0)
    return p, eq, eq.system(p)


def _motion(eq, seed=0, scale=1.0):
    rng = np.random.default_rng(seed)
    n = eq.positions.shape[0]
    return jnp.asarray(scale * rng.normal(size=(n, 3))), jnp.asarray(rng.normal(size=(n, 3)))


# ---------------------------------------------------------------- dampers
def test_zero_dampers_change_nothing(tether):
    """c = 0 everywhere: the accelerations are today's to the last bit."""
    _, eq, system = tether
    dx, v = _motion(eq)
    ref = make_reference(system, eq.positions)
    damped = with_dampers(system, Dampers(jnp.zeros(system.masses.shape[0])))
    a0 = displacement_accelerations(system, ref, dx, v)
    a1 = displacement_accelerations(damped, ref, dx, v)
    assert np.array_equal(np.asarray(a0), np.asarray(a1))


def test_damper_force_is_minus_the_gradient_of_the_rayleigh_function(tether):
    """The dampers' node forces equal -dR/dv, R = sum_j c_j (d_j' . d_j/|d_j|)^2 / 2 over taut springs."""
    _, eq, system = tether
    n = system.masses.shape[0]
    c = jnp.asarray(np.random.default_rng(1).uniform(1e3, 1e4, n))
    damped = eqx.tree_at(
        lambda s: s.dampers, system, Dampers(c, mass_per_coefficient=0.0), is_leaf=lambda x: x is None
    )
    pos = eq.positions
    _, v = _motion(eq, 2)
    d = forces.chain_differences(system.anchor, pos)
    taut = np.asarray(forces.safe_norm(d) >= system.rest_lengths)
    assert taut.all()

    def rayleigh(vel):
        d_dot = forces.chain_differences(jnp.zeros(3), vel)
        rate = jnp.sum(d_dot * d, axis=-1) / jnp.linalg.norm(d, axis=-1)
        return 0.5 * jnp.sum(c * rate**2)

    extra = tether_forces(damped, pos, v) - tether_forces(system, pos, v)
    expect = -jax.grad(rayleigh)(v)
    np.testing.assert_allclose(
        np.asarray(extra), np.asarray(expect), rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(expect)))
    )
    # Its power is -2 R: what damper_power books.
    assert float(jnp.sum(extra * v)) == pytest.approx(-2.0 * float(rayleigh(v)), rel=1e-9)


def test_damper_on_one_spring_is_equal_and_opposite_and_zero_when_slack(tether):
    _, eq, system = tether
    j = 4  # spring 4 joins nodes 3 and 4
    dampers = Dampers.on(system.masses.shape[0], [j], 5e3, mass_per_coefficient=0.0)
    damped = eqx.tree_at(lambda s: s.dampers, system, dampers, is_leaf=lambda x: x is None)
    _, v = _motion(eq, 3)
    extra = np.asarray(tether_forces(damped, eq.positions, v) - tether_forces(system, eq.positions, v))
    others = np.delete(extra, [j - 1, j], axis=0)
    assert np.all(others == 0.0)
    assert np.linalg.norm(extra[j]) > 0
    np.testing.assert_allclose(extra[j - 1], -extra[j], rtol=1e-12, atol=0)
    # Slack: bring node j down to within its rest length of node j-1: no damper force at all.
    pos = np.array(eq.positions)
    d = pos[j] - pos[j - 1]
    pos[j] = pos[j - 1] + 0.9 * float(system.rest_lengths[j]) * d / np.linalg.norm(d)
    slack = tether_forces(damped, jnp.asarray(pos), v) - tether_forces(system, jnp.asarray(pos), v)
    assert np.all(np.asarray(slack) == 0.0)


def test_damper_mass_is_shared_by_the_two_nodes_of_each_spring(tether):
    _, _, system = tether
    n = system.masses.shape[0]
    dampers = Dampers.on(n, [0, 3, n - 1], [2e3, 4e3, 6e3], mass_per_coefficient=2e-3)
    added = np.asarray(with_dampers(system, dampers).masses - system.masses)
    expect = np.zeros(n)
    expect[0] += 2.0  # spring 0: the anchor carries the other half
    expect[[2, 3]] += 4.0
    expect[[n - 2, n - 1]] += 6.0
    np.testing.assert_allclose(added, expect, rtol=1e-12)
    assert float(dampers.total_mass) == pytest.approx(24.0)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"coefficients": [1.0, -2.0]}, "Dampers.coefficients = -2.0"),
        ({"coefficients": [1.0], "efficiency": 1.5}, "Dampers.efficiency = 1.5"),
        ({"coefficients": [1.0], "mass_per_coefficient": -1.0}, "Dampers.mass_per_coefficient = -1.0"),
    ],
)
def test_bad_dampers_are_refused_with_one_line(kwargs, word):
    with pytest.raises(ValueError, match="valid range") as err:
        Dampers(**kwargs)
    assert word in str(err.value) and "\n" not in str(err.value)


def test_native_kernel_refuses_dampers(tether):
    from tether_jax.native.contract import supports

    _, _, system = tether
    assert supports(system) == (True, None)  # today's system passes
    damped = with_dampers(system, Dampers(jnp.ones(system.masses.shape[0])))
    ok, reason = supports(damped)
    assert not ok and reason.startswith("system.dampers = Dampers")


# ---------------------------------------------------------------- the climb's energy books
def _solve(field, y0, args, t1):
    term = diffrax.ODETerm(lambda t, y, a: field(t, y, a)[0])
    sol = diffrax.diffeqsolve(
        term, diffrax.Dopri8(), 0.0, t1, 1.0, y0, args=args,
        stepsize_controller=diffrax.PIDController(rtol=1e-11, atol=1e-6), max_steps=200_000,
    )  # fmt: skip
    assert sol.result == diffrax.RESULTS.successful
    return jax.tree_util.tree_map(lambda x: x[-1], sol.ys)


def parked_climb(p, eq, system, *, seed=4, t1=600.0):
    """A climber parked (its profile starts after t1) on a tether set moving: (args, y0, y1)."""
    climber = paper_climber(eq, p, start_time=1e7, mass=1.0)  # light: a small kink
    coupling = tj.Coupling()
    y0 = initial_climb_state(p, eq, tj.physics.stack_climbers(climber), coupling)
    _, v = _motion(eq, seed)
    v = v.at[:3].set(0.0)  # the climber's end of the tether starts at rest: its kink stays small
    y0 = eqx.tree_at(lambda y: y.tether.velocities, y0, v)
    args = dataclasses.replace(climb_args(p, eq, tj.physics.stack_climbers(climber), coupling), system=system)
    return args, y0


def _balance(args, y0, y1):
    parts = (args.system, args.reference, args.geometry, args.climbers, args.coupling)
    e0, e1 = climb_energy(*parts, y0), climb_energy(*parts, y1)
    work = float(jnp.sum(y1.elevator.drive_work)) + float(y1.damping_work)
    for leaf in ("damper_work",):
        if getattr(y1, leaf) is not None:
            work += float(getattr(y1, leaf))
    return float(e1 - e0) - work


def test_climb_jacobi_balance_closes_with_the_damper_work(tether):
    p, eq, system = tether
    n = system.masses.shape[0]
    dampers = Dampers.on(n, [1, 5, 9], 2e4)
    damped = with_dampers(system, dampers)
    args, y0 = parked_climb(p, eq, damped)
    y0 = dataclasses.replace(y0, damper_work=jnp.zeros(()))
    y1 = _solve(climb_field, y0, args, 600.0)
    work = float(y1.damper_work)
    balance = _balance(args, y0, y1)
    print(
        f"damper work {work:.4g} J, harvested {float(harvested_energy(dampers, work)):.4g} J, balance {balance:.3g} J"
    )
    assert work < 0 and abs(work) > 1e3
    assert abs(balance) < 1e-6 * abs(work)
    # Without the damper book the balance is off by the damper work (the book is needed and right).
    assert abs(balance + work) == pytest.approx(abs(work), rel=1e-6)
    assert float(harvested_energy(dampers, work)) == pytest.approx(-0.5 * work)


# ---------------------------------------------------------------- climber motion
from tether_jax.physics.profiles import ReversingSpeedProfile  # noqa: E402

BASE = tj.SpeedProfile(
    distance=200e3, cruise_speed=50.0, accel_distance=25e3, decel_time=1000.0, start_time=30.0
)


def _quad(f, a, b, pieces=200, order=20):
    """Gauss-Legendre on ``pieces`` equal pieces of [a, b] (the profile's joints fall on piece ends)."""
    x, w = np.polynomial.legendre.leggauss(order)
    edges = jnp.linspace(a, b, pieces + 1)
    mid, half = 0.5 * (edges[1:] + edges[:-1]), 0.5 * (edges[1:] - edges[:-1])
    t = (mid[:, None] + half[:, None] * jnp.asarray(x)[None]).ravel()
    return jnp.sum(jax.vmap(f)(t).reshape(pieces, order) * (half[:, None] * jnp.asarray(w)[None]))


def _reversing(stretch=0.05):
    return ReversingSpeedProfile(BASE, jnp.array([0.0, 0.3, -0.1]), jnp.array([0.8, 0.0, 0.2]), stretch)


def test_zero_coefficients_are_the_base_profile():
    flat = ReversingSpeedProfile.flat(BASE, 3)
    t = jnp.linspace(0.0, 6000.0, 601)
    np.testing.assert_allclose(
        np.asarray(jax.vmap(flat.speed)(t)), np.asarray(jax.vmap(BASE.speed)(t)), atol=1e-12
    )
    np.testing.assert_allclose(
        np.asarray(jax.vmap(flat.travelled)(t)),
        np.asarray(jax.vmap(BASE.travelled)(t)),
        rtol=1e-13,
        atol=1e-9,
    )
    assert float(flat.end_time) == float(BASE.end_time)


def test_reversing_profile_ramps_are_where_its_speed_ramps():
    """The ramps the ros2w step plans refine (accel_time, decel_time) are the stretched profile's
    own: with no coefficients its speed reaches v_c / (1 + s) exactly at start + accel_time and
    leaves it at end - decel_time (it is the base in stretched time), and profile_events finds
    both ramps (a profile without accel_time got none: the 100 s steps ran its ramp)."""
    from tether_jax.simulation.climb_rosw import profile_events

    s = 0.08
    flat = ReversingSpeedProfile(BASE, jnp.zeros(3), jnp.zeros(3), s)
    ta, td = float(flat.accel_time), float(flat.decel_time)
    assert ta == pytest.approx(float(BASE.accel_time) * (1 + s), rel=1e-14)
    assert td == pytest.approx(float(BASE.decel_time) * (1 + s), rel=1e-14)
    v_c = 50.0 / (1 + s)
    t0, t1 = float(flat.start_time), float(flat.end_time)
    for t, inside in ((t0 + ta, True), (t0 + 0.98 * ta, False), (t1 - td, True), (t1 - 0.98 * td, False)):
        v = float(flat.speed(jnp.asarray(t)))
        assert (abs(v - v_c) < 1e-9 * v_c) == inside, (t, v)
    climber = tj.Climber(flat, mass=1000.0, start_distance=100.0)
    arc = np.linspace(1e4, 3e5, 30)
    _, _, (start, arrival), ramps = profile_events(climber, arc)
    assert ramps == [(start, start + ta), (arrival - td, arrival)]


def test_reversing_profile_covers_the_distance_and_its_gradient_is_zero():
    prof = _reversing()
    t0, t1 = float(prof.start_time), float(prof.end_time)
    assert float(prof.travel_time) == pytest.approx(1.05 * float(BASE.travel_time), rel=1e-15)
    v = np.asarray(jax.vmap(prof.speed)(jnp.linspace(t0, t1, 4001)))
    assert v.min() < -1.0  # it backs up
    distance = float(_quad(prof.speed, t0, t1))
    assert distance == pytest.approx(200e3, rel=1e-10)
    # H(t) is the integral of V (the closed form against the quadrature), mid-trip.
    tm = t0 + 0.37 * (t1 - t0)
    assert float(prof.travelled(tm)) == pytest.approx(float(_quad(prof.speed, t0, tm, pieces=1000)), rel=1e-6)

    def dist(sine, cosine):
        p = ReversingSpeedProfile(BASE, sine, cosine, prof.stretch)
        return _quad(p.speed, t0, t1)

    g = jax.grad(dist, argnums=(0, 1))(prof.sine, prof.cosine)
    scale = 50.0 * t1  # v_c T, the distance per unit coefficient
    assert np.max(np.abs(np.concatenate([np.asarray(x) for x in g]))) < 1e-9 * scale
    # ... while the distance covered by mid-trip does depend on them (the check can fail).
    mid = jax.grad(lambda s: ReversingSpeedProfile(BASE, s, prof.cosine, prof.stretch).travelled(tm))(
        prof.sine
    )
    assert np.max(np.abs(np.asarray(mid))) > 1e-2 * scale


def test_trip_time_bound_is_refused_with_one_line():
    ReversingSpeedProfile.flat(BASE, 2, stretch=0.1)  # at the bound: fine
    with pytest.raises(
        ValueError, match=r"ReversingSpeedProfile.stretch = 0.2 is invalid: valid range is \[0.0, 0.1\]"
    ):
        ReversingSpeedProfile.flat(BASE, 2, stretch=0.2)
    ReversingSpeedProfile.flat(BASE, 2, stretch=0.2, max_trip_increase=0.25)
    with pytest.raises(ValueError, match="max_trip_increase = -0.1"):
        ReversingSpeedProfile.flat(BASE, 2, max_trip_increase=-0.1)


def test_reversing_profile_drives_the_climb_field(tether):
    """The climb's field takes it as any profile: the drive's target is its V(t), on the pure-JAX path."""
    from tether_jax.simulation.climb_chunk import climb_solvers

    p, eq, system = tether
    climber = tj.Climber(profile=_reversing(), mass=1000.0, start_distance=100.0)
    climbers = tj.physics.stack_climbers(climber)
    _, use, reason = climb_solvers(None, system, climbers, tj.Coupling())
    assert use is False and reason.startswith("climbers.profile = ReversingSpeedProfile")
    y0 = initial_climb_state(p, eq, climbers, tj.Coupling())
    args = climb_args(p, eq, climbers, tj.Coupling())
    t = 2000.0
    _, terms = climb_field(t, y0, args)
    assert float(terms["target_speed"][0]) == pytest.approx(float(climber.profile.speed(t)), rel=1e-14)


# ---------------------------------------------------------------- anchor motion
from tether_jax.physics.anchor import AnchorMotion, anchor_kinematics, anchor_offset  # noqa: E402


def _anchor_motion(t1=600.0):
    """East and north offsets of ~100 m and ~1.5 m/s over [0, t1]."""
    return AnchorMotion(
        jnp.array([60.0, 25.0]), jnp.array([30.0, 0.0]), jnp.array([0.0, -20.0]), jnp.array([40.0, 10.0]),
        start_time=0.0, end_time=t1,
    )  # fmt: skip


def _moving(system, motion):
    return eqx.tree_at(lambda s: s.anchor_motion, system, motion, is_leaf=lambda x: x is None)


def test_moving_anchor_stays_on_the_sphere_and_matches_its_offsets(tether):
    _, _, system = tether
    moving = _moving(system, _anchor_motion())
    radius = float(jnp.linalg.norm(system.anchor))
    for t in np.linspace(0.0, 600.0, 13):
        delta, vel, _ = anchor_kinematics(moving, t)
        r0 = np.asarray(system.anchor, float) + np.asarray(delta)
        assert abs(np.linalg.norm(r0) - radius) < 1e-8  # |r_0(t)| = R_E (to the round-off of 6e6 m)
        # The velocity is tangent to the sphere and of speed sqrt(e'^2 + n'^2) (NumPy, by the offsets' jvp).
        (e, n), (de, dn) = moving.anchor_motion.offsets_and_rates(t)
        assert abs(np.dot(np.asarray(vel), r0)) < 1e-9 * radius
        # (to n tan(theta0) / R_E ~ 1e-5: the east step is taken at the anchor's latitude, as MODEL.md 10 writes it)
        assert np.linalg.norm(np.asarray(vel)) == pytest.approx(float(np.hypot(de, dn)), rel=1e-4, abs=1e-12)
        # Independent: the formula of MODEL.md 10 in NumPy (the anchor is at longitude 0).
        lat = np.arctan2(float(system.anchor[2]), float(system.anchor[0]))
        la, lo = lat + float(n) / radius, float(e) / (radius * np.cos(lat))
        expect = radius * np.array([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)])
        np.testing.assert_allclose(r0, expect, rtol=0, atol=1e-7)
    # Zero and at rest at t = 0 and after the window.
    for t in (0.0, 600.0, 900.0):
        delta, vel, _ = anchor_kinematics(moving, t)
        assert np.all(np.asarray(delta) == 0.0) or np.max(np.abs(np.asarray(delta))) < 1e-20
        assert np.max(np.abs(np.asarray(vel))) < 1e-12
    assert float(jnp.linalg.norm(anchor_offset(moving, 300.0))) > 10.0  # it does move


def test_still_anchor_changes_nothing(tether):
    """Zero offsets: the accelerations and the energy are today's to the last bit."""
    _, eq, system = tether
    dx, v = _motion(eq, 5)
    ref = make_reference(system, eq.positions)
    still = _moving(system, AnchorMotion.still(3, end_time=600.0))
    for t in (0.0, 123.0):
        a0 = displacement_accelerations(system, ref, dx, v, t=t)
        a1 = displacement_accelerations(still, ref, dx, v, t=t)
        assert np.array_equal(np.asarray(a0), np.asarray(a1))
    from tether_jax.physics.dynamics import perturbation_energy

    assert float(perturbation_energy(still, ref, dx, v, 50.0)) == float(perturbation_energy(system, ref, dx, v))


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"east_sine": [2e4]}, "AnchorMotion offset max(|e|, |n|) = "),
        ({"east_sine": [200.0], "end_time": 100.0}, "AnchorMotion speed max sqrt(e'^2 + n'^2) = "),
        ({"east_sine": [2e3], "max_offset": 1e3}, "valid range is [0, 1000] m (max_offset"),
        ({"start_time": -1.0}, "AnchorMotion.start_time = -1.0"),
        ({"start_time": 5.0, "end_time": 5.0}, "AnchorMotion.end_time = 5.0"),
    ],
)
def test_bad_anchor_motion_is_refused_with_one_line(kwargs, word):
    base = {"east_sine": [0.0], "east_cosine": [0.0], "north_sine": [0.0], "north_cosine": [0.0], "end_time": 1e5}
    with pytest.raises(ValueError, match="is invalid") as err:
        AnchorMotion(**(base | kwargs))
    assert word in str(err.value) and "\n" not in str(err.value)


def test_native_kernel_refuses_anchor_motion(tether):
    from tether_jax.native.contract import supports

    _, _, system = tether
    ok, reason = supports(_moving(system, _anchor_motion()))
    assert not ok and reason.startswith("system.anchor_motion = AnchorMotion")


def _anchor_books(y0):
    return dataclasses.replace(y0, anchor_work=jnp.zeros(()))


def _balance_at(args, y0, y1, t1):
    parts = (args.system, args.reference, args.geometry, args.climbers, args.coupling)
    e0, e1 = climb_energy(*parts, y0, t=0.0), climb_energy(*parts, y1, t=t1)
    work = float(jnp.sum(y1.elevator.drive_work)) + float(y1.damping_work)
    for leaf in ("damper_work", "anchor_work"):
        if getattr(y1, leaf) is not None:
            work += float(getattr(y1, leaf))
    return float(e1 - e0) - work


def test_climb_jacobi_balance_closes_with_the_anchor_work(tether):
    """The climber parked on spring 0 (its node a is the moving anchor); dampers on too."""
    p, eq, system = tether
    t1 = 600.0
    moving = _moving(with_dampers(system, Dampers.on(system.masses.shape[0], [0, 5], 2e4)), _anchor_motion(t1))
    args, y0 = parked_climb(p, eq, moving)
    assert int(climb_field(0.0, y0, args)[1]["contact"][0]) == 0
    y0 = dataclasses.replace(_anchor_books(y0), damper_work=jnp.zeros(()))
    y1 = _solve(climb_field, y0, args, t1)
    work = float(y1.anchor_work)
    balance = _balance_at(args, y0, y1, t1)
    print(f"anchor work {work:.4g} J, damper work {float(y1.damper_work):.4g} J, balance {balance:.3g} J")
    assert abs(work) > 1e2  # (a closed anchor loop on a near-static tether: its net work is small)
    assert abs(balance) < 1e-5 * abs(work)
    # Without the anchor book the balance is off by the anchor work.
    assert abs(balance + work) == pytest.approx(abs(work), rel=1e-6)


def test_anchor_work_is_the_quadrature_of_spring_0_force_times_anchor_velocity(tether):
    """Climber on spring 2 (so the force on the anchor is spring 0's): NumPy Simpson from saved states."""
    p, eq, system = tether
    t1 = 600.0
    motion = _anchor_motion(t1)
    moving = _moving(system, motion)
    arc = np.asarray(tj.physics.arc_positions(eq))
    climber = paper_climber(eq, p, start_time=1e7, mass=1.0, start_distance=float(arc[1]) + 1e3)
    climbers = tj.physics.stack_climbers(climber)
    coupling = tj.Coupling()
    y0 = _anchor_books(initial_climb_state(p, eq, climbers, coupling))
    y0 = eqx.tree_at(lambda y: y.tether.velocities, y0, _motion(eq, 6)[1].at[:3].set(0.0))
    args = dataclasses.replace(climb_args(p, eq, climbers, coupling), system=moving)
    assert int(climb_field(0.0, y0, args)[1]["contact"][0]) == 2
    ts = np.linspace(0.0, t1, 1201)
    term = diffrax.ODETerm(lambda t, y, a: climb_field(t, y, a)[0])
    sol = diffrax.diffeqsolve(
        term, diffrax.Dopri8(), 0.0, t1, 1.0, y0, args=args, saveat=diffrax.SaveAt(ts=jnp.asarray(ts)),
        stepsize_controller=diffrax.PIDController(rtol=1e-11, atol=1e-6), max_steps=200_000,
    )  # fmt: skip
    dx0 = np.asarray(sol.ys.tether.displacements[:, 0])
    v0 = np.asarray(sol.ys.tether.velocities[:, 0])
    # NumPy: r_0(t) from MODEL.md 10 and r_0'(t) by its chain rule, from the offsets and their rates.
    anchor = np.asarray(system.anchor, float)
    radius = np.linalg.norm(anchor)
    lat = np.arctan2(anchor[2], anchor[0])

    (es, ns), (des, dns) = (np.asarray(x) for x in jax.vmap(motion.offsets_and_rates)(jnp.asarray(ts)))

    def r0_and_rate(i):
        e, n, de, dn = es[i], ns[i], des[i], dns[i]
        la, lo = lat + n / radius, e / (radius * np.cos(lat))
        dla, dlo = dn / radius, de / (radius * np.cos(lat))
        cla, sla, clo, slo = np.cos(la), np.sin(la), np.cos(lo), np.sin(lo)
        pos = radius * np.array([cla * clo, cla * slo, sla])
        rate = radius * np.array([-sla * clo * dla - cla * slo * dlo, -sla * slo * dla + cla * clo * dlo, cla * dla])
        return pos, rate

    power = np.empty_like(ts)
    k, rest = float(system.stiffness[0]), float(system.rest_lengths[0])
    c = float(system.damping[0])
    for i in range(len(ts)):
        a, rv = r0_and_rate(i)
        d = (np.asarray(eq.positions[0]) - anchor) + dx0[i] - (a - anchor)
        length = np.linalg.norm(d)
        tension = k * (length - rest) + c * np.dot(v0[i] - rv, d) / length if length >= rest else 0.0
        power[i] = -tension * np.dot(d / length, rv)  # the force on the anchor is +T d/|d|
    quad = (ts[1] - ts[0]) / 3 * (power[0] + power[-1] + 4 * power[1:-1:2].sum() + 2 * power[2:-1:2].sum())
    work = float(sol.ys.anchor_work[-1])
    print(f"anchor work {work:.6g} J, NumPy quadrature {quad:.6g} J")
    assert abs(work) > 1e2
    assert work == pytest.approx(quad, rel=1e-5)


# ---------------------------------------------------------------- reachable from tj.climb
def test_tj_climb_takes_suppression_and_its_energy_balance_counts_their_work(tether):
    p, eq, system = tether
    t1 = 1200.0
    n = system.masses.shape[0]
    dampers = Dampers.on(n, [1, 5], 2e4)
    motion = _anchor_motion(t1)
    sup = tj.physics.Suppression(dampers=dampers, anchor_motion=motion)
    climber = paper_climber(eq, p, start_time=0.0)
    out = tj.climb(
        p, eq, climber, t1=t1, suppression=sup, solve=tj.SolveOptions(rtol=1e-9, atol=1e-3),
        save=tj.SaveOptions(chunk_duration=600.0, save_interval=60.0),
    )  # fmt: skip
    assert out.result_name == "successful"
    assert out.stats["native"] is False
    track = {k: np.asarray(v) for k, v in out.track.items()}
    damper, anchor = track["damper_work"][-1], track["anchor_work"][-1]
    assert damper < 0 and abs(anchor) > 0
    # The climbing 1000 kg climber's coupling law leaves a balance of the order of its kink energy
    # (~5e6 J here, docs/climb.md), far above these books: the precise Jacobi balance with the books
    # is the parked-climber test above; here the run's own energy check (Checks) passed with them.
    assert np.all(np.isfinite(np.asarray(out.energy_balance)))
    s = out.summary()
    assert s["damper_mass_kg"] == pytest.approx(float(dampers.total_mass))
    assert s["harvested_energy_J"] == pytest.approx(-0.5 * damper)
    assert s["drive_work_J"] == pytest.approx(float(np.sum(track["drive_work"][-1])))
    offset, speed = motion.max_offset_and_speed()
    assert s["anchor_max_offset_km"] == pytest.approx(offset / 1e3) and 0 < offset <= 1e4
    assert 0 < s["anchor_max_speed_m_s"] <= 2.0
    with pytest.raises(ValueError, match="suppression must be"):
        tj.climb(p, eq, climber, t1=t1, suppression=dampers)
