"""The paper's climb studies (section IV; Figs. 15-26, Tables 1-2), ours beside the paper's.

* Fig. 15: PI tracking of 50 and 100 m/s with phases 1000 / 3600 / 1000 s.
* Latitude study (Table 1, Figs. 16-22): 50 m/s from 0.1 km to the GEO radius
  at 0, 10, 20, 30 deg, then 140 h parked.
* Speed study (Table 2, Figs. 23-26): 50, 80, 100 m/s at 30 deg.

Each case is one :func:`tether_jax.simulation.climbing.climb`, checkpointed under
``DIR/checkpoints/<case>`` and saved as ``DIR/cases/<case>.npz``: an
interrupted study resumes where it stopped, and a finished case is not rerun.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time

import numpy as np

from ..equilibrium.uniform import solve_equilibrium
from ..integrate.options import RunOptions, SaveOptions, SolveOptions, as_options
from ..physics.climber import Climber
from ..physics.control import SpeedProfile
from ..physics.elevator import Coupling
from ..physics.params import TetherParams
from ..simulation.climb_result import HOUR, Climb
from ..simulation.climb_setup import paper_climber
from ..simulation.climbing import climb
from . import climb_plots as cplots

__all__ = ["Case", "PAPER_CLIMB", "latitude_study", "run_case", "speed_study", "tracking_study"]

LATITUDES = (0.0, 10.0, 20.0, 30.0)
SPEEDS = (50.0, 80.0, 100.0)

#: What the paper prints about its climbs (MODEL.md section 8). Its Tables 1-2
#: are images that the text we have does not carry; the numbers below are the
#: ones its prose gives.
PAPER_CLIMB = {
    "lateral_peak_km_0deg": 0.62,  # "peak of the lateral oscillation ... during the transition" (Fig. 18)
    "end_deflection_km_0deg": 12.0,  # "peak of the deflection at the end ... 0.0065 deg" (Fig. 16)
    "longest_run_h": 343.0,  # "the longest simulation is of the order of 343 h" (Table 1)
    "lateral_growth_80_to_100_km": 25.0,  # Fig. 26a: "increases almost 25 km"
}


@dataclasses.dataclass(frozen=True)
class Case:
    """One climb of the studies: the paper's climber at ``speed`` from 0.1 km to the GEO radius."""

    latitude_deg: float
    speed: float = 50.0
    reaction: bool = True
    parking: str = "friction"
    r_min: float = 2000.0
    atol: float = 1.0

    @property
    def tag(self) -> str:
        tag = f"lat{self.latitude_deg:g}_v{self.speed:g}"
        if not self.reaction:
            tag += "_noreaction"
        if self.parking != "friction":
            tag += f"_{self.parking}"
        if self.r_min != 2000.0:
            tag += f"_rmin{self.r_min:g}"
        if self.atol != 1.0:
            tag += f"_atol{self.atol:g}"
        return tag

    @property
    def label(self) -> str:
        return f"{self.latitude_deg:g} deg, {self.speed:g} m/s" + ("" if self.reaction else ", no reaction")


