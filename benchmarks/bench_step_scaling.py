"""Cost of one Dopri8 step against the number of segments n (where the time goes).

For n from 400 to 1200 (free tether at 20 deg, 1 km counterweight offset,
rtol 1e-8, atol 1e-6 m, a short span): time per step of

* tether_jax's simulate with its default solver (Dopri8 with unrolled stages),
* the same call with diffrax's own ``diffrax.Dopri8`` class (stages in a loop),
* SciPy ``solve_ivp(method="DOP853")`` on the NumPy right-hand side of
  ``bench_simulate`` (the same equations and tolerances),

all in this process, back to back, best of three. The per node-step column
shows where the working set leaves the cache.

Run: ``python3 benchmarks/run.py step_scaling``.
"""

from __future__ import annotations

import importlib.util
import os
import pathlib
import time

import numpy as np

SIZES = tuple(int(s) for s in os.environ.get("BENCH_SCALING_SIZES", "400,600,800,900,1000,1200").split(","))
SPAN = float(os.environ.get("BENCH_SCALING_SPAN", "300"))
REPEATS = 3


def _bench_simulate():
    path = pathlib.Path(__file__).with_name("bench_simulate.py")
    spec = importlib.util.spec_from_file_location("bench_simulate_for_scaling", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.scipy_problem, mod.OFFSET, mod.RTOL, mod.ATOL, mod.LATITUDE


def run_size(n: int) -> dict:
    import diffrax
    from scipy.integrate import solve_ivp

    import tether_jax as tj
    from tether_jax import simulate
    from tether_jax.integrate import methods as sim
    from tether_jax.physics.dynamics import make_reference

    scipy_problem, offset, rtol, atol, latitude = _bench_simulate()
    p = tj.TetherParams(n_segments=n)
    eq = tj.solve_equilibrium(p, latitude)
    kw = dict(
        counterweight_offset=offset,
        save=tj.SaveOptions(chunk_duration=SPAN, saves_per_chunk=2),
        solve=tj.SolveOptions(rtol=rtol, atol=atol, native=False),  # this benchmark times the pure-JAX step
        run=tj.RunOptions(progress=False),
    )

    def per_step(solver_cls) -> float:
        original = sim.SOLVERS["dopri8"]
        sim.SOLVERS["dopri8"] = solver_cls
        try:
            simulate(p, eq, SPAN, **kw)  # compile
            best = np.inf
            for _ in range(REPEATS):
                out = simulate(p, eq, SPAN, **kw)
                best = min(best, out.stats["solve_time_s"] / out.stats["steps"])
            return best
        finally:
            sim.SOLVERS["dopri8"] = original

    ours = per_step(sim.SOLVERS["dopri8"])
    looped = per_step(diffrax.Dopri8)

    system = eq.system(p)
    rhs, y0, atol_vec = scipy_problem(system, make_reference(system, eq.positions), n)
    best = np.inf
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        s = solve_ivp(rhs, (0.0, SPAN), y0, method="DOP853", rtol=rtol, atol=atol_vec)
        elapsed = time.perf_counter() - t0
        assert s.success, s.message
        # DOP853 makes 12 evaluations per step (11 stages + the new point's).
        best = min(best, elapsed / (s.nfev / 12))
    row = dict(n=n, ours=ours, looped=looped, scipy=best)
    print(f"n={n}: {row}", flush=True)
    return row


def main() -> str:
    rows = [run_size(n) for n in SIZES]
    lines = [
        "## Cost of a Dopri8 step against n (`benchmarks/bench_step_scaling.py`)",
        "",
        f"Free tether at 20 deg, 1 km counterweight offset, rtol 1e-8, atol 1e-6 m, {SPAN:g} s spans, "
        f"best of {REPEATS}, back to back in one process. 'unrolled' is simulate's default "
        "(tether_jax.integrate.solvers.UnrolledDopri8), 'diffrax loop' the same call with diffrax.Dopri8; "
        "SciPy: solve_ivp DOP853 on the NumPy right-hand side of bench_simulate, time / (nfev / 12). "
        "Working set: the state and the 14 stage vectors of one step.",
        "",
        "| n | unrolled (us/step) | per node-step (ns) | diffrax loop (us/step) | SciPy DOP853 (us/step) "
        "| SciPy / unrolled | working set (kB) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        big = r["n"] + 1
        lines.append(
            f"| {r['n']} | {r['ours'] * 1e6:.0f} | {r['ours'] * 1e9 / big:.0f} | {r['looped'] * 1e6:.0f} "
            f"| {r['scipy'] * 1e6:.0f} | **{r['scipy'] / r['ours']:.1f}x** | {15 * 6 * big * 8 / 1024:.0f} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
