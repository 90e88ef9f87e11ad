"""Time the block-tridiagonal solves against jnp.linalg.solve (dense) at n nodes, b x b blocks.

Usage: python3 -m benchmarks.engine_study.bench_solve N B
"""

from __future__ import annotations

import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from . import blocktri as bt

jax.config.update("jax_enable_x64", True)


def timeit(fn, *a, reps=5):
    jax.block_until_ready(fn(*a))
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*a))
        best = min(best, time.perf_counter() - t0)
    return best


def main(n, b):
    rng = np.random.default_rng(0)
    lo = jnp.asarray(rng.normal(size=(n - 1, b, b)))
    up = jnp.asarray(rng.normal(size=(n - 1, b, b)))
    di = jnp.asarray(rng.normal(size=(n, b, b)) + 8 * np.eye(b))
    r = jnp.asarray(rng.normal(size=(n, b)))
    dense = np.zeros((n * b, n * b))
    for i in range(n):
        dense[i * b : (i + 1) * b, i * b : (i + 1) * b] = di[i]
    for i in range(n - 1):
        dense[(i + 1) * b : (i + 2) * b, i * b : (i + 1) * b] = lo[i]
        dense[i * b : (i + 1) * b, (i + 1) * b : (i + 2) * b] = up[i]
    dense = jnp.asarray(dense)
    x_ref = np.linalg.solve(np.asarray(dense), np.asarray(r).ravel()).reshape(n, b)
    fac = jax.jit(bt.thomas_factor)
    sol = jax.jit(bt.thomas_solve)
    both = jax.jit(lambda lo, di, up, r: bt.thomas_solve(bt.thomas_factor(lo, di, up), r))
    cr = jax.jit(bt.cr_solve)
    dsolve = jax.jit(lambda a, r: jnp.linalg.solve(a, r.ravel()))
    f = fac(lo, di, up)
    out = dict(
        n=n,
        b=b,
        thomas_factor_ms=1e3 * timeit(fac, lo, di, up),
        thomas_solve_ms=1e3 * timeit(sol, f, r),
        thomas_factor_and_solve_ms=1e3 * timeit(both, lo, di, up, r),
        cyclic_reduction_ms=1e3 * timeit(cr, lo, di, up, r),
        dense_solve_ms=1e3 * timeit(dsolve, dense, r, reps=2),
        thomas_error=float(np.max(np.abs(np.asarray(sol(f, r)) - x_ref))),
        cr_error=float(np.max(np.abs(np.asarray(cr(lo, di, up, r)) - x_ref))),
    )
    print(json.dumps(out))


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
