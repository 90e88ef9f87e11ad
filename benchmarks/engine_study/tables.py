"""Markdown tables of the scan's JSON rows. Usage: python3 -m benchmarks.engine_study.tables FILE.json ..."""

from __future__ import annotations

import json
import sys

KEYS = (
    ("max_lateral_deflection_km", "max lat"),
    ("max_vertical_deflection_km", "max vert"),
    ("residual_lateral_amplitude_km", "res lat amp"),
    ("residual_vertical_amplitude_km", "res vert amp"),
    ("residual_lateral_period_h", "lat period"),
    ("residual_vertical_period_h", "vert period"),
)


def main(paths):
    print(
        "| n | method | dt (s) | steps | wall (s) | compile (s) | ms/step | Newton its/step | refreshes | "
        + " | ".join(f"err {label}" for _, label in KEYS)
        + " | climber track err (m) | numerical damping / drive work |"
    )
    print("|" + "---|" * (11 + len(KEYS)))
    for p in paths:
        for r in json.load(open(p)):
            errs = " | ".join(f"{r['rel_error'][k]:.1e}" for k, _ in KEYS)
            print(
                f"| {r['n']} | {r['method']} | {r['dt']:g} | {r['steps']} | {r['wall_s']:.1f} | {r['compile_s']:.0f} | "
                f"{r['us_per_step'] / 1e3:.1f} | {r['mean_newton_iters']:.1f} | {r.get('jacobian_refreshes', '')} | "
                f"{errs} | {r['climber_distance_max_error_m']:.1f} | {r['numerical_damping_over_work']:.1e} |"
            )


if __name__ == "__main__":
    main(sys.argv[1:])
