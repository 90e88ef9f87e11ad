"""The climb engines side by side (issue 20): explicit Dopri8 against the Rosenbrock-W engine (ros2w).

(a) The paper's longest case whole (30 deg, 50 m/s, n = 1000, climb to GEO +
140 h parked) by ``tj.climb``: Dopri8 at its defaults with the native kernel
(today's fast path, the reference), and ros2w (pure JAX) at max_dt 100 s and
200 s; each row's steps, wall time (compile apart), every summary number's
largest relative difference from the reference, and the energy books' balance
(Jacobi integral change less all the work) over the drive's work.
``ENGINE_PURE=1`` adds Dopri8 in pure JAX (``native=False``, minutes).

(b) The derivatives on the ros2w engine at n = 1000
(``climb_outputs(..., ClimbProblem(solver="ros2w"))``, the same stepping loop as
``tj.climb``): the compiled forward solve of ``residual_rms``, one forward-mode
direction (``climb_jvp``, d/d mass) and the reverse gradient
(``climb_value_and_grad``, every float leaf), best of one call after
compiling, for a 2,000 km climb parked 24 h and for the whole longest case.
All in this process; ratios against the forward solve.

(c) A batch on the ros2w engine (:func:`batch`): the 2,000 km climb parked 24 h of (b) at
16 cruise speeds (45-55 m/s), ``climb_outputs_batch`` (one ``vmap``, one plan made at the
middle case) against the same 16 cases by one compiled unbatched ``climb_outputs`` on the
same plan, called in a loop: seconds per case both, and their ratio.

(d) ``climb_batch`` on the ros2w engine (:func:`climb_batch_row`): the same 16 cases to one end
time (the slowest arrival plus 24 h), whole saved series per case, each case on its own plan,
against ``tj.climb(solver="ros2w")`` of each case in a loop; per case seconds of a second call
(everything compiled) and of the first (planning and compiles included: the loop compiles once
per plan length, the batch once), and the largest difference of the residual amplitudes.
"""

from __future__ import annotations

import os
import time

import numpy as np

N = 1000
LATITUDE = 30.0
SPEED = 50.0
HOUR = 3600.0


def _summary_errors(s, ref):
    keys = [k for k, v in ref.items() if isinstance(v, float) and k not in ("wall_s",) and isinstance(s.get(k), float)]
    rel = {k: abs(s[k] - ref[k]) / max(abs(ref[k]), 1e-12) for k in keys}
    worst = max(rel, key=rel.get)
    return rel, worst


def _f(x, digits=3):
    """``x`` to ``digits`` decimals, or "n/a" (a number the run cannot give: the summary's None)."""
    return "n/a" if x is None else f"{x:.{digits}f}"


def _balance(c):
    drive = float(np.max(np.abs(np.sum(np.asarray(c.track["drive_work"]), axis=-1))))
    return float(np.max(np.abs(c.energy_balance))) / drive


def whole_case(p, eq) -> list[str]:
    import tether_jax as tj

    runs = [("dopri8, native kernel", tj.SolveOptions(solver="dopri8", native=None))]
    if os.environ.get("ENGINE_PURE") == "1":
        runs.append(("dopri8, pure JAX", tj.SolveOptions(solver="dopri8", native=False)))
    runs += [(f"ros2w, max_dt {dt:g} s", tj.SolveOptions(solver="ros2w", max_dt=dt)) for dt in (100.0, 200.0)]
    rows, ref = [], None
    for name, solve in runs:
        t0 = time.perf_counter()
        c = tj.climb(p, eq, solve=solve)
        total = time.perf_counter() - t0
        s = c.summary()
        if ref is None:
            ref = s
        rel, worst = _summary_errors(s, ref)
        st = {k: (0.0 if v is None else v) for k, v in dict(c.stats).items()}
        rows.append(
            f"| {name} | {st['steps']:,} | {st['solve_time_s']:.1f} | {st.get('compile_time_s', 0.0):.1f} | "
            f"{total:.1f} | {_f(s['max_lateral_deflection_km'])} | {_f(s['residual_lateral_amplitude_km'])} | "
            f"{_f(s['residual_vertical_amplitude_km'])} | {_f(s['residual_lateral_period_h'], 2)} | "
            f"{_f(s['residual_vertical_period_h'], 2)} | {rel[worst]:.1e} ({worst}) | {_balance(c):.1e} |"
        )
        print(rows[-1], flush=True)
    return [
        f"### The longest case whole by `tj.climb` ({LATITUDE:g} deg, {SPEED:g} m/s, n = {N}, climb + 140 h)",
        "",
        "| engine | steps | solve (s) | compile (s) | total (s) | max lateral (km) | residual lateral (km) | "
        "residual vertical (km) | lateral period (h) | vertical period (h) | largest summary difference | "
        "energy balance / drive work |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
    ]


