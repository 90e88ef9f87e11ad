"""Benchmark of the climbing elevator (issue 10): speed, accuracy, and the tolerance study.

* The first 2 simulated hours of the paper's longest case (30 deg, 50 m/s,
  n = 1000) in one run: our default (Dopri8 with PID control, rtol 1e-8,
  atol 1 m), the same with the pure-JAX solvers, and the paper's fixed 0.05 s
  RK4 step, each against a tight reference (Dopri8, rtol 1e-11, atol 1e-4 m):
  wall time and error of the counterweight's and the climber's positions.
* The whole longest case (204 h of climb + 140 h parked) with our default.
* The same whole case as R_min shrinks (8 to 0.5 km), and with the
  controller instead of static friction holding the parked climber.
* The tolerance study: the same whole case at atol 10, 1, 0.1 m (rtol 1e-8),
  1 m at rtol 1e-6, and a reference at 0.01 m, rtol 1e-10 (the velocities'
  tolerance follows as atol x omega_E): the studies' answers (max lateral
  deflection, residual amplitudes and periods) and their change against the
  reference.

Environment: BENCH_CLIMB_N (default 1000), BENCH_CLIMB_FULL=0 skips the whole
runs, BENCH_CLIMB_TOLS (atol:rtol pairs, default "10:1e-8,1:1e-8,1:1e-6,0.1:1e-8,0.01:1e-10",
the last the reference).
Run: ``PYTHONPATH=$PWD python3 benchmarks/run.py climb``.
"""

from __future__ import annotations

import os
import time

import numpy as np

N = int(os.environ.get("BENCH_CLIMB_N", "1000"))
FULL = os.environ.get("BENCH_CLIMB_FULL", "1") != "0"
# (atol m, rtol) pairs of the tolerance study; the last is the reference.
TOLS = tuple(
    tuple(float(x) for x in pair.split(":"))
    for pair in os.environ.get("BENCH_CLIMB_TOLS", "10:1e-8,1:1e-8,1:1e-6,0.1:1e-8,0.01:1e-10").split(",")
)
LATITUDE, SPEED, SPAN = 30.0, 50.0, 2 * 3600.0


def _errors(c, ref):
    """Largest error of the counterweight's and the climber's positions over the track (m)."""
    cw = np.max(np.abs(c.track["counterweight_displacement"] - ref.track["counterweight_displacement"]))
    el = np.max(np.abs(c.track["positions"] - ref.track["positions"]))
    return cw, el


def short_span(p, eq) -> list[str]:
    import tether_jax as tj

    climber = tj.paper_climber(eq, p, speed=SPEED)
    save = tj.SaveOptions(chunk_duration=SPAN, save_interval=60.0)
    run = tj.RunOptions(progress=False)
    ref = tj.climb(p, eq, climber, t1=SPAN, solve=tj.SolveOptions(solver="dopri8", rtol=1e-11, atol=1e-4), save=save, run=run)
    rows = []
    runs = [
        ("ours: Dopri8, rtol 1e-8, atol 1 m", tj.SolveOptions(solver="dopri8", native=None)),
        ("ours, pure JAX", tj.SolveOptions(solver="dopri8", native=False)),
        ("paper: RK4, fixed 0.05 s", tj.SolveOptions(solver="rk4_fixed", fixed_dt=0.05, native=None)),
    ]
    walls = {}
    for label, solve in runs:
        tj.climb(p, eq, climber, t1=600.0, solve=solve, save=save, run=run)  # compile
        t0 = time.perf_counter()
        c = tj.climb(p, eq, climber, t1=SPAN, solve=solve, save=save, run=run)
        wall = time.perf_counter() - t0
        walls[label] = wall
        cw, el = _errors(c, ref)
        rows.append(
            f"| {label} | {c.stats['steps']} | {wall:.2f} | {1e6 * c.stats['solve_time_s'] / c.stats['steps']:.0f} "
            f"| {cw:.3g} | {el:.3g} | {'native' if c.stats.get('native') else 'JAX'} |"
        )
        print(rows[-1], flush=True)
    ours, paper = walls[runs[0][0]], walls[runs[2][0]]
    cw_ref = np.max(np.abs(ref.track["counterweight_displacement"]))
    return [
        f"### The first {SPAN / 3600:g} simulated hours at n = {p.n_segments} ({LATITUDE:g} deg, {SPEED:g} m/s)",
        "",
        f"Reference: Dopri8 at rtol 1e-11, atol 1e-4 m ({ref.stats['steps']} steps); the counterweight moves "
        f"{cw_ref:.4g} m in that time. Errors are the largest over the 60 s track saves.",
        "",
        "| run | steps | wall (s) | us/step | counterweight error (m) | climber error (m) | step kernel |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"Ours against the paper's fixed step, same run: {paper / ours:.1f}x faster.",
        "",
    ]


def whole_case(p, eq, atol, rtol=1e-8, native=None):
    import tether_jax as tj

    t0 = time.perf_counter()
    c = tj.climb(
        p,
        eq,
        tj.paper_climber(eq, p, speed=SPEED),
        solve=tj.SolveOptions(solver="dopri8", atol=atol, rtol=rtol, native=native),
        run=tj.RunOptions(progress=False),
    )
    return c, time.perf_counter() - t0


