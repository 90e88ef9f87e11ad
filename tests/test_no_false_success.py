"""No impossible answer as success (issue 18, item 3).

Each test states its rule and checks it by an independent criterion: where a
climber is against the Earth's radius and the tether's ends; a climb's arrival
against its run's end; a residual period against the window that measures it;
a derivative at a point with no equilibrium; a design against its constraint;
an equilibrium against the parameters it was solved for; J2 against the
existence of the synchronous radius.
"""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax._base.outputs import strict_json
from tether_jax.equilibrium.taper import solve_taper
from tether_jax.integrate.diagnosis import StateBoundError
from tether_jax.physics.climber import Climber
from tether_jax.physics.control import SpeedProfile
from tether_jax.simulation.climb_result import Climb
from tether_jax.simulation.climb_setup import ClimbBounds, paper_climber
from tether_jax.simulation.climbing import climb

N = 10
HOUR = 3600.0


@pytest.fixture(scope="module")
def tether20():
    p = tj.TetherParams(n_segments=N)
    return p, tj.solve_equilibrium(p, 20.0)


# ---------------------------------------------------------------- a climber off the tether
@pytest.mark.parametrize("energy_tolerance", [None, 1e-3])
def test_a_descent_below_the_surface_fails_its_chunk(tether20, energy_tolerance):
    """A fast descent to 100 m above the anchor overshoots underground: the run fails, whatever the
    energy tolerance, saying the climber went below the Earth's surface (|r| < Earth.radius)."""
    p, eq = tether20
    start = 1e6
    prof = SpeedProfile(distance=start - 100.0, cruise_speed=1000.0, accel_distance=2e5)
    c = climb(
        p,
        eq,
        Climber(prof, start_distance=start, direction=-1.0),
        residual_time=HOUR,
        chunk_duration=2 * HOUR,
        progress=False,
        throw=False,
        energy_tolerance=energy_tolerance,
    )
    assert c.result != "successful" and "below the Earth's surface" in c.message, c.message
    # No stored track save has the climber underground: the failed chunk is not kept.
    radius = np.linalg.norm(c.track["positions"][:, 0], axis=-1)
    assert np.all(radius >= float(p.earth.radius))
    assert c.summary()["status"] == "not finished" and c.summary()["climb_time_h"] is None
    with pytest.raises(StateBoundError, match="below the Earth's surface"):
        climb(
            p,
            eq,
            Climber(prof, start_distance=start, direction=-1.0),
            residual_time=HOUR,
            chunk_duration=2 * HOUR,
            progress=False,
            energy_tolerance=energy_tolerance,
        )


def _record(pos, cw=None):
    """A one-save chunk record with the climber at ``pos`` (the counterweight at rest unless ``cw``)."""
    pos = np.asarray(pos, float)[None, None]
    return {
        "index": 0,
        "t_start": 0.0,
        "t_end": 1.0,
        "ts": np.array([1.0]),
        "positions": pos,
        "counterweight_displacement": np.zeros((1, 3)) if cw is None else np.asarray(cw, float)[None],
        "energy_balance": np.zeros(1),
        "drive_work": np.zeros((1, 1)),
        "damping_work": np.zeros(1),
        "tidal_work": np.zeros(1),
        "max_lateral": np.zeros(1),
        "max_vertical": np.zeros(1),
        "offset": np.zeros((1, 1)),
    }


def test_the_bounds_refuse_a_climber_past_either_end(tether20):
    """The extent rule on its own: a climber 1 m past the counterweight along the last chord, or 1 m
    below the anchor along the first, breaks the bounds; 1 m inside either end does not."""
    p, eq = tether20
    climbers = paper_climber(eq, p)
    bounds = ClimbBounds.make(p, eq, climbers, None, None)
    pts = np.vstack([np.asarray(eq.anchor)[None], np.asarray(eq.positions)])
    up, down = pts[-1] - pts[-2], pts[1] - pts[0]
    up, down = up / np.linalg.norm(up), down / np.linalg.norm(down)
    assert bounds.check(_record(pts[-1] - up)) is None
    assert bounds.check(_record(pts[0] + 100.0 * down)) is None
    err = bounds.check(_record(pts[-1] + up))
    assert isinstance(err, StateBoundError) and "beyond the counterweight" in str(err)
    # The counterweight's own displacement moves the end with it.
    assert bounds.check(_record(pts[-1] + up, cw=2.0 * up)) is None
    err = bounds.check(_record(pts[0] - down))
    assert isinstance(err, StateBoundError) and ("below" in str(err))


