"""The climbing elevator coupled to the tether: invariants and convergence at small n (issue 10).

The climbs here are short and fast (small n, high speeds) so that the suite
stays quick; the paper's full-size studies are in ``tether-jax reproduce``.
"""

from __future__ import annotations

import numpy as np
import pytest

import tether_jax as tj
from tether_jax.physics.climber import Climber, kink_energy
from tether_jax.physics.control import SpeedProfile
from tether_jax.physics.elevator import Coupling
from tether_jax.simulation.climb_setup import paper_climber
from tether_jax.simulation.climbing import climb

N = 10
HOUR = 3600.0


@pytest.fixture(scope="module")
def tether20():
    p = tj.TetherParams(n_segments=N)
    return p, tj.solve_equilibrium(p, 20.0)


@pytest.fixture(scope="module")
def tether0():
    p = tj.TetherParams(n_segments=N)
    return p, tj.solve_equilibrium(p, 0.0)


def _fast(eq, p, speed=1000.0, **kw):
    """The paper's climber to the GEO radius, faster (a 10 h climb instead of 200 h)."""
    return paper_climber(eq, p, speed=speed, accel_distance=speed * 500.0, **kw)


@pytest.fixture(scope="module")
def fast_climb20(tether20):
    p, eq = tether20
    return climb(p, eq, _fast(eq, p), residual_time=10 * HOUR, progress=False)


def test_a_climb_visits_every_segment_once_in_order(fast_climb20, tether20):
    p, eq = tether20
    c = fast_climb20
    k = np.asarray(c.track["contact"][:, 0]).astype(int)  # a Climb holds jax arrays (issue 19)
    assert np.all(np.diff(k) >= 0), "the contact spring went back during a monotone climb"
    # It reaches the spring where the tether crosses the GEO radius, and every one below it.
    r = np.linalg.norm(np.asarray(eq.positions), axis=1)
    geo_spring = int(np.argmax(r >= float(p.earth.geo_radius)))
    assert set(k) == set(range(geo_spring + 1))
    # The distance along the tether follows the profile (the controller tracks the speed).
    profile = paper_climber(eq, p, speed=1000.0, accel_distance=5e5).profile
    travelled = c.track["distance"][:, 0] - c.track["distance"][0, 0]
    expect = np.asarray([float(profile.travelled(t)) for t in c.ts])
    assert np.max(np.abs(travelled - expect)) < 1e-3 * float(profile.distance)


def test_a_descent_goes_back_through_the_segments(tether20):
    """A climber descending along the reversed profile visits the springs in decreasing order."""
    p, eq = tether20
    start = 30e6
    prof = SpeedProfile(distance=25e6, cruise_speed=1000.0, accel_distance=5e5)
    c = climb(
        p, eq, Climber(prof, start_distance=start, direction=-1.0), residual_time=2 * HOUR, progress=False
    )
    k = np.asarray(c.track["contact"][:, 0]).astype(int)  # a Climb holds jax arrays (issue 19)
    assert np.all(np.diff(k) <= 0) and k[0] > k[-1]
    assert c.track["distance"][-1, 0] == pytest.approx(start - 25e6, rel=1e-3)


def test_two_climbers_share_the_tether(tether20):
    """K = 2: one climbs, one descends along a reversed profile, at the same time, on different springs."""
    p, eq = tether20
    up = Climber(SpeedProfile(distance=8e6, cruise_speed=1000.0, accel_distance=5e5), start_distance=100.0)
    down = Climber(
        SpeedProfile(distance=8e6, cruise_speed=1000.0, accel_distance=5e5),
        start_distance=38e6,
        direction=-1.0,
        mass=500.0,
    )
    c = climb(p, eq, [up, down], residual_time=HOUR, progress=False)
    k = c.track["contact"].astype(int)
    assert np.all(np.diff(k[:, 0]) >= 0) and np.all(np.diff(k[:, 1]) <= 0)
    assert np.all(k[:, 0] < k[:, 1])
    d = c.track["distance"]
    assert d[-1, 0] - d[0, 0] == pytest.approx(8e6, rel=1e-3)
    assert d[0, 1] - d[-1, 1] == pytest.approx(8e6, rel=1e-3)
    # The energy bookkeeping covers both drives.
    work = np.sum(c.track["drive_work"][-1])
    assert np.max(np.abs(c.energy_balance)) < 1e-3 * abs(work)


