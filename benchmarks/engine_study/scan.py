"""The step scan: the implicit engine at several dt against the explicit reference's summary.

Usage: python3 -m benchmarks.engine_study.scan N CASE REF.npz METHOD DT[,DT...] OUT.json [reuse|fresh] [NEWTON_TOL]
"""

from __future__ import annotations

import json
import sys

import numpy as np

from . import engine
from .cases import setup, summary


def compare(res, ref):
    s = summary(
        res["save_ts"], res["cw"], res["max_lateral"], res["max_vertical"], res["vertical"], res["arrival"]
    )
    rs = json.loads(str(ref["info"]))["summary"]
    err = {k: (s[k] - rs[k]) / abs(rs[k]) for k in s}
    # The climber's track: distance along the tether at the step ends against the reference's (interpolated).
    d_ref = np.interp(res["t_end"], ref["ts"], ref["distance"][:, 0])
    # Energy books: the imbalance E - E0 - work, against the reference's own at the same times.
    bal = res["energy"] - res["work"]
    bal_ref = np.interp(res["t_end"], ref["ts"], ref["energy_balance"])
    work = float(ref["drive_work"][-1])
    return dict(
        summary=s,
        rel_error=err,
        max_rel_error=max(abs(v) for v in err.values()),
        climber_distance_max_error_m=float(np.max(np.abs(res["distance"] - d_ref))),
        energy_imbalance_over_work=float(np.max(np.abs(bal)) / work),
        numerical_damping_over_work=float(np.max(np.abs(bal - bal_ref)) / work),
        final_numerical_damping_over_work=float((bal[-1] - bal_ref[-1]) / work),
    )


def main(n, case, ref_path, method, dts, out, reuse=False, newton_tol=1e-3):
    p, eq, climber, residual = setup(n, case)
    ref = np.load(ref_path)
    rows = []
    for dt in dts:
        res = engine.run(
            p, eq, climber, residual, dt, method=method, save_ts=ref["ts"], reuse=reuse, newton_tol=newton_tol
        )
        row = dict(
            reuse=reuse,
            newton_tol=newton_tol,
            n=n,
            case=case,
            method=method,
            dt=dt,
            steps=res["steps"],
            wall_s=res["wall_s"],
            compile_s=res["compile_s"],
            us_per_step=1e6 * res["wall_s"] / res["steps"],
            max_newton_correction=res["max_newton_correction"],
            mean_newton_iters=float(np.mean(res["newton_iters"] % 1000)),
            crossings=res["crossings"],
            jacobian_refreshes=int(np.sum(res["newton_iters"] // 1000)),
            max_newton_iters=int(np.max(res["newton_iters"] % 1000)),
            **compare(res, ref),
        )
        rows.append(row)
        print(json.dumps(row), flush=True)
        with open(out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    a = sys.argv
    main(
        int(a[1]),
        a[2],
        a[3],
        a[4],
        [float(x) for x in a[5].split(",")],
        a[6],
        reuse=len(a) > 7 and a[7] == "reuse",
        newton_tol=float(a[8]) if len(a) > 8 else 1e-3,
    )
