"""Checks of the engine study's linear algebra (independent criterion: the dense solve / jax.jacfwd).

Run: PYTHONPATH=$PWD python3 -m pytest -q benchmarks/engine_study/test_engine_study.py
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj  # noqa: F401  (enables float64)

from . import blocktri as bt


def _random_system(n, b, m, seed=0):
    rng = np.random.default_rng(seed)
    lo, up = rng.normal(size=(n - 1, b, b)), rng.normal(size=(n - 1, b, b))
    di = rng.normal(size=(n, b, b)) + 8 * np.eye(b)
    dense = np.zeros((n * b, n * b))
    for i in range(n):
        dense[i * b : (i + 1) * b, i * b : (i + 1) * b] = di[i]
    for i in range(n - 1):
        dense[(i + 1) * b : (i + 2) * b, i * b : (i + 1) * b] = lo[i]
        dense[i * b : (i + 1) * b, (i + 1) * b : (i + 2) * b] = up[i]
    bc, cr, dz = (
        rng.normal(size=(n, b, m)),
        rng.normal(size=(m, n, b)),
        rng.normal(size=(m, m)) + 20 * np.eye(m),
    )
    return lo, di, up, dense, bc, cr, dz, rng


@pytest.mark.parametrize("n,b", [(2, 3), (7, 3), (33, 6), (64, 3)])
def test_block_solvers_match_dense(n, b):
    lo, di, up, dense, bc, cr, dz, rng = _random_system(n, b, 5)
    r = rng.normal(size=(n, b))
    x = np.linalg.solve(dense, r.ravel()).reshape(n, b)
    j = [jnp.asarray(a) for a in (lo, di, up)]
    np.testing.assert_allclose(
        bt.thomas_solve(bt.thomas_factor(*j), jnp.asarray(r)), x, rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(bt.cr_solve(*j, jnp.asarray(r)), x, rtol=1e-12, atol=1e-12)
    full = np.block([[dense, bc.reshape(n * b, -1)], [cr.reshape(-1, n * b), dz]])
    rz = rng.normal(size=dz.shape[0])
    sol = np.linalg.solve(full, np.concatenate([r.ravel(), rz]))
    f = bt.bordered_factor(*j, jnp.asarray(bc), jnp.asarray(cr), jnp.asarray(dz))
    xt, xz = bt.bordered_solve(f, jnp.asarray(r), jnp.asarray(rz))
    np.testing.assert_allclose(np.concatenate([np.ravel(xt), xz]), sol, rtol=1e-11, atol=1e-12)


@pytest.mark.parametrize("parked", [False, True])
def test_structured_newton_solve_matches_dense_jacobian(parked):
    """The bordered block-tridiagonal Newton solve equals the dense solve of I - h gamma jax.jacfwd(f)."""
    from . import _internals as I
    from . import engine as E

    p = tj.TetherParams(n_segments=12)
    eq = tj.solve_equilibrium(p, 30.0)
    prof = tj.SpeedProfile(distance=2.0e5, cruise_speed=50.0, accel_distance=25e3, decel_time=1000.0)
    cl = tj.Climber(profile=prof, start_distance=3.0e7)
    t_end = float(prof.end_time) + 600.0 if parked else 2000.0
    y = tj.climb(
        p, eq, cl, t1=t_end, solve=tj.SolveOptions(native=False), run=tj.RunOptions(progress=False)
    ).final_state
    args = I.climb_args(p, eq, I.stack_climbers(cl), I.Coupling())
    parts = E.Parts(y)
    field0, terms = E.make_field(parts, args)
    yt, z = parts.split(y)
    k = terms(t_end, yt, z)["contact"]
    assert int(k[0]) >= 2  # mid-tether: the two-apart blocks exist

    def field(t, a, b):
        return field0(t, a, b, k)

    hg = 100.0 * E.G2
    dense = np.asarray(E.dense_newton_matrix(field, t_end, yt, z, hg))
    r = np.random.default_rng(1).normal(size=dense.shape[0])
    ref = np.linalg.solve(dense, r)
    n = parts.n
    fac = E.newton_factor(E.jacobian(field, t_end, yt, z, E._seeds(n), k), hg)
    xt, xz = E.solve(fac, jnp.asarray(r[: 6 * n].reshape(n, 6)), jnp.asarray(r[6 * n :]))
    x = np.concatenate([np.ravel(xt), np.asarray(xz)])
    assert np.max(np.abs(x - ref)) <= 1e-10 * np.max(np.abs(ref))


# --- the Rosenbrock-W step (rosw.py) -----------------------------------------------------------------


def test_ros2_is_order_2_and_l_stable_on_the_scalar_linear_ode():
    """With the exact W, ROS2's stability function R(z) matches e^z to O(z^3) and R(-inf) = 0."""
    from . import rosw as R

    def r_of(z):
        return float(R.ros2_step(lambda t, y: z * y, lambda r: r / (1.0 - R.GAMMA * z), 0.0, 1.0, 1.0))

    errs = [abs(r_of(z) - np.exp(z)) for z in (-0.01, -0.005, -0.0025)]
    ratios = [errs[i] / errs[i + 1] for i in range(2)]
    assert all(7.0 < q < 9.0 for q in ratios), ratios  # local error ~ z^3: order 2
    assert abs(r_of(-1e8)) < 1e-7  # L-stable
    assert abs(r_of(-1e3)) < 1e-2