def _kink_energy(p, eq):
    return kink_energy(p, eq, _fast(eq, p))


def test_energy_bookkeeping_at_the_equator(tether0):
    """No damping: the change of the Jacobi integral of tether + elevator equals the drive's work.

    The drive lifts 1000 kg to GEO (4.8e10 J); the balance closes to the kink
    energy scale (~9e4 J here, 2e-6 of the work).
    """
    p, eq = tether0
    c = climb(p, eq, _fast(eq, p), residual_time=5 * HOUR, progress=False)
    work = c.track["drive_work"][:, 0]
    assert work[-1] > 1e10  # lifting 1000 kg to GEO
    scale = _kink_energy(p, eq)
    print(
        f"energy balance {np.max(np.abs(c.energy_balance)):.3g} J = {np.max(np.abs(c.energy_balance)) / work[-1]:.3g} "
        f"of the work; kink energy {scale:.3g} J"
    )
    assert np.max(np.abs(c.energy_balance)) < scale < 1e-5 * work[-1]


def test_energy_bookkeeping_off_the_equator(fast_climb20, tether20):
    """At 20 deg the weight across the tether kinks it 40 times more; the balance still closes to the kink scale."""
    p, eq = tether20
    c = fast_climb20
    scale = _kink_energy(p, eq)
    print(f"energy balance {np.max(np.abs(c.energy_balance)):.3g} J, kink energy {scale:.3g} J")
    assert np.max(np.abs(c.energy_balance)) < scale


def test_energy_bookkeeping_with_damping(tether0):
    """With Kelvin-Voigt damping the balance includes the (negative) damping work."""
    p = tj.TetherParams(n_segments=N, damping_time=30.0)
    eq = tj.solve_equilibrium(p, 0.0)
    c = climb(p, eq, _fast(eq, p), residual_time=2 * HOUR, progress=False)
    damping = c.track["damping_work"][-1]
    assert damping < -10 * _kink_energy(p, eq)  # the damping's work is resolved, well above the law's error
    assert np.max(np.abs(c.energy_balance)) < _kink_energy(p, eq)


@pytest.mark.parametrize("parking", ["friction", "controller"])
def test_a_parked_elevator_stays_put(tether20, parking):
    """Parked for a simulated day, the elevator slides along the tether by less than 1 m (friction)."""
    p, eq = tether20
    prof = SpeedProfile(distance=1e6, start_time=10 * 86400.0)  # leaves after the run ends
    c = climb(
        p,
        eq,
        Climber(prof, start_distance=5e6),
        coupling=Coupling(parking=parking),
        t1=86400.0,
        progress=False,
    )
    ve = c.track["relative_speed"][:, 0]
    slide = np.concatenate([[0.0], np.cumsum(0.5 * (ve[1:] + ve[:-1]) * np.diff(c.ts))])
    print(f"{parking}: slide over a day {slide[-1]:.3g} m, largest {np.max(np.abs(slide)):.3g} m")
    if parking == "friction":  # the default: the paper's static friction
        assert np.max(np.abs(slide)) < 1.0
    else:  # the paper's soft PI lets the tether's motion slip under it by metres, without running away
        assert np.max(np.abs(slide)) < 50.0


def test_fig15_tracking_at_the_equator(tether0):
    """Fig. 15: PI tracking of 50 and 100 m/s with phases 1000/3600/1000 s, error below 1 % of cruise."""
    p, eq = tether0
    for speed in (50.0, 100.0):
        prof = SpeedProfile(distance=speed * 4600.0, cruise_speed=speed, accel_distance=speed * 500.0)
        c = climb(p, eq, Climber(prof), residual_time=600.0, progress=False)
        assert c.speed_error() < 0.01 * speed


