"""The ROS2-W engine (rosw.py) at several dt against the explicit reference's summary.

Usage: python3 -m benchmarks.engine_study.scan_rosw N CASE REF.npz DT[,DT...] OUT.json [CHUNK_STEPS]
"""

from __future__ import annotations

import json
import sys

import numpy as np

from . import rosw
from .cases import coupling, setup
from .scan import compare


def main(n, case, ref_path, dts, out, chunk_steps=200):
    p, eq, climber, residual = setup(n, case)
    ref = np.load(ref_path)
    rows = []
    for dt in dts:
        res = rosw.run(
            p, eq, climber, residual, dt, save_ts=ref["ts"], chunk_steps=chunk_steps, coupling=coupling()
        )
        row = dict(
            n=n,
            case=case,
            method=res["method"],
            dt=dt,
            steps=res["steps"],
            wall_s=res["wall_s"],
            compile_s=res["compile_s"],
            us_per_step=1e6 * res["wall_s"] / res["steps"],
            crossings=res["crossings"],
            failed_at=res["failed_at"],
            chunk_steps=chunk_steps,
        )
        if res["failed_at"] is None:
            row.update(compare(res, ref))
        rows.append(row)
        print(json.dumps(row), flush=True)
        with open(out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    a = sys.argv
    main(int(a[1]), a[2], a[3], [float(x) for x in a[4].split(",")], a[5], int(a[6]) if len(a) > 6 else 200)
