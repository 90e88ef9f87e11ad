"""The study's cases: the paper's longest climb (30 deg, 50 m/s) whole, and a short one."""

from __future__ import annotations

import numpy as np

import tether_jax as tj

from . import _internals as I

HOUR = 3600.0
LATITUDE, SPEED = 30.0, 50.0


def setup(n: int, case: str):
    """(params, equilibrium, climber, residual_time) for ``case`` = "full" or "short".

    full: the paper's climb from 0.1 km to the GEO radius, then 140 h parked.
    short: a 2,000 km climb, then 24 h parked.
    """
    p = tj.TetherParams(n_segments=n)
    eq = tj.solve_equilibrium(p, LATITUDE)
    if case == "full":
        return p, eq, I.paper_climber(eq, p, speed=SPEED), 140 * HOUR
    if case == "short":
        prof = tj.SpeedProfile(distance=2.0e6, cruise_speed=SPEED, accel_distance=25e3, decel_time=1000.0)
        return p, eq, tj.Climber(profile=prof), 24 * HOUR
    raise ValueError(f"case = {case!r} is invalid: valid values are 'full', 'short'")


def coupling():
    """The contact model: the default, or ENGINE_PARKING=controller for PI-controller parking."""
    import os

    return I.Coupling(parking=os.environ.get("ENGINE_PARKING", "friction"))


def summary(ts, cw_disp, max_lat, max_vert, vertical, arrival):
    """The climb summary's dynamic numbers from a track (Climb.summary's definitions), km and h."""
    parked = ts >= arrival
    lat = cw_disp[:, 1]
    ver = cw_disp @ vertical
    out = {
        "max_lateral_deflection_km": float(np.max(max_lat)) / 1e3,
        "max_vertical_deflection_km": float(np.max(max_vert)) / 1e3,
        "residual_lateral_amplitude_km": 0.5 * float(np.ptp(lat[parked])) / 1e3,
        "residual_vertical_amplitude_km": 0.5 * float(np.ptp(ver[parked])) / 1e3,
        "residual_lateral_period_h": I.dominant_period(ts[parked], lat[parked]) / HOUR,
        "residual_vertical_period_h": I.dominant_period(ts[parked], ver[parked]) / HOUR,
    }
    return out
