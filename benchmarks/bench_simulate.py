"""Benchmark of the time simulation: one simulated day of the free tether.

For n = 250, 500, 1000 segments at 20 deg latitude, perturbed by a 1 km
eastward displacement of the counterweight:

* tether_jax (Dopri8, the default, PID step control) over one simulated day: steps,
  vector-field evaluations per second, wall time, compile time, Jacobi drift;
* accuracy and speed over a shorter span against a tight-tolerance reference
  (tether_jax Dopri8, rtol 1e-12): tether_jax Tsit5 / Dopri8 and the SciPy
  baseline (``solve_ivp`` RK45 / DOP853 with a vectorised NumPy right-hand
  side of the same displacement-form equations) at the same tolerances;
* the paper's fixed 0.05 s RK4 step, timed over a short span and extrapolated.

Run: ``PYTHONPATH=$PWD python3 benchmarks/run.py simulate``.
"""

from __future__ import annotations

import os
import time

import numpy as np

LATITUDE = 20.0
DAY = 86400.0
OFFSET = 1000.0  # m, counterweight east
RTOL, ATOL = 1e-8, 1e-6
SIZES = tuple(int(s) for s in os.environ.get("BENCH_SIM_SIZES", "250,500,1000").split(","))
SPAN = float(os.environ.get("BENCH_SIM_SPAN", "3600"))  # s, accuracy / SciPy span
RK4_SPAN = float(os.environ.get("BENCH_SIM_RK4_SPAN", "600"))  # s
SAVES = 12
REPEATS = int(os.environ.get("BENCH_SIM_REPEATS", "3"))


def numpy_rhs(system, reference):
    """The displacement-form equations of MODEL.md 3 in vectorised NumPy (the baseline)."""
    dref = np.asarray(reference.differences)
    rref = np.asarray(reference.positions)
    k = np.asarray(system.stiffness)
    rest = np.asarray(system.rest_lengths)
    c = np.asarray(system.damping)
    m = np.asarray(system.masses)[:, None]
    mu, w = float(system.earth.mu), float(system.earth.omega)
    n = len(rest)

    def rhs(t, y):
        dx = y[: 3 * n].reshape(n, 3)
        v = y[3 * n :].reshape(n, 3)
        dd = dx.copy()
        dd[1:] -= dx[:-1]
        d = dref + dd
        vd = v.copy()
        vd[1:] -= v[:-1]
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        u = d / length[:, None]
        mag = np.where(length >= rest, k * (length - rest) + c * np.einsum("ij,ij->i", vd, u), 0.0)
        fs = mag[:, None] * u
        net = -fs
        net[:-1] += fs[1:]
        r = rref + dx
        rn = np.sqrt(np.einsum("ij,ij->i", r, r))
        a = net / m - mu * r / (rn**3)[:, None]
        a[:, 0] += w * w * r[:, 0] + 2 * w * v[:, 1]
        a[:, 1] += w * w * r[:, 1] - 2 * w * v[:, 0]
        return np.concatenate([v.ravel(), a.ravel()])

    return rhs


def scipy_problem(system, reference, n: int):
    """The SciPy baseline's (rhs, y0, atol) for the benchmark's start: counterweight OFFSET m east.

    The same per-component tolerances as ours: ATOL (m) on displacements,
    ATOL * omega_E (m/s) on velocities (simulate's default velocity_atol).
    """
    big = n + 1
    y0 = np.zeros(6 * big)
    y0[3 * n + 1] = OFFSET  # counterweight, +y
    atol = np.r_[np.full(3 * big, ATOL), np.full(3 * big, ATOL * float(system.earth.omega))]
    return numpy_rhs(system, reference), y0, atol


