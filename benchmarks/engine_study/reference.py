"""The explicit Dopri8 reference of tj.climb for a case; writes its track to an .npz.

Usage: python3 -m benchmarks.engine_study.reference N CASE NATIVE(0/1) OUT.npz
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

import tether_jax as tj

from .cases import coupling, setup, summary


def main(n: int, case: str, native: bool, out: str):
    p, eq, climber, residual = setup(n, case)
    t0 = time.perf_counter()
    c = tj.climb(
        p,
        eq,
        climber,
        residual_time=residual,
        coupling=coupling(),
        solve=tj.SolveOptions(native=native),
        run=tj.RunOptions(progress=False),
    )
    wall = time.perf_counter() - t0
    s = summary(
        c.ts,
        c.track["counterweight_displacement"],
        c.track["max_lateral"],
        c.track["max_vertical"],
        c.vertical,
        float(np.max(c.arrival_times)),
    )
    work = float(np.sum(c.track["drive_work"][-1]))
    info = {
        "n": n,
        "case": case,
        "native": bool(c.stats["native"]),
        "steps": int(c.stats["steps"]),
        "rejected": int(c.stats["rejected_steps"]),
        "wall_s": wall,
        "compile_s": c.stats["compile_time_s"],
        "solve_s": c.stats["solve_time_s"],
        "t1_s": float(c.ts[-1]),
        "arrival_s": float(np.max(c.arrival_times)),
        "max_energy_imbalance_over_work": float(np.max(np.abs(c.energy_balance)) / abs(work)),
        "summary": s,
        "tj_summary": {k: v for k, v in c.summary().items() if isinstance(v, float)},
    }
    np.savez(
        out,
        ts=c.ts,
        cw=c.track["counterweight_displacement"],
        max_lateral=c.track["max_lateral"],
        max_vertical=c.track["max_vertical"],
        distance=c.track["distance"],
        vertical=c.vertical,
        energy_balance=c.energy_balance,
        drive_work=np.sum(c.track["drive_work"], axis=-1),
        info=json.dumps(info),
    )
    print(json.dumps(info, indent=1))


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2], sys.argv[3] == "1", sys.argv[4])
