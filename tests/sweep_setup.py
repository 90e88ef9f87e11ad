"""The cases of the sweep tests, shared by tests/test_sweep.py and the multi-device worker (sweep_worker.py).

Small (n = 10-20) so that every compilation is cheap; chosen so that each
kind of sweep has an infeasible case (a latitude beyond the maximum) and
a batch size that is not a multiple of 4 devices (padding).
"""

from __future__ import annotations

import tether_jax as tj
from tether_jax.sweeps import CaseList, Grid, sweep_climbs, sweep_equilibria, sweep_modes

HOUR = 3600.0
# The equilibrium and modal sweeps share one grid (and so one compiled equilibrium batch);
# n = 20 and the climbs' n = 10 are those of test_modal and test_climb, whose single-run
# compilations the comparisons here then reuse.
EQ_N = MODAL_N = 20
CLIMB_N = 10
EQ_GRID = MODAL_GRID = Grid(latitude_deg=[0.0, 30.0, 60.0], design_stress=[50e9, 60e9])  # 60 deg: infeasible
N_MODES = 4
# Climbs: three that sit on different springs at the same times (speeds and
# latitudes differ), one too heavy for the tether (it fails on its own), one
# without an equilibrium. 1000 m/s with a 500 km ramp: a 10 h climb.
CLIMB_CASES = CaseList(
    [
        dict(latitude_deg=0.0, speed=1000.0, mass=1000.0),
        dict(latitude_deg=20.0, speed=700.0, mass=1000.0),
        dict(latitude_deg=30.0, speed=1000.0, mass=1000.0),
        dict(latitude_deg=20.0, speed=1000.0, mass=3e6),
        dict(latitude_deg=70.0, speed=1000.0, mass=1000.0),
    ]
)
CLIMB_OPTIONS = dict(accel_distance=5e5, t1=12 * HOUR, progress=False)


def equilibrium_sweep():
    return sweep_equilibria(EQ_GRID, tj.TetherParams(n_segments=EQ_N))


def modal_sweep():
    return sweep_modes(MODAL_GRID, tj.TetherParams(n_segments=MODAL_N), n_modes=N_MODES)


def climb_sweep(**kw):
    return sweep_climbs(CLIMB_CASES, tj.TetherParams(n_segments=CLIMB_N), **{**CLIMB_OPTIONS, **kw})