def rhs_costs(system, reference, n: int, repeats: int = 1000) -> tuple[float, float]:
    """Cost of one right-hand side evaluation (us): tether_jax compiled (in a loop), NumPy."""
    import jax
    import jax.numpy as jnp

    from tether_jax.integrate import state as sim
    from tether_jax.physics.dynamics import FreeArgs

    # The vector field exactly as the solver sees it: the flat component-major vector.
    big = n + 1
    zeros = jnp.zeros((big, 3))
    state = sim.SimState(sim.TetherDeviation(zeros.at[n, 1].set(OFFSET), zeros))
    y0, unpack = sim.pack(state)
    field = sim.flat_field(unpack)
    args = FreeArgs(system, reference, reference.component_major())

    # The arrays are arguments, as in the solve (not constants folded into the loop).
    loop = jax.jit(lambda y, a: jax.lax.fori_loop(0, repeats, lambda i, y: y + 1e-9 * field(0.0, y, a), y))
    jax.block_until_ready(loop(y0, args))
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(loop(y0, args))
        best = min(best, time.perf_counter() - t0)
    rhs, y, _ = scipy_problem(system, reference, n)
    best_np = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(200):
            rhs(0.0, y)
        best_np = min(best_np, time.perf_counter() - t0)
    return best / repeats * 1e6, best_np / 200 * 1e6


def _err(disp, ref):
    return float(np.max(np.abs(np.asarray(disp) - np.asarray(ref))) / np.max(np.abs(np.asarray(ref))))