def _residual(p, eq, **kw):
    c = climb(p, eq, _fast(eq, p), residual_time=12 * HOUR, progress=False, **kw)
    return np.array([c.residual_amplitude("lateral"), c.residual_amplitude("vertical")])


def test_results_converge_as_r_min_shrinks(tether20):
    p, eq = tether20
    amps = [_residual(p, eq, coupling=Coupling(r_min=r)) for r in (8000.0, 4000.0, 2000.0, 1000.0)]
    steps = [np.max(np.abs(a - b) / np.abs(b)) for a, b in zip(amps[:-1], amps[1:], strict=True)]
    print("residual amplitudes (km):", [np.round(a / 1e3, 4) for a in amps], "relative changes:", steps)
    assert steps[-1] < steps[0] and steps[-1] < 0.01


def test_results_converge_as_the_tolerance_shrinks(tether20):
    p, eq = tether20
    amps = [_residual(p, eq, atol=a, rtol=r) for a, r in ((10.0, 1e-6), (1.0, 1e-8), (1e-2, 1e-10))]
    steps = [np.max(np.abs(a - b) / np.abs(b)) for a, b in zip(amps[:-1], amps[1:], strict=True)]
    print("relative changes with tolerance:", steps)
    assert steps[-1] < 1e-3


def test_the_reaction_makes_the_tether_carry_the_climber(tether20):
    """With the drive's reaction the counterweight sinks toward the anchor; without it, it does not."""
    p, eq = tether20
    u = np.asarray(eq.positions)[-1] - np.asarray(eq.anchor)
    u /= np.linalg.norm(u)
    sink = {}
    for reaction in (True, False):
        prof = SpeedProfile(distance=2e6, cruise_speed=200.0, accel_distance=1e5)
        c = climb(
            p, eq, Climber(prof), coupling=Coupling(reaction=reaction), residual_time=0.0, progress=False
        )
        sink[reaction] = float(np.mean(c.track["counterweight_displacement"] @ u))
    print("mean displacement of the counterweight toward the anchor's line (m):", sink)
    # Without the reaction the normal force still pulls the tether down; with it
    # the tether also carries the weight along itself and sinks further.
    assert sink[True] < sink[False] < 0 and sink[True] < 2 * sink[False]


def test_parking_modes_give_the_same_residual(tether20):
    """The paper's static friction and the controller holding V = 0 leave the same residual (2 %)."""
    p, eq = tether20
    a = _residual(p, eq, coupling=Coupling(parking="friction"))
    b = _residual(p, eq, coupling=Coupling(parking="controller"))
    assert np.max(np.abs(a - b) / np.abs(a)) < 0.02


def test_checkpoints_resume_bit_for_bit(tether20, tmp_path):
    p, eq = tether20
    cl = _fast(eq, p)
    kw = dict(residual_time=2 * HOUR, progress=False)  # 3 chunks of 4 h
    whole = climb(p, eq, cl, **kw)

    class Stop(Exception):
        pass

    def stop_after_first(k, record):
        if k == 1:
            raise Stop

    with pytest.raises(Stop):
        climb(p, eq, cl, checkpoint_dir=tmp_path, on_chunk=stop_after_first, **kw)
    resumed = climb(p, eq, cl, checkpoint_dir=tmp_path, **kw)
    assert resumed.stats["chunks_done"] == whole.stats["chunks_done"]
    for key in ("counterweight_displacement", "positions", "energy"):
        np.testing.assert_array_equal(resumed.track[key], whole.track[key])


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda eq, p: Climber(SpeedProfile(distance=1e6), start_distance=-5.0), "start_distance"),
        (lambda eq, p: Climber(SpeedProfile(distance=1e6), start_distance=0.0), "start_distance"),
        (lambda eq, p: Climber(SpeedProfile(distance=2e8)), "off the tether"),
        (
            lambda eq, p: Climber(SpeedProfile(distance=1e6), start_distance=5e5, direction=-1.0),
            "off the tether",
        ),
        (lambda eq, p: Climber(SpeedProfile(distance=1e6), mass=0.0), "mass"),
        (lambda eq, p: Climber(SpeedProfile(distance=1e6), direction=0.5), "direction"),
        (lambda eq, p: Climber(SpeedProfile(distance=1e6, cruise_speed=0.0)), "cruise_speed"),
        (lambda eq, p: Climber(SpeedProfile(distance=3e4)), "accel_distance"),
    ],
)
def test_bad_climbs_are_refused_before_compiling(tether20, make, match):
    p, eq = tether20
    with pytest.raises(ValueError, match=match):
        climb(p, eq, make(eq, p), progress=False)


