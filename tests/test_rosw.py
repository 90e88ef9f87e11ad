"""The Rosenbrock-W climb engine (issue 20): its linear algebra, its method, its plan and its climbs.

Independent checks: the block Thomas solve and the structured W solve against
dense NumPy solves of the same matrices; ROS2's order 2 for an inexact (W) matrix
on a linear system with a closed form; the planned grid's boundaries against the
events it was given; and a climb against the explicit Dopri8 reference run in the
test, with the energy books' balance against the drive's work.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.integrate.blocktri import thomas_factor, thomas_solve
from tether_jax.integrate.rosenbrock import GAMMA, hermite, plan_grid, ros2_step, sample_steps
from tether_jax.physics.climber import climb_field, stack_climbers
from tether_jax.physics.elevator import Coupling
from tether_jax.simulation.climb_setup import climb_args, initial_climb_state, paper_climber
from tether_jax.simulation.climb_w import (
    NB,
    NC,
    ClimbParts,
    local_jacobian,
    local_jacobians,
    step_border,
    tether_blocks,
    tether_w,
    w_solve,
)


def _dense_blocktri(lower, diag, upper):
    """The dense matrix of the block-tridiagonal (lower (n-1, b, b), diag (n, b, b), upper)."""
    n, b = diag.shape[:2]
    a = np.zeros((n * b, n * b))
    for i in range(n):
        a[b * i : b * i + b, b * i : b * i + b] = diag[i]
    for i in range(n - 1):
        a[b * (i + 1) : b * (i + 2), b * i : b * i + b] = lower[i]
        a[b * i : b * i + b, b * (i + 1) : b * (i + 2)] = upper[i]
    return a


def test_thomas_solve_matches_a_dense_solve():
    rng = np.random.default_rng(0)
    n, b = 7, 3
    lower, upper = rng.normal(size=(2, n - 1, b, b))
    diag = rng.normal(size=(n, b, b)) + 8.0 * np.eye(b)
    dense = _dense_blocktri(lower, diag, upper)
    rhs = rng.normal(size=(n, b))
    f = thomas_factor(jnp.asarray(lower), jnp.asarray(diag), jnp.asarray(upper))
    x = np.asarray(thomas_solve(f, jnp.asarray(rhs)))
    np.testing.assert_allclose(x.ravel(), np.linalg.solve(dense, rhs.ravel()), rtol=1e-12, atol=1e-12)
    many = rng.normal(size=(n, b, 4))
    xs = np.asarray(thomas_solve(f, jnp.asarray(many)))
    np.testing.assert_allclose(xs.reshape(n * b, 4), np.linalg.solve(dense, many.reshape(n * b, 4)), atol=1e-12)


def test_thomas_solve_derivatives_are_the_dense_solve_s():
    """thomas_solve's own jvp (a second solve of the tangent when the factor is constant, the
    elimination's jvp when it moves) and the reverse mode, against the dense inverse's closed forms:
    d x = A^-1 d r with A fixed, d x = -A^-1 dA x when the blocks move (through the factor)."""
    rng = np.random.default_rng(1)
    n, b = 6, 3
    lower, upper = rng.normal(size=(2, n - 1, b, b))
    diag = rng.normal(size=(n, b, b)) + 8.0 * np.eye(b)
    a = _dense_blocktri(lower, diag, upper)
    rhs, dr = rng.normal(size=(2, n, b))
    f = jax.lax.stop_gradient(thomas_factor(jnp.asarray(lower), jnp.asarray(diag), jnp.asarray(upper)))
    x, dx = jax.jvp(lambda r: thomas_solve(f, r), (jnp.asarray(rhs),), (jnp.asarray(dr),))
    np.testing.assert_allclose(np.asarray(dx).ravel(), np.linalg.solve(a, dr.ravel()), atol=1e-12)
    w = rng.normal(size=(n, b))
    g = jax.grad(lambda r: jnp.sum(w * thomas_solve(f, r)))(jnp.asarray(rhs))  # A^-T w
    np.testing.assert_allclose(np.asarray(g).ravel(), np.linalg.solve(a.T, w.ravel()), atol=1e-12)
    d_diag = rng.normal(size=diag.shape)

    def moving(s):
        return thomas_solve(thomas_factor(jnp.asarray(lower), jnp.asarray(diag) + s * d_diag, jnp.asarray(upper)), rhs)

    _, dxs = jax.jvp(moving, (0.0,), (1.0,))
    x_np = np.linalg.solve(a, rhs.ravel())
    expect = -np.linalg.solve(a, _dense_blocktri(0 * lower, d_diag, 0 * upper) @ x_np)
    np.testing.assert_allclose(np.asarray(dxs).ravel(), expect, atol=1e-11)
    np.testing.assert_allclose(float(jax.grad(lambda s: jnp.sum(w * moving(s)))(0.0)), w.ravel() @ expect, rtol=1e-10)


def test_ros2_is_second_order_with_an_inexact_matrix():
    """A W-method: the order holds whatever W's matrix is (here half the true Jacobian)."""
    a = jnp.array([[-1.0, 3.0], [-3.0, -1.0]])
    w_a = 0.5 * a  # deliberately wrong
    y0 = jnp.array([1.0, 0.0])
    t1 = 2.0
    exact = np.asarray(jax.scipy.linalg.expm(a * t1) @ y0)

    def run(n):
        h = t1 / n
        solve = lambda r: jnp.linalg.solve(jnp.eye(2) - GAMMA * h * w_a, r)  # noqa: E731
        y = y0
        for i in range(n):
            y, _ = ros2_step(lambda t, u: a @ u, solve, i * h, h, y)
        return np.linalg.norm(np.asarray(y) - exact)

    errors = [run(n) for n in (40, 80, 160)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 2.0) < 0.15), orders


