"""Sweeps (issue 11): a batch of B cases in one compiled computation against a Python loop of single runs.

* Modal analyses at n = 1000 (10 modes; latitudes spread over 0-45 deg):
  ``tj.sweep("modal", ...)`` (the vmapped equilibria, the vmapped Jacobians,
  one host eigen-solve per case) against a loop of ``solve_equilibrium`` +
  ``modal_analysis``.
* Climbs, the first 2 simulated hours at n = 250 (latitudes 0-40 deg,
  speeds 50-100 m/s): ``tj.sweep("climb", ...)`` against a loop of
  ``solve_equilibrium`` + ``paper_climber`` + ``tj.climb``.

Batch sizes 1, 2, 4, 8, 16. Every timing is after the first call (the first
compiles: each batch size is its own compilation); the loop's cost per case
is its mean over the 16 cases, measured in the same process. Cost per case =
wall / B; "loop / batch" > 1 means the batch is cheaper per case.

Environment: BENCH_SWEEP_SIZES (default "1,2,4,8,16"), BENCH_SWEEP_MODAL_N
(1000), BENCH_SWEEP_CLIMB_N (250). Run: ``PYTHONPATH=$PWD python3 benchmarks/run.py sweep``.
"""

from __future__ import annotations

import os
import time

import numpy as np

SIZES = tuple(int(x) for x in os.environ.get("BENCH_SWEEP_SIZES", "1,2,4,8,16").split(","))
MODAL_N = int(os.environ.get("BENCH_SWEEP_MODAL_N", "1000"))
CLIMB_N = int(os.environ.get("BENCH_SWEEP_CLIMB_N", "250"))
N_MODES = 10
SPAN = 2 * 3600.0
REPEATS = int(os.environ.get("BENCH_SWEEP_REPEATS", "2"))


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _best(fn, repeats=REPEATS):
    """The least wall time of ``repeats`` calls (the machine is shared: the least is the least disturbed)."""
    best, out = np.inf, None
    for _ in range(repeats):
        wall, out = _timed(fn)
        best = min(best, wall)
    return best, out


def _cases(b_max):
    lats = np.linspace(0.0, 40.0, b_max)
    speeds = np.resize([50.0, 80.0, 100.0], b_max)
    return lats, speeds


def modal_rows(log) -> tuple[list[str], dict]:
    import tether_jax as tj

    p = tj.TetherParams(n_segments=MODAL_N)
    lats = np.linspace(0.0, 45.0, max(SIZES))

    def single(lat):
        eq = tj.solve_equilibrium(p, float(lat))
        return tj.modal_analysis(p, eq, N_MODES).periods_h

    compile_single, _ = _timed(lambda: single(lats[0]))
    loop_wall, loop_periods = _best(lambda: [single(lat) for lat in lats])
    loop = loop_wall / lats.size
    log(f"modal loop: {loop:.3f} s per case (first call {compile_single:.1f} s)")
    rows, walls = [], {}
    for b in SIZES:
        grid = tj.Grid(latitude_deg=lats[:b])

        def run(grid=grid):
            return tj.sweep("modal", grid, p, n_modes=N_MODES, shapes=False)

        first, _ = _timed(run)
        wall, ds = _best(run)
        err = np.max(np.abs(ds.period_h.values - np.array(loop_periods[:b])) / np.array(loop_periods[:b]))
        walls[b] = wall
        rows.append(
            f"| {b} | {first:.1f} | {wall:.2f} | {wall / b:.3f} | {loop:.3f} | {loop * b / wall:.2f}x | {err:.1e} |"
        )
        log(rows[-1])
    return rows, {"loop": loop, "walls": walls, "compile_single": compile_single}


def climb_rows(log) -> tuple[list[str], dict]:
    import tether_jax as tj

    p = tj.TetherParams(n_segments=CLIMB_N)
    lats, speeds = _cases(max(SIZES))
    opts = dict(  # Dopri8, the solver climb_batch runs
        t1=SPAN, solve=tj.SolveOptions(solver="dopri8"), save=tj.SaveOptions(chunk_duration=SPAN),
        run=tj.RunOptions(progress=False),
    )

    def single(lat, speed):
        eq = tj.solve_equilibrium(p, float(lat))
        cl = tj.paper_climber(eq, p, speed=float(speed))
        return tj.climb(p, eq, cl, **opts)

    compile_single, _ = _timed(lambda: single(lats[0], speeds[0]))
    loop_wall, singles = _best(lambda: [single(a, v) for a, v in zip(lats, speeds, strict=True)])
    loop = loop_wall / lats.size
    steps = np.mean([c.stats["steps"] for c in singles])
    log(f"climb loop: {loop:.3f} s per case, {steps:.0f} steps (first call {compile_single:.1f} s)")
    rows, walls = [], {}
    for b in SIZES:
        cases = tj.CaseList(
            [{"latitude_deg": a, "speed": v} for a, v in zip(lats[:b], speeds[:b], strict=True)]
        )

        def run(cases=cases):
            return tj.sweep("climb", cases, p, **opts)

        first, _ = _timed(run)
        wall, ds = _best(run)
        want = np.stack([c.track["counterweight_displacement"] for c in singles[:b]])
        err = np.max(np.abs(ds.counterweight_displacement.values - want)) / np.max(np.abs(want))
        ok = bool(np.all(ds.climb_status.values.astype(str) == "successful"))
        walls[b] = wall
        rows.append(
            f"| {b} | {first:.1f} | {wall:.2f} | {wall / b:.3f} | {loop:.3f} | {loop * b / wall:.2f}x | "
            f"{int(ds.steps.values.max())} | {err:.1e} | {ok} |"
        )
        log(rows[-1])
    return rows, {"loop": loop, "walls": walls, "compile_single": compile_single, "steps": steps}


def main() -> str:
    import jax

    log = lambda m: print(m, flush=True)
    modal, _ = modal_rows(log)
    climb, cstats = climb_rows(log)
    return "\n".join(
        [
            "## Sweeps: a batch against a loop of single runs (`benchmarks/bench_sweep.py`)",
            "",
            f"Machine: 2-core CPU (shared, loaded), {jax.device_count()} JAX device(s); no GPU was available to "
            "this run. Each wall time is the least of the calls after the first (the first compiles: each batch "
            "size compiles once).",
            "",
            f"### Modal analyses, n = {MODAL_N}, {N_MODES} modes (latitudes 0-45 deg)",
            "",
            "| B | first call (s) | wall (s) | per case (s) | loop per case (s) | loop / batch | "
            "max rel. period diff vs loop |",
            "|---|---|---|---|---|---|---|",
            *modal,
            "",
            f"### Climbs, the first {SPAN / 3600:g} simulated hours, n = {CLIMB_N} (latitudes 0-40 deg, "
            "speeds 50/80/100 m/s)",
            "",
            f"The loop's climbs took {cstats['steps']:.0f} steps on average.",
            "",
            "| B | first call (s) | wall (s) | per case (s) | loop per case (s) | loop / batch | most steps "
            "of a case | max counterweight diff vs loop / max | all successful |",
            "|---|---|---|---|---|---|---|---|---|",
            *climb,
            "",
        ]
    )