CLIMB_KEYS = {
    "climb_time_h",
    "max_lateral_deflection_km",
    "max_vertical_deflection_km",
    "residual_lateral_amplitude_km",
    "residual_vertical_amplitude_km",
    "residual_lateral_period_h",
    "residual_vertical_period_h",
    "steps",
    "wall_s",
}


def test_cli_climb_json_and_files(tmp_path, capsys):
    """`tether-jax climb --json`: the issue's keys, equal to the library's numbers; the documented files."""
    import json

    from tether_jax.cli import main
    from tether_jax.simulation.climb_result import Climb

    out = tmp_path / "run"
    args = [
        "climb",
        "--latitude",
        "20",
        "--speed",
        "1000",
        "--accel-km",
        "500",
        "--residual-hours",
        "10",
        "--segments",
        str(N),
        "--out",
        str(out),
        "--json",
    ]
    assert main(args) == 0
    record = json.loads(capsys.readouterr().out)
    assert CLIMB_KEYS <= set(record)
    saved = Climb.load(out / "climb.npz")
    assert record["residual_lateral_amplitude_km"] == pytest.approx(saved.residual_amplitude("lateral") / 1e3)
    assert {"climb.json", "response.png", "residual.png", "lateral.png", "vertical.png"} <= {
        p.name for p in out.iterdir()
    }
    # The same folder again is refused (exit 2), not overwritten.
    assert main(args) == 2


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--speed", "0"], "--speed"),
        (["--mass", "-1"], "--mass"),
        (["--latitude", "70"], "beyond the maximum reachable latitude"),
        (["--distance-km", "200000"], "off the tether"),
        (["--accel-km", "30000"], "accel_distance"),
        (["--decel-s", "1e7"], "cruise time"),
    ],
)
def test_cli_climb_refuses_bad_input_in_one_line(tmp_path, capsys, extra, match):
    from tether_jax.cli import main

    args = ["climb", "--latitude", "20", "--segments", str(N), "--out", str(tmp_path / "x"), *extra]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1


def test_tides_do_work_on_a_parked_climber_and_the_tether():
    """With lunisolar tides the energy balance includes their work (tether and climber), integrated alongside."""
    from tether_jax.physics.tides import Tides

    p = tj.TetherParams(n_segments=N, tides=Tides.at("2026-03-20T00:00"))
    eq = tj.solve_equilibrium(p, 0.0)
    prof = SpeedProfile(distance=1e6, start_time=10 * 86400.0)  # parked all along
    # 4 h and Tsit5: the ephemeris inside every stage makes the compilation the cost (Dopri8's 13
    # stages compile in twice Tsit5's time); the tides still do 2e5 J of work by then.
    c = climb(p, eq, Climber(prof, start_distance=5e6), t1=4 * HOUR, progress=False, solver="tsit5")
    assert not c.stats["native"]  # the climb kernel has no tides: the pure-JAX solvers run
    tidal = c.track["tidal_work"]
    assert np.max(np.abs(tidal)) > 1e3  # the tides pump joules in and out
    # Without the tides' work the balance would be off by it; with it, it closes far below.
    assert np.max(np.abs(c.energy_balance)) < 1e-3 * np.max(np.abs(tidal))
