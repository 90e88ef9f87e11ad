"""Checks of the engine study's linear algebra (independent criterion: the dense solve / jax.jacfwd).

Run: PYTHONPATH=$PWD python3 -m pytest -q benchmarks/engine_study/test_engine_study.py
"""

from __future__ import annotations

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