def test_ros2_stability_function_against_its_closed_form():
    """One step on y' = lambda y with the exact W is R(z) y, z = h lambda: against the closed form
    R(z) - e^z = (gamma - gamma^2 - 1/6) z^3 + O(z^4) (the phase error on the resolved modes:
    -1.374 for gamma = 1 + 1/sqrt(2), 0.040 for 1 - 1/sqrt(2); docs/engine_study.md), R(z) -> 0 as
    z -> -inf and along the imaginary axis (L-stable), and |R| <= 1 on the imaginary axis."""

    def r(z):
        solve = lambda u: u / (1.0 - GAMMA * z)  # noqa: E731  (h = 1, W = 1 - gamma z)
        y1, _ = ros2_step(lambda t, u: z * u, solve, 0.0, 1.0, jnp.asarray(1.0 + 0j))
        return complex(y1)

    c3 = GAMMA - GAMMA**2 - 1.0 / 6.0
    for z in (1e-2j, -1e-2, 2e-2 * np.exp(0.7j)):
        assert abs((r(z) - np.exp(z)) / z**3 - c3) < 10.0 * abs(z)  # the O(z^4) rest (its coefficient 5.6)
    assert abs(r(-1e8)) < 1e-7 and abs(r(1e8j)) < 1e-7
    for y in (0.1, 1.0, 3.0, 30.0):
        assert abs(r(1j * y)) <= 1.0 + 1e-12


def test_hermite_is_exact_for_a_cubic():
    p = lambda t: 2.0 - t + 0.5 * t**2 - 0.25 * t**3  # noqa: E731
    dp = lambda t: -1.0 + t - 0.75 * t**2  # noqa: E731
    t0, h = 0.3, 1.7
    for theta in (0.0, 0.25, 0.6, 1.0):
        got = hermite(p(t0), dp(t0), p(t0 + h), dp(t0 + h), h, theta)
        assert abs(got - p(t0 + theta * h)) < 1e-12