# ---------------------------------------------------------------- a climb that has not arrived
def test_a_climb_cut_short_reports_no_climb_time(tether20):
    """t1 before the arrival: status "not finished", no climb time, no residual numbers (null in JSON)."""
    p, eq = tether20
    climber = paper_climber(eq, p, speed=1000.0, accel_distance=5e5)
    arrival = float(climber.profile.end_time)
    c = climb(p, eq, climber, t1=2 * HOUR, chunk_duration=2 * HOUR, progress=False)
    assert arrival > 4 * HOUR and c.result == "successful" and c.ts[-1] < arrival
    assert not c.finished and np.all(np.isnan(c.climb_times))
    s = c.summary()
    assert s["status"] == "not finished" and s["climb_time_h"] is None
    for key in (
        "residual_lateral_amplitude_km",
        "residual_vertical_amplitude_km",
        "residual_lateral_period_h",
        "residual_vertical_period_h",
    ):
        assert s[key] is None, key
    assert any("has not finished" in n for n in s["notes"])
    assert json.loads(strict_json(s))["climb_time_h"] is None


# ---------------------------------------------------------------- residuals need a window
def _synthetic(ts, lateral, arrival):
    """A Climb whose counterweight moves east by ``lateral`` (its track otherwise still)."""
    t = ts.size
    cw = np.zeros((t, 3))
    cw[:, 1] = lateral
    zeros = np.zeros(t)
    track = {
        "counterweight_displacement": cw,
        "max_lateral": np.abs(lateral),
        "max_vertical": zeros,
        "relative_speed": np.zeros((t, 1)),
        "target_speed": np.zeros((t, 1)),
        "drive_work": np.zeros((t, 1)),
        "damping_work": zeros,
        "energy": zeros,
    }
    return Climb(
        ts=ts,
        track=track,
        snapshot_ts=ts[:1],
        snapshot_nodes=np.array([0]),
        snapshot_reference=np.zeros((1, 3)),
        snapshots=np.zeros((1, 1, 3)),
        anchor=np.zeros(3),
        vertical=np.array([1.0, 0.0, 0.0]),
        start_times=np.array([0.0]),
        arrival_times=np.array([arrival]),
        latitude_deg=0.0,
        final_state=None,
        stats={"steps": 1, "wall_time_s": 0.0},
        result="successful",
    )


@pytest.mark.parametrize("window_h, reported", [(10.0, False), (20.0, False), (45.0, True), (90.0, True)])
def test_a_residual_period_needs_a_window_of_one_period(window_h, reported):
    """A 30 h sinusoid of 2 km after an arrival at 5 h, watched for window_h hours: the period is
    reported (and right) only if the window holds a full period; the amplitude is there whenever
    the window is, flagged as a lower bound when the period is not."""
    arrival, period, amp = 5 * HOUR, 30 * HOUR, 2e3
    ts = np.arange(0.0, arrival + window_h * HOUR + 1.0, 120.0)
    lateral = np.where(ts >= arrival, amp * np.sin(2 * np.pi * (ts - arrival) / period + 0.3), 0.0)
    c = _synthetic(ts, lateral, arrival)
    s = c.summary()
    assert s["residual_window_h"] == pytest.approx(window_h, abs=0.05)
    assert s["residual_lateral_amplitude_km"] is not None
    if reported:
        assert s["residual_lateral_period_h"] == pytest.approx(30.0, rel=1e-3)
        assert s["residual_lateral_amplitude_km"] == pytest.approx(2.0, rel=1e-3)
        assert not any("lateral" in n for n in s["notes"])
    else:
        assert s["residual_lateral_period_h"] is None
        assert math.isnan(c.residual_period("lateral"))
        assert any("shorter than one period" in n and "lateral" in n for n in s["notes"]), s["notes"]
    # Whatever is reported fits in the window that measured it.
    for key in ("residual_lateral_period_h", "residual_vertical_period_h"):
        assert s[key] is None or s[key] <= s["residual_window_h"]


def test_no_window_no_residual():
    """A run that ends at the arrival (residual time 0) has no residual amplitude or period."""
    ts = np.arange(0.0, 5 * HOUR + 1.0, 120.0)
    c = _synthetic(ts, np.sin(ts / 1e4), ts[-1])
    s = c.summary()
    assert s["status"] == "finished" and s["residual_window_h"] == 0.0
    assert s["residual_lateral_amplitude_km"] is None and s["residual_lateral_period_h"] is None
    assert any("no residual window" in n for n in s["notes"])


