"""The ROS2-W engine (rosw.py) at several dt against the explicit reference's summary.

Usage: python3 -m benchmarks.engine_study.scan_rosw N CASE REF.npz DT[,DT...] OUT.json [CHUNK_STEPS] [METHOD] [RAMP_DT]

METHOD: ros2 (default) or ros34pw2; RAMP_DT: steps <= RAMP_DT s in the speed ramps (default: none).
"""

from __future__ import annotations

import json
import sys

import numpy as np

from . import ros3w, rosw
from .cases import coupling, setup
from .scan import compare

METHODS = {"ros2": rosw.Ros2, "ros34pw2": ros3w.Ros34pw2}


def main(n, case, ref_path, dts, out, chunk_steps=200, method="ros2", ramp_dt=None):
    p, eq, climber, residual = setup(n, case)
    ref = np.load(ref_path)
    rows = []
    for dt in dts:
        res = rosw.run(
            p,
            eq,
            climber,
            residual,
            dt,
            save_ts=ref["ts"],
            chunk_steps=chunk_steps,
            coupling=coupling(),
            ramp_dt=ramp_dt,
            method=METHODS[method],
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
            ramp_dt=ramp_dt,
            max_err_estimate_m=float(np.max(res["err"])),
        )
        if res["failed_at"] is None:
            row.update(compare(res, ref))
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
        [float(x) for x in a[4].split(",")],
        a[5],
        int(a[6]) if len(a) > 6 else 200,
        a[7] if len(a) > 7 else "ros2",
        float(a[8]) if len(a) > 8 else None,
    )