def full_runs(p, eq) -> list[str]:
    keys = (
        "max_lateral_deflection_km",
        "max_vertical_deflection_km",
        "residual_lateral_amplitude_km",
        "residual_vertical_amplitude_km",
        "residual_lateral_period_h",
        "residual_vertical_period_h",
    )
    results = {}
    for atol, rtol in TOLS:
        c, wall = whole_case(p, eq, atol, rtol)
        results[(atol, rtol)] = (c.summary(), wall, c.stats)
        print(f"atol {atol}, rtol {rtol}: {wall:.0f} s, {c.stats['steps']} steps", flush=True)
    tight = results[TOLS[-1]][0]
    rows = []
    for atol, rtol in TOLS:
        s, wall, st = results[(atol, rtol)]
        change = max(abs(s[k] - tight[k]) / abs(tight[k]) for k in keys if tight[k])
        rows.append(
            f"| {atol:g} | {rtol:g} | {st['steps']} | {wall:.0f} | {st['compile_time_s']:.0f} | "
            + " | ".join(f"{s[k]:.4f}" for k in keys)
            + f" | {change:.1e} |"
        )
    default = results.get((1.0, 1e-8), results[TOLS[0]])
    return [
        f"### The longest case whole: {LATITUDE:g} deg, {SPEED:g} m/s, n = {p.n_segments}, climb + 140 h",
        "",
        f"Default tolerances (rtol 1e-8, atol 1 m): {default[1]:.0f} s wall in all ({default[2]['steps']} steps, "
        f"compile {default[2]['compile_time_s']:.0f} s; the first run of the process compiles). Issue 10 asks for "
        "under 5 minutes, goal under 2.",
        "",
        "### Tolerance study (velocities atol x omega_E)",
        "",
        "| atol (m) | rtol | steps | wall (s) | compile (s) | max lateral (km) | max vertical (km) | residual lateral "
        "(km) | residual vertical (km) | lateral period (h) | vertical period (h) | largest relative change vs "
        "the last |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
    ]


RMINS = tuple(float(r) for r in os.environ.get("BENCH_CLIMB_RMINS", "8000,4000,2000,1000,500").split(","))
KEYS = (
    "max_lateral_deflection_km",
    "max_vertical_deflection_km",
    "residual_lateral_amplitude_km",
    "residual_vertical_amplitude_km",
)


def model_choices(p, eq) -> list[str]:
    """The whole longest case across R_min, and with the controller holding the parked climber."""
    import tether_jax as tj

    rows, results, balance = [], {}, {}
    climber = tj.paper_climber(eq, p, speed=SPEED)
    for r_min in RMINS:
        # No energy check: with R_min far above 2 km the capped normal force (20) is not the
        # gradient of the spring energy within R_min of a node, so the balance does not close to
        # the kink energy there (the table reports by how much).
        c = tj.climb(
            p,
            eq,
            climber,
            coupling=tj.Coupling(r_min=r_min),
            solve=tj.SolveOptions(solver="dopri8"),
            run=tj.RunOptions(progress=False),
            checks=tj.Checks(energy_tolerance=None),
        )
        results[r_min] = c.summary()
        balance[r_min] = float(np.max(np.abs(c.energy_balance)) / np.sum(c.track["drive_work"][-1]))
        print(f"r_min {r_min}: {c.stats['wall_time_s']:.0f} s", flush=True)
    ref = results[RMINS[-1]]
    for r_min in RMINS:
        s = results[r_min]
        change = max(abs(s[k] - ref[k]) / abs(ref[k]) for k in KEYS)
        rows.append(
            f"| {r_min / 1e3:g} | " + " | ".join(f"{s[k]:.4f}" for k in KEYS) + f" | {change:.1e} | {balance[r_min]:.1e} |"
        )
    ctrl = tj.climb(
        p, eq, climber, coupling=tj.Coupling(parking="controller"), solve=tj.SolveOptions(solver="dopri8"),
        run=tj.RunOptions(progress=False),
    ).summary()
    fric = results.get(2000.0) or results[RMINS[0]]
    diff = max(abs(ctrl[k] - fric[k]) / abs(fric[k]) for k in KEYS[2:])
    return [
        "### Convergence as R_min shrinks (the whole longest case)",
        "",
        "| R_min (km) | max lateral (km) | max vertical (km) | residual lateral (km) | residual vertical (km) "
        "| largest relative change vs the smallest R_min | max energy imbalance / drive work |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
        "### Parking: static friction (the default) against the PI controller holding V = 0",
        "",
        "| parking | residual lateral (km) | residual vertical (km) | lateral period (h) | vertical period (h) |",
        "|---|---|---|---|---|",
        *[
            f"| {name} | {s['residual_lateral_amplitude_km']:.4f} | {s['residual_vertical_amplitude_km']:.4f} | "
            f"{s['residual_lateral_period_h']:.3f} | {s['residual_vertical_period_h']:.3f} |"
            for name, s in (("friction", fric), ("controller", ctrl))
        ],
        "",
        f"Largest relative difference of the residual amplitudes: {100 * diff:.2f} % (issue 10: within 2 %).",
        "",
    ]


def main() -> str:
    import tether_jax as tj

    p = tj.TetherParams(n_segments=N)
    eq = tj.solve_equilibrium(p, LATITUDE)
    lines = ["## Climbing elevator (`benchmarks/bench_climb.py`)", ""]
    lines += short_span(p, eq)
    if FULL:
        lines += full_runs(p, eq)
        lines += model_choices(p, eq)
    return "\n".join(lines)
