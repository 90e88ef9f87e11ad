"""A batch of climbs on the Rosenbrock-W engine (issue 20, "a batch of climbs"): ``climb_outputs_batch``.

One ``jax.vmap`` of the traced ros2w climb over cases sharing one step plan (made at the middle case;
each case's grid moves with its own events). Independent checks: each member against the same case run
alone on its own plan (the method's own accuracy: the moved grid against the case's own grid, measured
at most 1.3e-4 relative at n = 40 with speeds 40-60 m/s on one tether; asserted at 1e-3), the middle
member against ``tj.climb(solver="ros2w")`` (test_rosw.py's comparison of the two orchestrations), and
the refusal of cases that cross other nodes, before anything is compiled.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import tether_jax as tj
from tether_jax.physics.climber import Climber
from tether_jax.physics.control import SpeedProfile
from tether_jax.simulation.objective import ClimbProblem, climb_outputs
from tether_jax.simulation.objective_batch import climb_outputs_batch

N = 40
RESIDUAL = 6 * 3600.0
SPEEDS = (40.0, 50.0, 60.0)  # the plan's speed and +-20 %
MASSES = (900.0, 1000.0, 1100.0)
AREAS = (5.0e-6, 5.0e-6, 5.5e-6)  # the tether's float leaves batched too (the last case's taper)
KEYS = (
    "residual_rms_lateral",
    "residual_rms_vertical",
    "residual_amplitude_lateral",
    "residual_amplitude_vertical",
    "max_lateral",
)


def _climber(speed, mass, distance=3.0e6):
    profile = SpeedProfile(distance=distance, cruise_speed=speed, accel_distance=25e3)
    return Climber(profile, mass=mass, start_distance=100.0)


def _problem():
    return ClimbProblem(
        latitude_deg=30.0, residual_time=RESIDUAL, to_geo=False, solver="ros2w", max_dt=50.0, saves=181
    )


@pytest.fixture(scope="module")
def batch():
    """Three cases (speed, mass and anchor area differ; the middle one is test_rosw.py's small climb)
    in one compiled batch on the middle case's plan."""
    params = [tj.TetherParams(n_segments=N, anchor_area=a) for a in AREAS]
    climbers = [_climber(v, m) for v, m in zip(SPEEDS, MASSES, strict=True)]
    out = climb_outputs_batch(params, climbers, _problem())
    return params, climbers, out


def _member(out, i):
    return {k: float(np.asarray(getattr(out, k))[i]) for k in KEYS}


def _alone(params, climber):
    o = climb_outputs(params, climber, _problem().planned(params, climber))
    assert bool(o.successful)
    return {k: float(getattr(o, k)) for k in KEYS}


def _far(got, want, rtol):
    """The outputs of ``got`` farther than ``rtol`` (relative) from ``want``'s: (name, got, want)."""
    return [(k, got[k], want[k]) for k in KEYS if abs(got[k] - want[k]) > rtol * abs(want[k])]


def test_batch_shapes_and_success(batch):
    _, climbers, out = batch
    b = len(climbers)
    assert np.asarray(out.residual_rms).shape == (b,)
    assert np.asarray(out.counterweight_lateral).shape == (b, 181)
    assert np.all(np.asarray(out.successful))
    # the trip times are each case's own (the plan's grid moved with them)
    np.testing.assert_allclose(np.asarray(out.trip_time), [float(c.profile.travel_time) for c in climbers])


def test_slowest_member_matches_its_own_plan(batch):
    """The case furthest from the plan's (-20 % speed: every climb step 25 % longer than planned)
    against its own plan, run alone."""
    params, climbers, out = batch
    assert _far(_member(out, 0), _alone(params[0], climbers[0]), 1e-3) == []


@pytest.mark.slow
def test_fastest_member_matches_its_own_plan(batch):
    params, climbers, out = batch
    assert _far(_member(out, 2), _alone(params[2], climbers[2]), 1e-3) == []


def test_middle_member_matches_tj_climb(batch):
    """The plan's own case against tj.climb on the same engine (as test_rosw.py compares them: the
    two orchestrations' grids differ only by tj.climb's chunk ends)."""
    params, climbers, out = batch
    eq = tj.solve_equilibrium(params[1], 30.0)
    ros = tj.climb(
        params[1], eq, climbers[1], residual_time=RESIDUAL, solve=tj.SolveOptions(solver="ros2w", max_dt=50.0)
    )
    s = ros.summary()
    got = _member(out, 1)
    for key, km in (
        ("residual_amplitude_lateral", "residual_lateral_amplitude_km"),
        ("residual_amplitude_vertical", "residual_vertical_amplitude_km"),
    ):
        assert abs(got[key] / 1e3 - s[km]) < 2e-3 * s[km], (key, got[key], s[km])


def test_batch_refuses_cases_that_cross_other_nodes_before_compiling():
    params = tj.TetherParams(n_segments=N)
    climbers = [_climber(50.0, 1000.0), _climber(50.0, 1000.0, distance=1.0e6), _climber(50.0, 1000.0)]
    want = r"case 0 cannot share the plan of case 1: it crosses nodes \[0\], the plan \[\]"
    with pytest.raises(ValueError, match=want) as err:
        climb_outputs_batch(params, [climbers[0], climbers[1]], _problem())
    assert "\n" not in str(err.value)
    plan = _problem().planned(params, climbers[0])
    with pytest.raises(ValueError, match="case 1 cannot share the plan given: it crosses nodes"):
        climb_outputs_batch(params, climbers, plan)
    with pytest.raises(ValueError, match="solver = 'dopri8' is invalid"):
        climb_outputs_batch(params, climbers, dataclasses.replace(_problem(), solver="dopri8"))
    with pytest.raises(ValueError, match="2 params for 3 climbers"):
        climb_outputs_batch([params, params], climbers, plan)