def test_plan_grid_ends_steps_at_every_event_and_bounds_them():
    events = [13.7, 250.0, 250.02, 999.99]
    starts, lengths = plan_grid(0.0, 1000.0, 100.0, events, fine=[(400.0, 460.0, 20.0)])
    ends = starts + lengths
    assert starts[0] == 0.0 and abs(ends[-1] - 1000.0) < 1e-9
    np.testing.assert_allclose(ends[:-1], starts[1:])
    for e in events:  # each event is a step boundary
        assert np.min(np.abs(np.concatenate([starts, ends]) - e)) < 1e-9
    assert np.all(lengths <= 100.0 + 1e-9)
    inside = (starts >= 400.0 - 1e-9) & (ends <= 460.0 + 1e-9)
    assert inside.any() and np.all(lengths[inside] <= 20.0 + 1e-9)
    j, theta = sample_steps(starts, lengths, [0.0, 250.0, 500.0, 1000.0])
    np.testing.assert_allclose(starts[j] + theta * lengths[j], [0.0, 250.0, 500.0, 1000.0])


def _dense_a(blocks, jl, k, n, m):
    """The structured approximate A, dense (tether ravel, then z): (tether part, climber part).
    ``k``: an int (one climber, ``jl`` (10, 31)) or a list of K (``jl`` (K, 10, 31))."""
    lower, diag, upper = (np.asarray(x) for x in blocks)
    at = np.zeros((6 * n + m, 6 * n + m))
    ac = np.zeros_like(at)
    for i in range(n):
        at[6 * i : 6 * i + 3, 6 * i + 3 : 6 * i + 6] = np.eye(3)
        at[6 * i + 3 : 6 * i + 6, 6 * i : 6 * i + 6] = diag[i]
    for i in range(n - 1):
        at[6 * (i + 1) + 3 : 6 * (i + 1) + 6, 6 * i : 6 * i + 6] = lower[i]
        at[6 * i + 3 : 6 * i + 6, 6 * (i + 1) : 6 * (i + 1) + 6] = upper[i]
    ks = [k] if np.ndim(k) == 0 else list(k)
    jls = np.asarray(jl).reshape(len(ks), 10, -1)
    n_c = len(ks)
    for c, (kc, jc) in enumerate(zip(ks, jls, strict=True)):
        nodes = [max(kc - 1, 0), kc]
        # z ravels the positions (K, 3), the velocities (K, 3), the integrals (K): climber c's 7
        own = [6 * n + 3 * c + j for j in range(3)] + [6 * n + 3 * n_c + 3 * c + j for j in range(3)]
        own += [6 * n + 6 * n_c + c]
        # the columns' nodes k - 2 .. k + 1; one off the chain has zero columns (np.add.at: duplicates add)
        cn = [min(max(i, 0), n - 1) for i in range(kc - 2, kc + 2)]
        cols = [6 * cn[j // 3] + j % 3 for j in range(3 * NB)]
        cols = np.asarray(cols + [6 * cn[j // 3] + 3 + j % 3 for j in range(3 * NB)] + own)
        for r_i in range(6):
            np.add.at(ac, (6 * nodes[r_i // 3] + 3 + r_i % 3, cols), jc[r_i])
        for j in range(3):
            ac[own[j], own[3 + j]] = 1.0
        for r_i in range(4):
            np.add.at(ac, (own[3 + r_i], cols), jc[6 + r_i])
    return at, ac


def _dense_w(blocks, jl, g, gc, k, n, m):
    """W = I - g A_tether - gc A_climber of the same approximate A, dense."""
    at, ac = _dense_a(blocks, jl, k, n, m)
    return np.eye(at.shape[0]) - g * at - gc * ac


def _climb_case(n, latitude=30.0, climbers=None):
    params = tj.TetherParams(n_segments=n)
    eq = tj.solve_equilibrium(params, latitude)
    climbers = stack_climbers(paper_climber(eq, params) if climbers is None else climbers)
    coupling = Coupling()
    y0 = initial_climb_state(params, eq, climbers, coupling)
    return climbers, climb_args(params, eq, climbers, coupling), ClimbParts.of(y0), y0


def _two_climbers():
    from tether_jax.physics.climber import Climber
    from tether_jax.physics.control import SpeedProfile

    up = Climber(SpeedProfile(distance=3.0e6, cruise_speed=50.0), mass=1000.0, start_distance=100.0)
    down = Climber(SpeedProfile(distance=2.0e6, cruise_speed=40.0), mass=800.0, start_distance=2.45e7, direction=-1.0)
    return [up, down]


def _check_w_solve(ks, climbers=None, seed=1, shift_z=False):
    """The structured W solve against a dense solve of the same W, at a perturbed state (n = 12):
    ``ks`` one contact spring (an int, one climber: the scalar path) or one per climber."""
    _, args, parts, y0 = _climb_case(12, climbers=climbers)
    yt, z = parts.split(y0)
    rng = np.random.default_rng(seed)
    yt = yt + jnp.asarray(rng.normal(size=yt.shape)) * jnp.array([10.0, 10.0, 10.0, 0.01, 0.01, 0.01])
    if shift_z:
        z = z + jnp.asarray(rng.normal(size=z.shape))
    g, gc = GAMMA * 100.0, GAMMA * 20.0
    tw = tether_w(args, yt, 0.0, g)
    kk = jnp.asarray(ks)
    jl = (local_jacobian if np.ndim(ks) == 0 else local_jacobians)(args, 0.0, yt, z, kk)
    border = step_border(tw, g, jl, kk, gc)
    n, m = yt.shape[0], parts.m
    rt, rz = rng.normal(size=(n, 6)), rng.normal(size=m)
    xt, xz = w_solve(tw, g, border, kk, (jnp.asarray(rt), jnp.asarray(rz)))
    dense = _dense_w(tether_blocks(args, yt, 0.0), jl, g, gc, ks if np.ndim(ks) == 0 else list(ks), n, m)
    want = np.linalg.solve(dense, np.concatenate([rt.ravel(), rz]))
    got = np.concatenate([np.asarray(xt).ravel(), np.asarray(xz)])
    np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-10 * np.max(np.abs(want)))


@pytest.mark.parametrize("k", [0, 1, 4, 11])
def test_structured_w_solve_matches_the_dense_matrix(k):
    _check_w_solve(k)


@pytest.mark.parametrize("ks", [(4, 5), (0, 11), (6, 6)])
def test_structured_w_solve_for_two_climbers_matches_the_dense_matrix(ks):
    """Two climbers: each its own border (its contact nodes' rows, its border nodes' and its own
    columns), coupled through the tether's solve; neighbours and a shared spring share rows."""
    _check_w_solve(ks, climbers=_two_climbers(), seed=2, shift_z=True)


def _put_on_spring(args, yt, z, c, n_c, k):
    """z with climber c (of n_c) a third of the way up spring k, off its chord, moving with it."""
    ref = args.reference.positions
    lo = ref[k - 1] + yt[k - 1, :3] if k > 0 else args.system.anchor
    r_e = lo + (ref[k] + yt[k, :3] - lo) / 3.0 + jnp.array([3.0, -2.0, 1.0])
    v_e = (yt[k - 1, 3:] if k > 0 else 0.0) * 2.0 / 3.0 + yt[k, 3:] / 3.0 + 0.5
    return z.at[3 * c : 3 * c + 3].set(r_e).at[3 * n_c + 3 * c : 3 * n_c + 3 * c + 3].set(v_e).at[6 * n_c + c].set(40.0)


@pytest.mark.parametrize("case", ["moving", "parked", "two"])
def test_structured_a_is_the_jacobian_of_the_climb_field(case):
    """The tether blocks plus the climbers' local Jacobians are the whole field's Jacobian (jacfwd of
    the ravelled field, dense, at n = 12) on the tether's and the climbers' rows and columns: one
    climber climbing (its PI drive), parked (the friction hold, which reads the contact nodes' free
    forces and so their outer neighbours), and two, one climbing and one parked, on neighbouring
    springs and far apart. The books' rows and columns are left out of A."""
    climbers, args, parts, y0 = _climb_case(12, climbers=_two_climbers() if case == "two" else None)
    n_c = int(np.size(climbers.mass))
    profile = jax.tree_util.tree_map(lambda x: x[0], climbers).profile
    t0, t1 = float(profile.start_time), float(profile.end_time)
    t = t1 + 100.0 if case == "parked" else (t0 + 0.5 * (t1 - t0) if case == "moving" else 55_000.0)
    if case == "two":  # the first climbs at 55,000 s, the second has arrived and is parked
        ends = np.asarray(climbers.profile.end_time)
        assert ends[0] > t > ends[1]
    yt, z = parts.split(y0)
    rng = np.random.default_rng(3)
    yt = yt + jnp.asarray(rng.normal(size=yt.shape)) * jnp.array([10.0, 10.0, 10.0, 0.01, 0.01, 0.01])
    n, m = yt.shape[0], parts.m
    placements = [(0,), (5,), (n - 1,)] if n_c == 1 else [(4, 5), (0, n - 1), (7, 7)]
    for ks in placements:
        zk = z
        for c, k in enumerate(ks):
            zk = _put_on_spring(args, yt, zk, c, n_c, k)
        field = lambda u: jnp.concatenate(  # noqa: E731
            [a.ravel() for a in jax.tree_util.tree_leaves(parts.split(climb_field(t, parts.join(
                u[: 6 * n].reshape(n, 6), u[6 * n :]), args, axis=-1)[0]))]
        )
        dense = np.asarray(jax.jacfwd(field)(jnp.concatenate([yt.ravel(), zk])))
        jl = local_jacobians(args, t, yt, zk, jnp.asarray(ks))
        at, ac = _dense_a(tether_blocks(args, yt, t), jl, list(ks), n, m)
        keep = slice(0, 6 * n + NC * n_c)
        want, got = dense[keep, keep], (at + ac)[keep, keep]
        scale = np.maximum(np.max(np.abs(want), axis=1, keepdims=True), 1e-300)
        np.testing.assert_allclose(got / scale, want / scale, rtol=0, atol=1e-9, err_msg=f"springs {ks}")


def test_rosw_refuses_what_it_does_not_carry():
    params = tj.TetherParams(n_segments=10)
    eq = tj.solve_equilibrium(params, 0.0)
    one = paper_climber(eq, params)
    with pytest.raises(ValueError, match="native = True"):
        tj.climb(params, eq, one, solve=tj.SolveOptions(solver="ros2w", native=True))
    with pytest.raises(ValueError, match="max_dt"):
        tj.SolveOptions(solver="dopri8", max_dt=50.0)
    with pytest.raises(ValueError, match="max_dt"):
        tj.SolveOptions(solver="ros2w", max_dt=-1.0)
    with pytest.raises(ValueError, match="simulate"):
        tj.simulate(params, eq, 100.0, solve=tj.SolveOptions(solver="ros2w"))


# --- the climbs: against Dopri8, and the traced engine against tj.climb's ----------------------------


@pytest.fixture(scope="module")
def small_climb():
    """n = 40 at 30 deg, 50 m/s, 3,000 km (one node crossing), parked 6 h: Dopri8 (the reference)
    and ros2w at 50 s."""
    from tether_jax.physics.climber import Climber
    from tether_jax.physics.control import SpeedProfile

    params = tj.TetherParams(n_segments=40)
    eq = tj.solve_equilibrium(params, 30.0)
    profile = SpeedProfile(distance=3.0e6, cruise_speed=50.0, accel_distance=25e3)
    climber = Climber(profile, mass=1000.0, start_distance=100.0)
    kw = dict(residual_time=6 * 3600.0)
    ref = tj.climb(params, eq, climber, **kw)
    ros = tj.climb(params, eq, climber, solve=tj.SolveOptions(solver="ros2w", max_dt=50.0), **kw)
    return params, eq, climber, ref, ros


def test_rosw_climb_matches_dopri8(small_climb):
    """Every number of the summary within 1e-3 of Dopri8's, and the energy books closed as well as
    the reference's (ROS2's damping of the unresolved waves is in that balance: issue 20 bounds it
    by 1e-3 of the drive's work)."""
    *_, ref, ros = small_climb
    a, b = ref.summary(), ros.summary()
    for key in (
        "max_lateral_deflection_km",
        "max_vertical_deflection_km",
        "residual_lateral_amplitude_km",
        "residual_vertical_amplitude_km",
    ):
        assert abs(b[key] - a[key]) <= 1e-3 * abs(a[key]), (key, a[key], b[key])
    drive = float(np.max(np.abs(np.sum(np.asarray(ros.track["drive_work"]), axis=-1))))
    bal_ros = float(np.max(np.abs(ros.energy_balance)))
    bal_ref = float(np.max(np.abs(ref.energy_balance)))
    assert abs(bal_ros - bal_ref) < 1e-3 * drive, (bal_ros, bal_ref, drive)
    assert ros.stats["solver"] == "ros2w" and ros.stats["rejected_steps"] == 0
    assert ros.stats["node_crossings"] >= 1  # the case crosses a node: the window and border are tested


def test_rosw_two_climbers_match_dopri8():
    """Two climbers on ros2w (one up from the anchor, one down from 24,500 km, each crossing a node,
    both parked at the end) against Dopri8 at n = 20: every deflection and residual number of the
    summary within 1e-3, each climber's final distance within 1e-5 of its travel, and the energy
    books closed as well as the reference's. (The distance is not closer: a node crossing excites
    the PI loop's own 89 s oscillation, 0.7 m/s at 30 deg, which the W steps damp, so the parked
    position, where the friction takes hold, differs by its integral: 14 m of 3,000 km for the one
    climber alone, at max_dt 50 s, 25 s and 12.5 s alike (14, 15, 26 m); Dopri8 at 1e-10 moves it
    3 cm.)"""
    params = tj.TetherParams(n_segments=20)
    eq = tj.solve_equilibrium(params, 30.0)
    kw = dict(residual_time=4 * 3600.0, run=tj.RunOptions(progress=False))
    ref = tj.climb(params, eq, _two_climbers(), solve=tj.SolveOptions(solver="dopri8"), **kw)
    ros = tj.climb(params, eq, _two_climbers(), solve=tj.SolveOptions(solver="ros2w", max_dt=50.0), **kw)
    a, b = ref.summary(), ros.summary()
    for key in (
        "max_lateral_deflection_km",
        "max_vertical_deflection_km",
        "residual_lateral_amplitude_km",
        "residual_vertical_amplitude_km",
    ):
        assert abs(b[key] - a[key]) <= 1e-3 * abs(a[key]), (key, a[key], b[key])
    da, db = np.asarray(ref.track["distance"])[-1], np.asarray(ros.track["distance"])[-1]
    travel = np.array([3.0e6, 2.0e6])
    assert da.shape == (2,) and np.all(np.abs(db - da) < 1e-5 * travel), (da, db)
    drive = float(np.max(np.abs(np.sum(np.asarray(ros.track["drive_work"]), axis=-1))))
    bal_ros, bal_ref = float(np.max(np.abs(ros.energy_balance))), float(np.max(np.abs(ref.energy_balance)))
    assert abs(bal_ros - bal_ref) < 1e-3 * drive, (bal_ros, bal_ref, drive)
    assert ros.stats["solver"] == "ros2w" and ros.stats["node_crossings"] >= 2


def test_rosw_ramp_at_the_equator_without_reaction_with_tides():
    """The acceleration ramp (1000 s) at 0 deg, the drive's reaction off and the tides on, at n = 20:
    the ramp drives the PI loop's own 89 s oscillation, so ROS2's books are off by what it does not
    resolve; with 2.5 s ramp steps they close to 2e-3 of the drive's work so far (at 20 s ramp steps:
    4e-2, and the energy check stopped the climb), and the climber's distance and speed follow
    Dopri8's (pure JAX: the native kernel carries no tides)."""
    params = tj.TetherParams(n_segments=20, tides=tj.Tides.at("2026-01-01"))
    eq = tj.solve_equilibrium(params, 0.0)
    climber = paper_climber(eq, params)
    kw = dict(t1=1500.0, coupling=Coupling(reaction=False), save=tj.SaveOptions(chunk_duration=1500.0),
              run=tj.RunOptions(progress=False))  # fmt: skip
    ref = tj.climb(params, eq, climber, solve=tj.SolveOptions(solver="dopri8"), **kw)
    ros = tj.climb(params, eq, climber, solve=tj.SolveOptions(solver="ros2w"), **kw)
    drive = float(np.sum(np.asarray(ros.track["drive_work"])[-1]))
    assert abs(float(ros.energy_balance[-1])) < 2e-3 * drive, (float(ros.energy_balance[-1]), drive)
    assert abs(float(ref.energy_balance[-1])) < 1e-6 * drive  # the straight tether: no kink energy
    for key in ("distance", "relative_speed"):
        a, b = np.asarray(ref.track[key])[-1, 0], np.asarray(ros.track[key])[-1, 0]
        assert abs(b - a) <= 1e-4 * abs(a), (key, a, b)
    assert ros.stats["solver"] == "ros2w" and ref.stats["solver"] == "dopri8"


def test_traced_rosw_is_the_same_engine_and_differentiates(small_climb):
    """climb_outputs(ClimbProblem(solver='ros2w')) against tj.climb on the same engine, and its
    derivative with respect to the climber's mass against a central difference.

    One compiled climb_jvp serves all three evaluations: its primal is climb_outputs (jvp's own
    primal), so the central difference of the values uses no second compilation (climb_outputs
    itself is not jitted: each eager call traced the whole climb again)."""
    import equinox as eqx

    from tether_jax.simulation.objective import ClimbProblem, climb_jvp

    params, eq, climber, _, ros = small_climb
    problem = ClimbProblem(
        latitude_deg=30.0, residual_time=6 * 3600.0, to_geo=False, solver="ros2w", max_dt=50.0, saves=181
    )
    zp = jax.tree_util.tree_map(jnp.zeros_like, params)
    dc = eqx.tree_at(lambda d: d.mass, jax.tree_util.tree_map(jnp.zeros_like, climber), jnp.asarray(1.0))
    out, tangents = climb_jvp(params, climber, problem, zp, dc)
    s = ros.summary()
    assert bool(out.successful)
    # the two orchestrations' grids differ only by tj.climb's chunk ends
    assert abs(float(out.residual_amplitude_lateral) / 1e3 - s["residual_lateral_amplitude_km"]) < 2e-3 * s[
        "residual_lateral_amplitude_km"
    ]
    assert abs(float(out.residual_amplitude_vertical) / 1e3 - s["residual_vertical_amplitude_km"]) < 2e-3 * s[
        "residual_vertical_amplitude_km"
    ]
    h = 1.0

    def rms(m):
        moved = eqx.tree_at(lambda c: c.mass, climber, jnp.asarray(m))
        return float(climb_jvp(params, moved, problem, zp, dc)[0].residual_rms)

    fd = (rms(float(climber.mass) + h) - rms(float(climber.mass) - h)) / (2 * h)
    # W is a constant of the derivative (ROS2 on the sensitivity equations): it matches the discrete
    # map's central difference to the method's own accuracy, not to round-off
    assert abs(float(tangents["residual_rms"]) - fd) < 2e-3 * abs(fd), (float(tangents["residual_rms"]), fd)


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--solver", "ros2w", "--max-dt", "-5"], "--max-dt = -5.0"),
        (["--solver", "ros2w", "--max-dt", "nan"], "--max-dt = nan"),
        (["--max-dt", "50"], "--max-dt = 50 is invalid with --solver auto: it is ros2w's step (add --solver ros2w)"),
        (["--solver", "dopri8", "--max-dt", "50"], "--max-dt = 50 is invalid with --solver dopri8"),
    ],
)
def test_cli_refuses_bad_max_dt_before_anything_runs(capsys, tmp_path, extra, needle):
    from tether_jax.cli import main

    out = tmp_path / "out"
    rc = main(["climb", "--latitude", "0", "--segments", "10", *extra, "--out", str(out), "--no-compile-cache"])
    _, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and needle in lines[0], err
    assert not out.exists()
