"""Per-call cost of the pieces of one implicit step at n nodes (the short case's initial state).

Usage: python3 -m benchmarks.engine_study.profile_step N
"""

from __future__ import annotations

import json
import sys

import jax

from . import _internals as I
from . import blocktri as bt
from . import engine as E
from .bench_solve import timeit as best_time
from .cases import setup


def timeit(fn, *a, reps=5):
    """Best of ``reps`` calls, in ms (bench_solve.timeit's, scaled)."""
    return 1e3 * best_time(fn, *a, reps=reps)


def main(n):
    p, eq, cl, _ = setup(n, "short")
    cl = I.stack_climbers(cl)
    coupling = I.Coupling()
    y0 = I.initial_climb_state(p, eq, cl, coupling)
    args = I.climb_args(p, eq, cl, coupling)
    parts = E.Parts(y0)
    field, terms = E.make_field(parts, args)
    yt, z = parts.split(y0)
    k = terms(1.0, yt, z)["contact"]
    f = jax.jit(lambda t, u, w: field(t, u, w, k))
    seeds = E._seeds(parts.n)
    jac = jax.jit(lambda u, w: E.jacobian(lambda t, a, b: field(t, a, b, k), 1.0, u, w, seeds))
    J = jac(yt, z)
    fac = jax.jit(lambda J: E.newton_factor(J, 30.0))
    F = fac(J)
    sol = jax.jit(bt.bordered_solve)
    out = dict(
        n=n,
        field_ms=timeit(f, 1.0, yt, z),
        jacobian_ms=timeit(jac, yt, z),
        factor_ms=timeit(fac, J),
        solve_ms=timeit(sol, F, yt, z),
    )
    print(json.dumps(out))


if __name__ == "__main__":
    main(int(sys.argv[1]))