def test_cli_residual_hours_zero_prints_no_amplitude(tmp_path, capsys):
    """`climb --residual-hours 0`: the amplitudes and periods are null in JSON and n/a in the text."""
    from tether_jax.cli import main

    base = ["climb", "--latitude", "20", "--speed", "1000", "--distance-km", "2000", "--accel-km", "200"]
    base += ["--residual-hours", "0", "--segments", str(N)]
    assert main([*base, "--out", str(tmp_path / "a"), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["status"] == "finished" and record["climb_time_h"] > 0
    assert record["residual_lateral_amplitude_km"] is None and record["residual_vertical_period_h"] is None
    assert main([*base, "--out", str(tmp_path / "b")]) == 0
    text = capsys.readouterr().out
    line = next(ln for ln in text.splitlines() if ln.startswith("residual_lateral_amplitude_km"))
    assert line.split()[-1] == "n/a" and "no residual window" in text


# ---------------------------------------------------------------- derivatives with no equilibrium
def _derivatives(f):
    """One compiled function: f's jit(grad), jacfwd and jvp (only the derivatives are used, so a check
    attached to f's value alone would be dropped)."""

    @jax.jit
    def d(x):
        return {
            "grad": jax.grad(f)(x),
            "jacfwd": jax.jacfwd(f)(x),
            "jvp": jax.jvp(f, (x,), (jnp.ones_like(x),))[1],
        }

    def at(x):
        try:
            return {k: np.asarray(v) for k, v in d(x).items()}
        except Exception as e:  # noqa: BLE001 - raising is an accepted answer
            return {"raised": type(e)}

    return at


def _nan_or_raised(values) -> bool:
    return "raised" in values or all(np.all(np.isnan(v)) for v in values.values())


@pytest.mark.parametrize("throw", [False, True])
def test_no_equilibrium_no_derivative(throw):
    """Beyond the maximum latitude there is no equilibrium: every derivative is NaN or raises; at a
    feasible latitude the same compiled derivatives are finite and agree with a central difference."""
    p = tj.TetherParams(n_segments=N)
    beyond = float(tj.max_latitude(p)) + 3.0

    def f(lat):
        return tj.solve_equilibrium(p, lat, throw=throw).counterweight_mass

    assert not bool(tj.solve_equilibrium(p, beyond, throw=False).feasible)
    d = _derivatives(f)
    bad = d(jnp.asarray(beyond))
    assert _nan_or_raised(bad), bad
    good = d(jnp.asarray(20.0))
    fd = (float(f(20.0 + 1e-4)) - float(f(20.0 - 1e-4))) / 2e-4
    for name, v in good.items():
        assert float(v) == pytest.approx(fd, rel=1e-5), name


def _heavy_top(p, areas):
    """A taper too heavy above GEO to be held (solve_taper finds it infeasible)."""
    s = np.linspace(0.0, 1.0, p.n_segments + 1)
    return jnp.asarray(np.asarray(areas) * (1.0 + 10.0 * s**4))


@pytest.mark.parametrize("throw", [False, True])
def test_no_taper_equilibrium_no_derivative(throw):
    """A taper with no equilibrium: its derivatives in the areas are NaN or raise; the same compiled
    derivatives of a feasible taper are finite."""
    p = tj.TetherParams(n_segments=N)
    areas = tj.solve_equilibrium(p, 20.0).areas
    heavy = _heavy_top(p, areas)
    assert not bool(solve_taper(p, heavy, 20.0, throw=False).feasible)
    assert bool(solve_taper(p, areas, 20.0, throw=False).feasible)

    def f(a):
        return solve_taper(p, a, 20.0, throw=throw).counterweight_mass

    d = _derivatives(f)
    bad = d(heavy)
    assert _nan_or_raised(bad), bad
    good = d(jnp.asarray(areas))
    assert "raised" not in good and all(np.all(np.isfinite(v)) for v in good.values())


# ---------------------------------------------------------------- designs that did not converge
def _taper_result(over, success):
    return {
        "study": "taper",
        "n_segments": 12,
        "latitude_deg": 30.0,
        "objective": "tether + counterweight mass (kg)",
        "objective_initial": 1.0,
        "objective_final": 1.0,
        "objective_resolved": 1.0,
        "iterations": 2,
        "wall_s": 0.0,
        "success": success,
        "message": "Iteration limit reached" if not success else "Optimization terminated successfully",
        "constraints": {"max_stress_over_sigma_max": 1.0 + over, "min_stress_over_sigma_max": 0.5},
    }


def test_the_convergence_rule():
    """Converged iff the optimiser succeeded and no stress exceeds sigma_max by more than 1e-4."""
    from tether_jax.cli.design import convergence

    assert convergence(_taper_result(1e-9, True))["converged"]
    for over, success in ((0.17, True), (0.0, False), (0.17, False)):
        c = convergence(_taper_result(over, success))
        assert not c["converged"] and c["convergence"] != "converged"
    assert "17 % over sigma_max" in convergence(_taper_result(0.17, True))["convergence"]


def test_cli_design_that_did_not_converge_exits_1(monkeypatch, tmp_path, capsys):
    """A design 17 % over its stress limit: the text says NO, stderr says why in one line, exit 1."""
    from tether_jax import design
    from tether_jax.cli import main
    from tether_jax.studies import design_plots

    monkeypatch.setattr(design, "design_taper", lambda *a, **k: _taper_result(0.17, True))
    monkeypatch.setattr(design_plots, "plot_taper", lambda r, path: open(path, "w").close())
    code = main(["design", "taper", "--segments", "12", "--out", str(tmp_path / "d")])
    out, err = capsys.readouterr()
    assert code == 1
    assert "converged           NO: the largest stress is 17 % over sigma_max" in out
    assert err.count("\n") == 1 and "did not converge" in err
    saved = json.loads((tmp_path / "d" / "design.json").read_text())
    assert saved["converged"] is False


# ---------------------------------------------------------------- an equilibrium for other params
@pytest.mark.parametrize(
    "other, field",
    [
        (dict(density=1400.0), "density"),
        (dict(youngs_modulus=200e9), "youngs_modulus"),
        (dict(design_stress=55e9), "design_stress"),
        (dict(length=1.2e8), "length"),
    ],
)
def test_climb_and_simulate_refuse_an_equilibrium_of_other_params(tether20, other, field):
    p, eq = tether20
    q = tj.TetherParams(n_segments=N, **other)
    with pytest.raises(ValueError, match=f"solved for other parameters .*params.{field}"):
        climb(q, eq, progress=False)
    with pytest.raises(ValueError, match=f"solved for other parameters .*params.{field}"):
        tj.simulate(q, eq, t1=10.0, progress=False)
    # Parameters that do not enter the equilibrium may differ.
    from tether_jax.equilibrium.feasibility import params_mismatch

    assert params_mismatch(tj.TetherParams(n_segments=N, damping_time=0.5), eq) is None


# ---------------------------------------------------------------- J2
@pytest.mark.parametrize("j2", [-1e-3, 0.6, float("nan")])
def test_a_j2_outside_an_oblate_body_is_refused(j2):
    """J2 in [0, 1/2]: negative is prolate; above 1/2 no axisymmetric body within R has it."""
    with pytest.raises(ValueError, match="Earth.j2"):
        tj.Earth(j2=j2)


def test_cli_refuses_a_negative_j2(capsys):
    from tether_jax.cli import main

    assert main(["equilibrium", "--latitude", "0", "--segments", str(N), "--j2", "-0.001"]) == 2
    err = capsys.readouterr().err
    assert "Earth.j2 = -0.001 is invalid" in err and err.count("\n") == 1


def test_over_the_range_the_synchronous_radius_solves_its_equation():
    """omega^2 r = mu / r^2 (1 + 1.5 J2 (R / r)^2) to round-off at both ends of the range."""
    for j2 in (0.0, tj.physics.constants.J2_EARTH, 0.5):
        e = tj.Earth(j2=j2)
        r, mu, om, big_r = (float(x) for x in (e.geo_radius, e.mu, e.omega, e.radius))
        assert abs(om**2 * r - mu / r**2 * (1 + 1.5 * j2 * (big_r / r) ** 2)) < 1e-13 * om**2 * r


def test_the_j2_study_says_why_a_row_is_nan():
    """At n = 10 and 30 GPa no equilibrium exists (half a segment outweighs the stress): the maximum
    latitude row is NaN with a reason, and its JSON is strict (null)."""
    from tether_jax.studies.j2 import max_latitude_rows

    (row,) = max_latitude_rows(tj.TetherParams(n_segments=N), stresses=(30e9,))
    assert math.isnan(row["without"]) and row["reason"]
    text = strict_json([row])
    assert "NaN" not in text and json.loads(text)[0]["without"] is None
