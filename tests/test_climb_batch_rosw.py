"""``climb_batch`` on the Rosenbrock-W engine (issue 20: one engine for the single climb and the batch).

Each case of the batch steps on its own plan (its own node crossings, ramps and arrival), its chunk's
steps padded with steps of length 0 to the batch's longest plan. The independent reference is each
case run alone by ``tj.climb(solver="ros2w")`` to the same end time: the same plan, the same field,
so the batch must give the single runs' numbers to rounding (asserted at 1e-9 relative to the scale
of each quantity), with the step counts equal, while the two plans differ in length (so the padding
is exercised) and one case crosses a node (its contact switch and W's border follow it).
"""

from __future__ import annotations

import numpy as np
import pytest

import tether_jax as tj
from tether_jax.physics.climber import Climber
from tether_jax.physics.control import SpeedProfile
from tether_jax.simulation.batch import climb_batch

N = 40
T1 = 3.0e6 / 50.0 + 3600.0  # the longer climb's arrival (about) plus an hour parked
KEYS = ("positions", "velocities", "distance", "relative_speed", "tension", "drive_work", "contact")


def _climber(speed, mass, distance):
    profile = SpeedProfile(distance=distance, cruise_speed=speed, accel_distance=25e3)
    return Climber(profile, mass=mass, start_distance=100.0)


@pytest.fixture(scope="module")
def runs():
    params = [tj.TetherParams(n_segments=N), tj.TetherParams(n_segments=N, anchor_area=5.5e-6)]
    eqs = [tj.solve_equilibrium(params[0], 30.0), tj.solve_equilibrium(params[1], 10.0)]
    climbers = [_climber(50.0, 1000.0, 3.0e6), _climber(60.0, 1100.0, 1.5e6)]
    kw = dict(t1=T1, solve=tj.SolveOptions(solver="ros2w"), run=tj.RunOptions(progress=False))
    batch = climb_batch(params, eqs, climbers, **kw)
    singles = [tj.climb(p, eq, cl, **kw) for p, eq, cl in zip(params, eqs, climbers, strict=True)]
    return batch, singles


def test_each_case_of_a_ros2w_batch_is_its_single_run(runs):
    batch, singles = runs
    assert batch.stats["solver"] == "ros2w" and batch.stats["native"] is False
    assert singles[0].stats["node_crossings"] >= 1  # the contact switch is in the comparison
    steps = [s.stats["steps"] for s in singles]
    assert steps[0] != steps[1]  # different plans: the shorter one is padded in the batch
    for i, single in enumerate(singles):
        case = batch.case(i)
        assert case.stats["solver"] == "ros2w" and case.stats["steps"] == steps[i]
        np.testing.assert_array_equal(case.ts, single.ts)
        for key in KEYS:
            a, b = np.asarray(single.track[key]), np.asarray(case.track[key])
            scale = max(float(np.max(np.abs(a))), 1e-30)
            assert np.max(np.abs(b - a)) <= 1e-9 * scale, (i, key, float(np.max(np.abs(b - a))), scale)
        a, b = np.asarray(single.snapshots), np.asarray(case.snapshots)
        assert np.max(np.abs(b - a)) <= 1e-9 * float(np.max(np.abs(a))), i
        sa, sb = single.summary(), case.summary()
        for key in ("max_lateral_deflection_km", "residual_lateral_amplitude_km"):
            assert abs(sb[key] - sa[key]) <= 1e-9 * abs(sa[key]), (i, key, sa[key], sb[key])


def test_a_ros2w_batch_refuses_what_the_engine_does_not_carry():
    params = tj.TetherParams(n_segments=10)
    eq = tj.solve_equilibrium(params, 0.0)
    one = _climber(50.0, 1000.0, 1.0e6)
    with pytest.raises(ValueError, match="native = True"):
        climb_batch(params, [eq], [one], solve=tj.SolveOptions(solver="ros2w", native=True))


def test_a_ros2w_batch_of_two_climbers_a_case_is_its_single_run():
    """K = 2 climbers a case (one up, one down, starting apart), two cases on their own plans: each
    case's track is its single ros2w run's to rounding, both climbers' rows."""
    params = tj.TetherParams(n_segments=20)
    eq = tj.solve_equilibrium(params, 30.0)
    down = Climber(SpeedProfile(distance=1.0e6, cruise_speed=40.0), mass=800.0, start_distance=2.45e7, direction=-1.0)
    cases = [[_climber(50.0, 1000.0, 1.0e6), down], [_climber(60.0, 900.0, 0.8e6), down]]
    kw = dict(t1=2.6e4, solve=tj.SolveOptions(solver="ros2w"), run=tj.RunOptions(progress=False))
    batch = climb_batch(params, [eq, eq], cases, **kw)
    for i, cl in enumerate(cases):
        single, case = tj.climb(params, eq, cl, **kw), batch.case(i)
        assert case.stats["steps"] == single.stats["steps"]
        for key in KEYS:
            a, b = np.asarray(single.track[key]), np.asarray(case.track[key])
            assert a.shape[-1] == 2 or key in ("positions", "velocities")
            scale = max(float(np.max(np.abs(a))), 1e-30)
            assert np.max(np.abs(b - a)) <= 1e-9 * scale, (i, key, float(np.max(np.abs(b - a))), scale)