def run_case(params: TetherParams, case: Case, out, *, log=print, progress=None, **kw) -> Climb:
    """The climb of ``case``, from ``out/cases`` if it is there, else run (and resumable) and saved."""
    out = pathlib.Path(out)
    path = out / "cases" / f"{case.tag}_n{params.n_segments}.npz"
    if path.exists():
        log(f"[climb] {case.tag}: done earlier ({path})")
        return Climb.load(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    eq = solve_equilibrium(params, case.latitude_deg)
    t0 = time.perf_counter()

    def tick(k, record):
        if k % 10 == 0:
            log(f"[climb] {case.tag}: t = {record['t_end'] / HOUR:.0f} h ({time.perf_counter() - t0:.0f} s)")

    c = climb(
        params,
        eq,
        paper_climber(eq, params, speed=case.speed),
        coupling=Coupling(r_min=case.r_min, reaction=case.reaction, parking=case.parking),
        **as_options(
            {
                # the paper's studies on the explicit reference (not "auto"): their table has the
                # speed-tracking transient at node crossings, which ros2w's steps do not resolve
                "solver": "dopri8",
                "atol": case.atol,
                "snapshot_interval": 1800.0,
                "checkpoint_dir": out / "checkpoints" / f"{case.tag}_n{params.n_segments}",
                "progress": progress,
                "on_chunk": tick,
                **kw,
            }
        ),
    )
    c.save(path)
    log(f"[climb] {case.tag}: {c.stats['steps']} steps in {c.stats['wall_time_s']:.0f} s")
    return c


def tracking_study(params: TetherParams, out, log=print) -> dict:
    """Fig. 15: the paper's phases 1000 / 3600 / 1000 s at 50 and 100 m/s, from the anchor, at the equator."""
    eq = solve_equilibrium(params, 0.0)
    cases = {}
    for speed in (50.0, 100.0):
        prof = SpeedProfile(
            distance=speed * 4600.0, cruise_speed=speed, accel_distance=speed * 500.0, decel_time=1000.0
        )
        cases[f"{speed:g} m/s"] = climb(
            params,
            eq,
            Climber(prof),
            residual_time=1000.0,
            solve=SolveOptions(solver="dopri8"),  # Fig. 15 is the tracking transient: the explicit reference
            save=SaveOptions(save_interval=5.0, chunk_duration=7200.0),
            run=RunOptions(progress=False),
        )
        log(
            f"[climb] Fig. 15 at {speed:g} m/s: largest speed error {cases[f'{speed:g} m/s'].speed_error():.3g} m/s"
        )
    return cases


def latitude_study(params: TetherParams, out, log=print, reaction=True) -> dict:
    return {
        c.label: run_case(params, c, out, log=log)
        for c in (Case(lat, reaction=reaction) for lat in LATITUDES)
    }


def speed_study(params: TetherParams, out, log=print, reaction=True) -> dict:
    return {
        c.label: run_case(params, c, out, log=log) for c in (Case(30.0, v, reaction=reaction) for v in SPEEDS)
    }


# ---------------------------------------------------------------- report
def _row(label, c: Climb) -> str:
    s = c.summary()
    bend_l = float(
        np.max(np.abs(cplots.projections(c, "lateral", "line")[1][c.snapshot_ts <= np.max(c.arrival_times)]))
    )
    fmt = lambda key, spec: "n/a" if s[key] is None else format(s[key], spec)  # noqa: E731
    return (
        f"| {label} | {fmt('climb_time_h', '.2f')} | {(c.ts[-1]) / HOUR:.1f} | {s['max_lateral_deflection_km']:.2f} | "
        f"{bend_l / 1e3:.2f} | {s['max_vertical_deflection_km']:.2f} | {fmt('residual_lateral_amplitude_km', '.2f')} | "
        f"{fmt('residual_lateral_period_h', '.1f')} | {fmt('residual_vertical_amplitude_km', '.2f')} | "
        f"{fmt('residual_vertical_period_h', '.1f')} | {s['max_speed_error_m_s']:.2f} | {s['steps']} | {s['wall_s']:.0f} |"
    )


HEADER = [
    "| case | climb time (h) | run (h) | max lateral (km) | max lateral bending (km) | max vertical (km) | "
    "residual lateral (km) | period (h) | residual vertical (km) | period (h) | max speed error (m/s) | steps | "
    "wall (s) |",
    "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
]


def summary_table(cases: dict) -> list[str]:
    """The studies' numbers, one row per case (markdown)."""
    return HEADER + [_row(label, c) for label, c in cases.items()]


def write_json(cases: dict, path) -> None:
    path = pathlib.Path(path)
    path.write_text(json.dumps({label: c.summary() for label, c in cases.items()}, indent=1))