def run_size(n: int) -> dict:
    from scipy.integrate import solve_ivp

    import tether_jax as tj
    from tether_jax import simulate
    from tether_jax.physics.dynamics import make_reference

    p = tj.TetherParams(n_segments=n)
    eq = tj.solve_equilibrium(p, LATITUDE)
    system = eq.system(p)
    reference = make_reference(system, eq.positions)
    out: dict = {"n": n}
    out["rhs_jax_us"], out["rhs_numpy_us"] = rhs_costs(system, reference, n)
    print(f"n={n} rhs: jax {out['rhs_jax_us']:.1f} us, numpy {out['rhs_numpy_us']:.1f} us", flush=True)
    cmp = dict(
        counterweight_offset=OFFSET,
        save=tj.SaveOptions(chunk_duration=SPAN, saves_per_chunk=SAVES, node_stride=1),
    )

    def solve(solver, rtol=RTOL, atol=ATOL, **kw):
        return tj.SolveOptions(solver=solver, rtol=rtol, atol=atol, **kw)

    # One simulated day, chunked by the hour, reduced output.
    day = simulate(p, eq, DAY, counterweight_offset=OFFSET, solve=tj.SolveOptions(rtol=RTOL, atol=ATOL))
    st = day.stats
    out["day"] = dict(
        native=st["native"],
        steps=st["steps"],
        rejected=st["rejected_steps"],
        rhs=st["rhs_evaluations"],
        solve_s=st["solve_time_s"],
        wall_s=st["wall_time_s"],
        compile_s=st["compile_time_s"],
        drift=day.jacobi_drift,
        energy=float(day.energy[0]),
    )
    print(f"n={n} day: {out['day']}", flush=True)

    ref = simulate(p, eq, SPAN, solve=solve("dopri8", 1e-12, 1e-10), **cmp)
    ts = np.asarray(ref.ts)
    ref_disp = np.asarray(ref.displacements)
    rhs, y0, atol_vec = scipy_problem(system, reference, n)
    rows = []
    for solver, scipy_method in (("tsit5", "RK45"), ("dopri8", "DOP853")):
        simulate(p, eq, SPAN, solve=solve(solver), **cmp)  # compiles
        # Best of REPEATS, the two codes alternating: this shared machine's speed
        # drifts by tens of percent over minutes, so single timings are unreliable.
        jax_times, scipy_times = [], []
        for _ in range(REPEATS):
            sim = simulate(p, eq, SPAN, solve=solve(solver), **cmp)
            jax_times.append(sim.stats["solve_time_s"])
            t0 = time.perf_counter()
            sol = solve_ivp(rhs, (0.0, SPAN), y0, method=scipy_method, rtol=RTOL, atol=atol_vec, t_eval=ts)
            scipy_times.append(time.perf_counter() - t0)
            assert sol.success, sol.message
        scipy_s = min(scipy_times)
        scipy_disp = sol.y[: 3 * (n + 1)].T.reshape(len(ts), n + 1, 3)
        row = dict(
            solver=solver,
            native=sim.stats["native"],
            scipy=scipy_method,
            jax_s=min(jax_times),
            jax_steps=sim.stats["steps"],
            jax_rhs=sim.stats["rhs_evaluations"],
            jax_err=_err(sim.displacements, ref_disp),
            scipy_s=scipy_s,
            scipy_rhs=int(sol.nfev),
            scipy_err=_err(scipy_disp, ref_disp),
        )
        rows.append(row)
        print(f"n={n} span {SPAN} s: {rows[-1]}", flush=True)
        if solver == "dopri8" and row["native"]:
            # The pure-JAX solver too, against the same SciPy timing.
            simulate(p, eq, SPAN, solve=solve(solver, native=False), **cmp)
            pure = [simulate(p, eq, SPAN, solve=solve(solver, native=False), **cmp) for _ in range(REPEATS)]
            rows.append(
                dict(
                    row,
                    native=False,
                    jax_s=min(r.stats["solve_time_s"] for r in pure),
                    jax_steps=pure[-1].stats["steps"],
                    jax_rhs=pure[-1].stats["rhs_evaluations"],
                    jax_err=_err(pure[-1].displacements, ref_disp),
                )
            )
            print(f"n={n} span {SPAN} s (pure JAX): {rows[-1]}", flush=True)
    out["cmp"] = rows

    # The paper's scheme: RK4 at 0.05 s, over a short span.
    kw = dict(
        counterweight_offset=OFFSET,
        save=tj.SaveOptions(chunk_duration=RK4_SPAN, saves_per_chunk=2, node_stride=1),
    )
    rk4_solve = tj.SolveOptions(solver="rk4_fixed", fixed_dt=0.05)
    simulate(p, eq, RK4_SPAN, solve=rk4_solve, **kw)
    rk4 = simulate(p, eq, RK4_SPAN, solve=rk4_solve, **kw)
    ref_rk = simulate(p, eq, RK4_SPAN, solve=solve("dopri8", 1e-12, 1e-10), **kw)
    out["rk4"] = dict(
        steps=rk4.stats["steps"],
        solve_s=rk4.stats["solve_time_s"],
        err=_err(rk4.displacements, ref_rk.displacements),
        day_s=rk4.stats["solve_time_s"] * DAY / RK4_SPAN,
    )
    print(f"n={n} rk4: {out['rk4']}", flush=True)
    return out