def test_ros2_keeps_order_2_with_an_inexact_w():
    """A W-method: order 2 on a nonlinear ODE with W built from a wrong, frozen matrix (0.5 J(y0) + skew)."""
    from . import rosw as R

    def f(t, y):  # a stiff-ish nonlinear oscillator with forcing
        return jnp.array([y[1], -4.0 * y[0] - 0.5 * y[0] ** 3 - 3.0 * y[1] + jnp.cos(t)])

    y0 = jnp.array([1.0, 0.0])
    a = 0.5 * jax.jacfwd(lambda y: f(0.0, y))(y0) + jnp.array([[0.0, 0.3], [-0.3, 0.0]])

    def integrate(n):
        h = 2.0 / n
        w_inv = jnp.linalg.inv(jnp.eye(2) - R.GAMMA * h * a)
        y = y0
        for i in range(n):
            y = R.ros2_step(f, lambda r, w=w_inv: w @ r, i * h, h, y)
        return y

    fine = integrate(2048)
    errs = [float(jnp.max(jnp.abs(integrate(n) - fine))) for n in (32, 64, 128)]
    ratios = [errs[i] / errs[i + 1] for i in range(2)]
    assert all(3.3 < q < 4.8 for q in ratios), (errs, ratios)


def _rosw_setup(n=10):
    from . import _internals as I
    from . import engine as E

    p = tj.TetherParams(n_segments=n)
    eq = tj.solve_equilibrium(p, 30.0)
    prof = tj.SpeedProfile(distance=2.0e5, cruise_speed=50.0, accel_distance=25e3, decel_time=1000.0)
    cl = tj.Climber(profile=prof, start_distance=3.0e7)
    y = tj.climb(
        p, eq, cl, t1=2000.0, run=tj.RunOptions(progress=False), solve=tj.SolveOptions(native=False)
    ).final_state
    args = I.climb_args(p, eq, I.stack_climbers(cl), I.Coupling())
    parts = E.Parts(y)
    field, terms = E.make_field(parts, args)
    yt, z = parts.split(y)
    k = terms(2000.0, yt, z)["contact"][0]
    return args, parts, field, yt, z, k


def test_rosw_structured_w_solve_matches_dense():
    """The reduced 3x3 Thomas solve + 13-unknown border equals the dense solve of the same W; with the
    tether blocks at the current state, that W equals I - g jax.jacfwd(field) except the quadrature rows."""
    from . import engine as E
    from . import rosw as R

    args, parts, field, yt, z, k = _rosw_setup()
    n, m, t = parts.n, parts.m, 2000.0
    assert int(k) >= 2
    g = R.GAMMA * 100.0
    blocks = R.tether_blocks(args.system, args.reference, yt, t, R._seeds3(n))
    tf, kx = R.reduced_factor(blocks, g)
    jl = R.local_jacobian(args, t, yt, z, k)
    ka = int(k) - 1
    border = R.step_border(tf, g, jl, ka, k, n)
    rng = np.random.default_rng(0)
    rt, rz = rng.normal(size=(n, 6)), rng.normal(size=m)
    xt, xz = R.w_solve(tf, kx, g, border, ka, k, jnp.asarray(rt), jnp.asarray(rz))
    x = np.concatenate([np.ravel(xt), np.asarray(xz)])
    rhs = np.concatenate([rt.ravel(), rz])
    dense = R.dense_w([np.asarray(b) for b in blocks], jl, g, ka, int(k), n, m)
    ref = np.linalg.solve(dense, rhs)
    assert np.max(np.abs(x - ref)) <= 1e-12 * np.max(np.abs(ref))
    exact = np.asarray(E.dense_newton_matrix(lambda tt, a, b: field(tt, a, b, k[None]), t, yt, z, g))
    ex = np.linalg.solve(exact, rhs)
    sel = slice(0, 6 * n + R.NC)  # the quadratures (drive and damping work) are left out of W by design
    assert np.max(np.abs(x[sel] - ex[sel])) <= 1e-10 * np.max(np.abs(ex[sel]))