def _grad_case(whole: bool):
    import tether_jax as tj
    from tether_jax.physics.climber import Climber
    from tether_jax.physics.control import SpeedProfile
    from tether_jax.simulation.objective import ClimbProblem

    p = tj.TetherParams(n_segments=N)
    if whole:
        eq = tj.solve_equilibrium(p, LATITUDE)
        climber = tj.paper_climber(eq, p)
        kw = dict(latitude_deg=LATITUDE, solver="ros2w")
    else:
        profile = SpeedProfile(distance=2.0e6, cruise_speed=SPEED, accel_distance=25e3)
        climber = Climber(profile, mass=1000.0, start_distance=100.0)
        kw = dict(latitude_deg=LATITUDE, residual_time=24 * HOUR, to_geo=False, solver="ros2w")
    fwd = ClimbProblem(**kw).planned(p, climber)
    rev = ClimbProblem(adjoint="reverse", **kw).planned(p, climber)
    return p, climber, fwd, rev


def _best(fn):
    import jax

    c0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - c0
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    return time.perf_counter() - t0, first, out


def derivatives(whole: bool) -> str:
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from tether_jax.simulation.objective import climb_jvp, climb_outputs, climb_value_and_grad

    p, c, fwd_problem, rev_problem = _grad_case(whole)
    fwd = jax.jit(lambda p, c: climb_outputs(p, c, fwd_problem).residual_rms)
    zp = jax.tree_util.tree_map(jnp.zeros_like, p)
    dc = eqx.tree_at(lambda d: d.mass, jax.tree_util.tree_map(jnp.zeros_like, c), jnp.asarray(1.0))
    t_f, c_f, value = _best(lambda: fwd(p, c))
    t_j, c_j, _ = _best(lambda: climb_jvp(p, c, fwd_problem, zp, dc))
    t_g, c_g, (out, _) = _best(lambda: climb_value_and_grad(p, c, rev_problem))
    name = "the whole longest case" if whole else "a 2,000 km climb parked 24 h"
    row = (
        f"| {name} | {fwd_problem.plan.n_steps:,} | {t_f:.1f} | {t_j:.1f} ({t_j / t_f:.2f}x) | "
        f"{t_g:.1f} ({t_g / t_f:.2f}x) | {c_f:.0f} / {c_j:.0f} / {c_g:.0f} | {float(value) / 1e3:.3f} |"
    )
    print(row, flush=True)
    return row


BATCH_SPEEDS = (45.0, 55.0)
BATCH = 16