def main() -> str:
    results = [run_size(n) for n in SIZES]
    lines = [
        "## Time simulation (`benchmarks/bench_simulate.py`)",
        "",
        f"Free tether at {LATITUDE:g} deg, perturbed by a {OFFSET / 1e3:g} km eastward counterweight "
        f"displacement; state = displacement from equilibrium and velocity; rtol = {RTOL:g}, "
        f"atol = {ATOL:g} m on displacements and atol * omega_E on velocities (m/s), for both codes; wall-clock times on the 2-core machine named below "
        "(the ratios were measured back to back in one process).",
        "",
        "### One simulated day (tether_jax, Dopri8 (the default) + PID, 24 one-hour chunks; "
        f"{'native kernel' if results[0]['day']['native'] else 'pure JAX'})",
        "",
        "| n | steps (rejected) | RHS evals | RHS evals / s | solve time (s) | compile (s) "
        "| jacobi drift / perturbation energy | perturbation energy (J) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        d = r["day"]
        lines.append(
            f"| {r['n']} | {d['steps']} ({d['rejected']}) | {d['rhs']} | {d['rhs'] / d['solve_s']:.3g} "
            f"| {d['solve_s']:.2f} | {d['compile_s']:.1f} | {d['drift']:.2g} | {d['energy']:.3g} |"
        )
    lines += [
        "",
        f"### Against the SciPy baseline at the same tolerance ({SPAN:g} s span, best of {REPEATS} each, alternating)",
        "",
        "Error: max over nodes and 12 save times of |dx - dx_ref| / max |dx_ref|, against tether_jax "
        "Dopri8 at rtol 1e-12, atol 1e-10. SciPy: `solve_ivp` with a vectorised NumPy right-hand side "
        "of the same equations (`numpy_rhs` in the benchmark). The day estimate for SciPy scales its "
        f"{SPAN:g} s time by {DAY / SPAN:g} (its step size is set by the same waves all day).",
        "",
        "| n | method | steps / RHS evals | error | time (s) | SciPy method | SciPy RHS evals | SciPy error "
        "| SciPy time (s) | speed-up | SciPy day estimate (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        for c in r["cmp"]:
            kind = "native kernel" if c["native"] else "pure JAX"
            lines.append(
                f"| {r['n']} | {c['solver']} ({kind}) | {c['jax_steps']} / {c['jax_rhs']} | {c['jax_err']:.2g} "
                f"| {c['jax_s']:.3f} | {c['scipy']} | {c['scipy_rhs']} | {c['scipy_err']:.2g} "
                f"| {c['scipy_s']:.2f} | **{c['scipy_s'] / c['jax_s']:.1f}x** "
                f"| {c['scipy_s'] * DAY / SPAN:.0f} |"
            )
    lines += ["", "Summary at each n (same measured accuracy, within a factor 2.2):", ""]
    for r in results:
        c = {row["solver"]: row for row in r["cmp"] if row["native"] == r["cmp"][0]["native"]}
        best_ours = min(c["tsit5"]["jax_s"], c["dopri8"]["jax_s"])
        best_scipy = min(c["tsit5"]["scipy_s"], c["dopri8"]["scipy_s"])
        lines.append(
            f"- n = {r['n']}: our default (Dopri8) against `solve_ivp`'s default (RK45): "
            f"**{c['tsit5']['scipy_s'] / c['dopri8']['jax_s']:.1f}x**; our best against SciPy's best: "
            f"**{best_scipy / best_ours:.1f}x**."
        )
    lines += [
        "",
        "### Where the time goes (per right-hand side evaluation, and per step of the day run)",
        "",
        "RHS: the pure-JAX vector field (compiled, in a loop) and the NumPy one. The day run's step is "
        "the default solver's (the native kernel where it built: its vector field is the C++ one, "
        "so the RHS column does not add up to it).",
        "",
        "| n | RHS tether_jax (us) | RHS NumPy (us) | RHS ratio | Dopri8 step, day run (us) "
        "| RHS evaluations per step |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        d = r["day"]
        step_us = d["solve_s"] / d["steps"] * 1e6
        per_step = d["rhs"] / d["steps"]
        ratio = r["rhs_numpy_us"] / r["rhs_jax_us"]
        lines.append(
            f"| {r['n']} | {r['rhs_jax_us']:.1f} | {r['rhs_numpy_us']:.1f} "
            f"| {ratio:.1f}x | {step_us:.0f} | {per_step:.1f} |"
        )
    lines += [
        "",
        f"### The paper's fixed step (RK4, 0.05 s), timed over {RK4_SPAN:g} s and extrapolated to a day",
        "",
        "| n | steps in span | error in span | time in span (s) | day estimate (s) | adaptive Dopri8 day (s) "
        "| ratio |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        k, d = r["rk4"], r["day"]
        lines.append(
            f"| {r['n']} | {k['steps']} | {k['err']:.2g} | {k['solve_s']:.2f} | {k['day_s']:.0f} "
            f"| {d['solve_s']:.1f} | {k['day_s'] / d['solve_s']:.0f}x |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
