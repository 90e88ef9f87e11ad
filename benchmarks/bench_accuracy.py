"""The Rosenbrock-W engine's accuracy across the cases of issue 20 item 3.

Every number of the climb summary (``Climb.summary()``: the climb's and the
residual's amplitudes, periods, tracking and drive numbers) by ``tj.climb`` with
``solver="ros2w"`` at its default step (max_dt 100 s) against the explicit
reference (Dopri8 at its default tolerances, the native kernel where it
carries the case, else pure JAX), one case at a time, each axis varied from the
paper's longest case (30 deg, 50 m/s, the drive's reaction on the tether, no
tides, climb to GEO + 140 h): the latitude 0 deg, the speed 100 m/s, no reaction
(the paper's thrust reading) and the lunisolar tides (2026-01-01, which the
native kernel does not carry: Dopri8 in pure JAX then).

Each row: the steps and solve times of both, the largest relative difference
over the summary's numbers (which number), the residual amplitudes of both, and
the energy books' balance over the drive's work for ros2w. ``ACCURACY_N``
(default "100,1000") picks the sizes; ``ACCURACY_MAX_DT`` ros2w's step.
"""

from __future__ import annotations

import os
import time

import numpy as np

CASES = (
    ("30 deg, 50 m/s (the paper's longest)", {}),
    ("0 deg", {"latitude": 0.0}),
    ("100 m/s", {"speed": 100.0}),
    ("no drive reaction", {"reaction": False}),
    ("tides (2026-01-01)", {"tides": True}),
)


def _balance(c) -> float:
    drive = float(np.max(np.abs(np.sum(np.asarray(c.track["drive_work"]), axis=-1))))
    return float(np.max(np.abs(c.energy_balance))) / drive


def _numbers(s: dict) -> dict:
    return {k: v for k, v in s.items() if isinstance(v, float) and k != "wall_s"}


def compare(n: int, latitude=30.0, speed=50.0, reaction=True, tides=False, max_dt=None):
    """(reference Climb, ros2w Climb, {number: relative difference}) for one case."""
    import tether_jax as tj
    from tether_jax.physics.elevator import Coupling

    p = tj.TetherParams(n_segments=n, tides=tj.Tides.at("2026-01-01") if tides else None)
    eq = tj.solve_equilibrium(p, latitude)
    climber = tj.paper_climber(eq, p, speed=speed)
    coupling = Coupling(reaction=reaction)
    ref = tj.climb(p, eq, climber, coupling=coupling, solve=tj.SolveOptions(solver="dopri8", native=None if not tides else False))
    new = tj.climb(p, eq, climber, coupling=coupling, solve=tj.SolveOptions(solver="ros2w", max_dt=max_dt))
    a, b = _numbers(ref.summary()), _numbers(new.summary())
    rel = {k: abs(b[k] - a[k]) / max(abs(a[k]), 1e-12) for k in a if k in b}
    return ref, new, rel


def _row(name, n, ref, new, rel) -> str:
    worst = max(rel, key=rel.get)
    s, r = ref.summary(), new.summary()
    over = sorted(k for k, v in rel.items() if v > 1e-3)
    return (
        f"| {n} | {name} | {ref.stats['steps']:,} / {new.stats['steps']:,} | "
        f"{ref.stats['solve_time_s']:.1f} / {new.stats['solve_time_s']:.1f} | "
        f"{rel[worst]:.1e} ({worst}) | {', '.join(over) if over else 'none'} | "
        f"{s['residual_lateral_amplitude_km']:.3f} / {r['residual_lateral_amplitude_km']:.3f} | "
        f"{s['residual_vertical_amplitude_km']:.3f} / {r['residual_vertical_amplitude_km']:.3f} | "
        f"{_balance(ref):.1e} / {_balance(new):.1e} |"
    )


def main() -> str:
    sizes = [int(x) for x in os.environ.get("ACCURACY_N", "100,1000").split(",")]
    max_dt = float(os.environ["ACCURACY_MAX_DT"]) if os.environ.get("ACCURACY_MAX_DT") else None
    rows = []
    for n in sizes:
        for name, kw in CASES:
            t0 = time.perf_counter()
            ref, new, rel = compare(n, max_dt=max_dt, **kw)
            rows.append(_row(name, n, ref, new, rel))
            print(rows[-1], f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return "\n".join(
        [
            "## The ros2w engine's accuracy across the cases (`benchmarks/bench_accuracy.py`)",
            "",
            f"ros2w at max_dt {max_dt or 100:g} s against Dopri8 at its defaults (native kernel; pure JAX with "
            "tides), climb to GEO + 140 h parked. Differences are relative, over every number of "
            "`Climb.summary()`; the goal is 1e-3.",
            "",
            "| n | case | steps (dopri8 / ros2w) | solve s (dopri8 / ros2w) | largest difference | numbers over 1e-3 | "
            "residual lateral km | residual vertical km | energy balance / drive work |",
            "|---|---|---|---|---|---|---|---|---|",
            *rows,
            "",
        ]
    )


if __name__ == "__main__":
    print(main())