def test_rosw_short_climb_matches_dopri8():
    """A 200 km climb + 1 h parked at n = 10, dt = 10 s (the n = 10 tether's node-scale waves, periods ~1000 s, are resolved, not stiff): the counterweight's track and the max lateral
    deflection agree with tj.climb (Dopri8) to 1e-3 of their size."""
    from . import rosw as R

    p = tj.TetherParams(n_segments=10)
    eq = tj.solve_equilibrium(p, 30.0)
    prof = tj.SpeedProfile(distance=2.0e5, cruise_speed=50.0, accel_distance=25e3, decel_time=1000.0)
    cl = tj.Climber(profile=prof, start_distance=3.0e7)
    c = tj.climb(
        p,
        eq,
        cl,
        residual_time=3600.0,
        run=tj.RunOptions(progress=False),
        solve=tj.SolveOptions(native=False),
    )
    res = R.run(p, eq, cl, 3600.0, 10.0, save_ts=np.asarray(c.ts), chunk_steps=64)
    assert res["failed_at"] is None
    cw_ref = np.asarray(c.track["counterweight_displacement"])
    assert res["cw"].shape == cw_ref.shape
    scale = np.max(np.abs(cw_ref))
    assert np.max(np.abs(res["cw"] - cw_ref)) < 1e-3 * scale
    ml = np.max(np.asarray(c.track["max_lateral"]))
    assert abs(np.max(res["max_lateral"]) - ml) < 1e-3 * ml


# --- the order-3 Rosenbrock-W step (ros3w.py, ROS34PW2) ---------------------------------------------


def _ros3_r(z):
    from . import ros3w as R

    y1, e = R.ros3_step(lambda t, y: z * y, lambda r: r / (1.0 - R.GAMMA * z), 0.0, 1.0, 1.0)
    return float(y1), float(y1 - e)


def test_ros3_tableau_is_order_3_embedded_2_and_l_stable_on_the_scalar_linear_ode():
    """Exact W: R(z) - e^z = O(z^4) (local error ratio 16 on halving z), the embedded R_hat(z) - e^z = O(z^3)
    (ratio 8), R(-inf) = 0; the tableau's own identities: stiffly accurate (b = last row of alpha + Gamma)."""
    from . import ros3w as R

    for zs in ((-0.02, -0.01, -0.005), (0.02, 0.01, 0.005)):
        e = [abs(_ros3_r(z)[0] - np.exp(z)) for z in zs]
        eh = [abs(_ros3_r(z)[1] - np.exp(z)) for z in zs]
        assert all(14.0 < e[i] / e[i + 1] < 18.0 for i in range(2)), e
        assert all(7.0 < eh[i] / eh[i + 1] < 9.0 for i in range(2)), eh
    assert abs(_ros3_r(-1e8)[0]) < 1e-6
    np.testing.assert_allclose(R._B, (R._ALPHA + R._GAMMA_M)[-1], rtol=0, atol=1e-16)
    np.testing.assert_allclose(R.M, R.A[-1] + np.eye(4)[-1], atol=1e-13)  # y1 = Y_4 + u_4 (stiffly accurate)


def test_ros3_keeps_order_3_and_embedded_order_2_with_an_inexact_w():
    """A W-method: global order 3 (ratio ~8) and the embedded solution order 2 (ratio ~4) on a forced
    nonlinear oscillator with W from a wrong, frozen matrix (0.5 J(y0) + skew), as the ROS2 test."""
    from . import ros3w as R

    def f(t, y):
        return jnp.array([y[1], -4.0 * y[0] - 0.5 * y[0] ** 3 - 3.0 * y[1] + jnp.cos(t)])

    y0 = jnp.array([1.0, 0.0])
    a = 0.5 * jax.jacfwd(lambda y: f(0.0, y))(y0) + jnp.array([[0.0, 0.3], [-0.3, 0.0]])

    def integrate(n, embedded=False):
        h = 2.0 / n
        w_inv = jnp.linalg.inv(jnp.eye(2) - R.GAMMA * h * a)
        y = y0
        for i in range(n):
            y1, e = R.ros3_step(f, lambda r, w=w_inv: w @ r, i * h, h, y)
            y = y1 - e if embedded else y1
        return y

    fine = integrate(1024)
    for emb, lo, hi in ((False, 7.0, 9.5), (True, 3.5, 4.6)):
        errs = [float(jnp.max(jnp.abs(integrate(n, emb) - fine))) for n in (16, 32, 64)]
        assert all(lo < errs[i] / errs[i + 1] < hi for i in range(2)), (emb, errs)