def batch() -> str:
    """The batch row (c): per case seconds of the compiled batch and of the compiled loop."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from tether_jax.simulation.objective import climb_outputs
    from tether_jax.simulation.objective_batch import _batch_outputs, climb_outputs_batch

    p, c, _, _ = _grad_case(False)
    speeds = np.linspace(*BATCH_SPEEDS, BATCH)
    climbers = [eqx.tree_at(lambda x: x.profile.cruise_speed, c, jnp.asarray(v)) for v in speeds]
    problem = _grad_case_problem()
    c0 = time.perf_counter()
    out = jax.block_until_ready(climb_outputs_batch(p, climbers, problem))  # plans, checks, compiles, runs
    first_batch = time.perf_counter() - c0
    mid = BATCH // 2
    shared = problem.planned(p, climbers[mid])
    stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *climbers)
    t0 = time.perf_counter()
    jax.block_until_ready(_batch_outputs(p, stacked, shared, True))
    t_batch = (time.perf_counter() - t0) / BATCH
    one = jax.jit(lambda cc: climb_outputs(p, cc, shared))
    c0 = time.perf_counter()
    jax.block_until_ready(one(climbers[0]))
    first_one = time.perf_counter() - c0
    t0 = time.perf_counter()
    loop = [jax.block_until_ready(one(cc)) for cc in climbers]
    t_loop = (time.perf_counter() - t0) / BATCH
    rms_loop = np.array([float(o.residual_rms) for o in loop])
    diff = float(np.max(np.abs(np.asarray(out.residual_rms) - rms_loop) / np.abs(rms_loop)))  # NaN stays NaN
    ok = f"{int(np.sum(np.asarray(out.successful)))} / {sum(bool(o.successful) for o in loop)}"
    row = (
        f"| {BATCH} x a 2,000 km climb parked 24 h ({BATCH_SPEEDS[0]:g}-{BATCH_SPEEDS[1]:g} m/s) | "
        f"{shared.plan.n_steps:,} | {t_batch:.2f} | {t_loop:.2f} | {t_batch / t_loop:.2f} | "
        f"{first_batch:.0f} / {first_one:.0f} | {ok} | {diff:.1e} |"
    )
    print(row, flush=True)
    return row


def climb_batch_row() -> str:
    """The row (d): ``climb_batch`` (ros2w) against ``tj.climb`` (ros2w) in a loop, per case."""
    import tether_jax as tj
    from tether_jax.physics.climber import Climber
    from tether_jax.physics.control import SpeedProfile
    from tether_jax.simulation.batch import climb_batch

    p = tj.TetherParams(n_segments=N)
    eq = tj.solve_equilibrium(p, LATITUDE)
    speeds = np.linspace(*BATCH_SPEEDS, BATCH)
    climbers = [
        Climber(SpeedProfile(distance=2.0e6, cruise_speed=float(v), accel_distance=25e3), mass=1000.0,
                start_distance=100.0)
        for v in speeds
    ]  # fmt: skip
    t1 = 2.0e6 / BATCH_SPEEDS[0] + 2000.0 + 24 * HOUR
    options = dict(t1=t1, solve=tj.SolveOptions(solver="ros2w"), run=tj.RunOptions(progress=False))

    def twice(fn):  # (result, first call per case incl. planning and compiles, second call per case)
        c0 = time.perf_counter()
        fn()
        c1 = time.perf_counter()
        out = fn()
        return out, (c1 - c0) / BATCH, (time.perf_counter() - c1) / BATCH

    b, batch_all, batch_solve = twice(lambda: climb_batch(p, [eq] * BATCH, climbers, **options))
    loop, loop_all, loop_solve = twice(lambda: [tj.climb(p, eq, cl, **options) for cl in climbers])
    key = "residual_lateral_amplitude_km"
    diff = max(abs(b.case(i).summary()[key] - c.summary()[key]) / abs(c.summary()[key]) for i, c in enumerate(loop))
    steps = [int(c.stats["steps"]) for c in loop]
    row = (
        f"| {BATCH} x the 2,000 km climb to {t1 / HOUR:.1f} h ({BATCH_SPEEDS[0]:g}-{BATCH_SPEEDS[1]:g} m/s) | "
        f"{min(steps):,}-{max(steps):,} | {batch_solve:.2f} / {batch_all:.2f} | {loop_solve:.2f} / {loop_all:.2f} | "
        f"{batch_solve / loop_solve:.2f} / {batch_all / loop_all:.2f} | {diff:.1e} |"
    )
    print(row, flush=True)
    return row


def _grad_case_problem():
    """The forward problem of :func:`_grad_case` (False), unplanned."""
    from tether_jax.simulation.objective import ClimbProblem

    return ClimbProblem(latitude_deg=LATITUDE, residual_time=24 * HOUR, to_geo=False, solver="ros2w")


def main() -> str:
    import tether_jax as tj

    p = tj.TetherParams(n_segments=N)
    eq = tj.solve_equilibrium(p, LATITUDE)
    lines = ["## The climb engines (`benchmarks/bench_engine.py`)", ""]
    lines += whole_case(p, eq)
    rows = [derivatives(False), derivatives(True)]
    lines += [
        f"### Derivatives on the ros2w engine (n = {N}, {LATITUDE:g} deg, {SPEED:g} m/s, max_dt 100 s)",
        "",
        "| case | steps | forward (s) | one jvp direction (s) | reverse gradient (s) | first calls incl. compile (s) "
        "| residual_rms (km) |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"### A batch on the ros2w engine (n = {N}, {LATITUDE:g} deg, max_dt 100 s, one plan at the middle case)",
        "",
        "| case | steps (plan) | batch per case (s) | loop per case (s) | batch / loop | first calls: batch incl. "
        "plans and compile / one (s) | successful batch / loop | largest residual_rms difference batch vs loop |",
        "|---|---|---|---|---|---|---|---|",
        batch(),
        "",
        f"### `climb_batch` on the ros2w engine (n = {N}, {LATITUDE:g} deg, max_dt 100 s, a plan per case)",
        "",
        "| case | steps per case | batch per case: compiled / first call (s) | loop of tj.climb per "
        "case: compiled / first call (s) | batch / loop: compiled / first | largest residual difference |",
        "|---|---|---|---|---|---|",
        climb_batch_row(),
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
