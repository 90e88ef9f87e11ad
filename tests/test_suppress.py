"""Suppression design by gradients (issue 21 items 2-4): tether_jax.design.suppression and ``tether-jax suppress``.

n = 10, a 10 h parked window and ros2w steps of 400 s keep each solve short; one design of all three
means (one compilation) serves the decrease, bounds and gradient tests, and the CLI run in this
process reuses it.
"""

from __future__ import annotations

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.design.suppression import (
    SuppressionBounds,
    damper_springs,
    design_at,
    design_suppression,
    evaluate,
    rebuild_at,
    resimulate_suppression,
    suppression_setup,
)
from tether_jax.physics.anchor import AnchorMotion

N = 10
RESIDUAL_H = 10.0
MAX_DT = 400.0
SMALL = dict(residual_time=RESIDUAL_H * 3600.0, max_dt=MAX_DT)


def _rms(c) -> tuple[float, float]:
    """sqrt(2) x the RMS about the trapezoid mean of a tj.climb's counterweight over its parked window
    (lateral, vertical): the objective's measure, from the simulator's own track."""
    ts = np.asarray(c.ts)
    parked = ts >= float(np.max(np.asarray(c.arrival_times)))
    t = ts[parked]
    out = []
    for x in (np.asarray(c.counterweight_lateral)[parked], np.asarray(c.counterweight_vertical)[parked]):
        span = t[-1] - t[0]
        mean = np.trapezoid(x, t) / span
        out.append(float(np.sqrt(2.0 * np.trapezoid((x - mean) ** 2, t) / span)))
    return out[0], out[1]


@pytest.fixture(scope="module")
def designed():
    params = tj.TetherParams(n_segments=N)
    design = design_suppression("all", params, 30.0, 50.0, iterations=2, **SMALL)
    return params, design


# ---------------------------------------------------------------- inputs (no compilation)
@pytest.mark.parametrize(
    "field, value",
    [
        ("max_anchor_offset", -1.0),
        ("max_anchor_speed", 0.0),
        ("max_trip_increase", -0.1),
        ("max_trip_increase", float("nan")),
        ("max_damper_mass", float("inf")),
    ],
)
def test_bad_bounds_are_one_line_errors(field, value):
    with pytest.raises(ValueError) as err:
        SuppressionBounds(**{field: value})
    text = str(err.value)
    assert "\n" not in text and field in text and "valid range" in text


def test_bad_means_and_iterations_are_refused():
    params = tj.TetherParams(n_segments=N)
    with pytest.raises(ValueError, match="means = 'wind'"):
        design_suppression("wind", params)
    with pytest.raises(ValueError, match="iterations = 0"):
        design_suppression("all", params, iterations=0)


def test_parametrisation_holds_the_bounds_by_construction():
    """Far outside any sensible design (|x| up to 1e3) the anchor stays within D_max and V_max on the
    4001-point grid of AnchorMotion (its constructor checks them) and on 20001 points, the dampers'
    mass below M_max with every c_j >= 0 and only on the chosen springs, the trip time within its
    bound: x's map, not the optimiser, keeps them (tight bounds: 1 km, 0.01 m/s, 50 kg)."""
    params = tj.TetherParams(n_segments=N)
    bounds = SuppressionBounds(max_anchor_offset=1e3, max_anchor_speed=0.01, max_damper_mass=50.0)
    setup = suppression_setup("all", params, bounds=bounds, **SMALL)
    rng = np.random.default_rng(3)
    t0 = float(setup.climber.profile.travel_time)
    for scale in (1e-3, 1.0, 1e3):
        x = scale * rng.standard_normal(sum(setup.sizes))
        k = setup.sizes[0]
        x[:k] = np.clip(x[:k], -1.0, 1.0)  # the profile's box (L-BFGS-B's)
        x[k - 1] = min(abs(x[k - 1]), 1.0)
        x[-3:] = np.abs(x[-3:])  # the dampers' x >= 0
        climber, sup = design_at(jnp.asarray(x), setup)
        a = sup.anchor_motion
        motion = AnchorMotion(
            *(np.asarray(getattr(a, f)) for f in ("east_sine", "east_cosine", "north_sine", "north_cosine")),
            start_time=0.0,
            end_time=float(a.end_time),
            max_offset=bounds.max_anchor_offset,
            max_speed=bounds.max_anchor_speed,
        )  # raises if a bound is broken
        ts = np.linspace(0.0, float(a.end_time), 20001)
        (e, n), (de, dn) = jax.vmap(motion.offsets_and_rates)(jnp.asarray(ts))
        assert float(jnp.max(jnp.maximum(jnp.abs(e), jnp.abs(n)))) <= bounds.max_anchor_offset
        assert float(jnp.max(jnp.hypot(de, dn))) <= bounds.max_anchor_speed
        c = np.asarray(sup.dampers.coefficients)
        assert np.all(c >= 0) and np.all(c[[j for j in range(c.size) if j not in setup.springs]] == 0)
        assert float(sup.dampers.total_mass) < bounds.max_damper_mass
        assert float(climber.profile.travel_time) <= (1 + bounds.max_trip_increase) * t0 * (1 + 1e-12)
        assert np.all(np.abs(np.asarray(climber.profile.sine)) <= bounds.profile_coefficient)
    # with a large z the binding bound is nearly reached (tanh(r) -> 1): the map is not over-timid
    reach = max(
        float(jnp.max(jnp.maximum(jnp.abs(e), jnp.abs(n)))) / bounds.max_anchor_offset,
        float(jnp.max(jnp.hypot(de, dn))) / bounds.max_anchor_speed,
    )
    assert 0.95 < reach <= 1.0, reach


def _plan(times, nodes=(3, 4, 5), steps=100):
    """A NominalPlan with these crossing times and nodes and ``steps`` steps (its other fields unused)."""
    from tether_jax.simulation.rosw_traced import NominalPlan

    return NominalPlan(tuple(nodes), tuple(times), (0, 1, 2), (0,) * steps, (0.0,) * steps, (0,) * steps, (), (), 100.0, 8)


def test_plan_stale_names_each_reason():
    """A plan serves a design with the same crossings up to a 1.5x stretch of any interval between
    them and 10 % more steps; beyond, plan_stale says which (and conflicts come first)."""
    from tether_jax.simulation.rosw_traced import plan_stale

    plan = _plan((1000.0, 2000.0, 3000.0))
    assert plan_stale(plan, plan) is None
    assert plan_stale(plan, _plan((1000.0, 2400.0, 3100.0))) is None  # 1.4x, then 0.5x
    assert "1.60x" in plan_stale(plan, _plan((1000.0, 2600.0, 3300.0)))
    assert "between crossings 1 and 2" in plan_stale(plan, _plan((1000.0, 2000.0, 4000.0)))
    assert "111 steps" in plan_stale(plan, _plan((1000.0, 2000.0, 3000.0), steps=111))
    assert "crosses nodes [3, 4, 6]" in plan_stale(plan, _plan((1000.0, 2000.0, 9000.0), nodes=(3, 4, 6)))


def test_the_trip_time_test_is_against_the_plans_own_design():
    """The stale test's trip time is the one of the design the plan was made at: a design stretched
    8 % is stale for the plan of x = 0, not for a plan made at it (else, after one re-plan, every
    later design would be re-planned again); and x = 0 is then stale for that plan (-7.4 %)."""
    import dataclasses

    from tether_jax.design.suppression import _stale

    setup = suppression_setup("profile", tj.TetherParams(n_segments=N), harmonics=3, **SMALL)
    x = np.zeros(7)
    x[6] = 0.8  # the stretch: 0.8 of the 10 % bound
    climber = design_at(jnp.asarray(x), setup)[0]
    assert _stale(setup, climber, 0.05)[0] == "its trip time moved +8.0 %"
    moved = dataclasses.replace(setup, plan_trip=float(climber.profile.end_time))
    assert _stale(moved, climber, 0.05)[0] is None
    assert _stale(moved, setup.climber, 0.05)[0] == "its trip time moved -7.4 %"


def test_search_replans_where_the_plan_goes_stale_and_goes_on_from_its_best(monkeypatch):
    """design_suppression's search on a closed-form objective (no climb): J = J0 (1 + |x - x*|^2) on
    the profile's 7 variables, the plan declared stale wherever a coefficient exceeds 0.5 before the
    first re-plan. The stale trial is not evaluated on the old plan; the search re-plans there once,
    goes on from its best design so far and still reaches x* (inside the box); the reason is reported."""
    import dataclasses
    import types

    import tether_jax.design.suppression as ds

    target = np.array([0.8, -0.3, 0.0, 0.0, 0.1, 0.0, 0.2])
    calls = []

    def evaluate(x, setup):
        x = np.asarray(x, float)
        calls.append((x, setup.problem.saves))
        j = 1e4 * (1.0 + np.sum((x - target) ** 2))
        out = types.SimpleNamespace(successful=True, residual_rms_lateral=j, residual_rms_vertical=0.0)
        return j, 2e4 * (x - target), out

    def stale(setup, climber, trip_change):
        new = dataclasses.replace(setup.problem, saves=setup.problem.saves + 1)
        first = setup.problem.saves == 300 and float(np.max(np.abs(np.asarray(climber.profile.sine)))) > 0.5 * 0.05
        return ("it stretches an interval 9.99x" if first else None), new

    monkeypatch.setattr(ds, "evaluate", evaluate)
    monkeypatch.setattr(ds, "_stale", stale)
    design = design_suppression("profile", tj.TetherParams(n_segments=N), iterations=30, harmonics=3, **SMALL)
    assert design.replans == 1 and "9.99x" in design.message
    assert np.allclose(design.x, target, atol=1e-4)
    old = [x for x, saves in calls if saves == 300]
    assert all(np.max(np.abs(x[:3])) <= 0.5 for x in old)  # no stale trial on the old plan
    first_new = next(x for x, saves in calls if saves == 301)
    best_old = min(old, key=lambda x: np.sum((x - target) ** 2))
    assert np.array_equal(first_new, best_old)
    # a warm start (x0: a design found elsewhere) starts there, on a plan made there
    calls.clear()
    again = design_suppression("profile", tj.TetherParams(n_segments=N), iterations=30, harmonics=3, x0=target, **SMALL)
    assert np.array_equal(calls[0][0], target) and calls[0][1] == 301 and again.replans == 0
    assert again.objective_initial == pytest.approx(1e4) and np.allclose(again.x, target, atol=1e-6)
    with pytest.raises(ValueError, match="x0 has shape"):
        design_suppression("profile", tj.TetherParams(n_segments=N), x0=np.zeros(3), **SMALL)


def test_a_failed_evaluation_stops_the_search_at_its_best_design(monkeypatch):
    """An evaluation whose climb fails (here: wherever a coefficient exceeds 0.6, the closed-form J of
    the test above elsewhere) ends the search with its best design so far and the reason, not an
    exception that loses the search; a failure at the start is a SimulationError."""
    import types

    import tether_jax.design.suppression as ds
    from tether_jax.integrate.diagnosis import SimulationError

    target = np.array([0.8, -0.3, 0.0, 0.0, 0.1, 0.0, 0.2])
    seen = []

    def evaluate(x, setup):
        x = np.asarray(x, float)
        j = 1e4 * (1.0 + np.sum((x - target) ** 2))
        ok = bool(np.max(np.abs(x[:6])) <= 0.6)
        seen.append((j, ok))
        out = types.SimpleNamespace(successful=ok, residual_rms_lateral=j, residual_rms_vertical=0.0)
        return j, 2e4 * (x - target), out

    monkeypatch.setattr(ds, "evaluate", evaluate)
    monkeypatch.setattr(ds, "_stale", lambda setup, climber, trip_change: (None, setup.problem))
    params = tj.TetherParams(n_segments=N)
    design = design_suppression("profile", params, iterations=30, harmonics=3, **SMALL)
    assert not all(ok for _, ok in seen) and "stopped at evaluation" in design.message and not design.converged
    best = min(j for j, ok in seen if ok)
    assert design.objective_final == pytest.approx(best) and np.max(np.abs(design.x[:6])) <= 0.6
    with pytest.raises(SimulationError, match="climb failed"):
        design_suppression("profile", params, iterations=30, harmonics=3, x0=np.full(7, 0.7), **SMALL)


def test_a_profile_that_backs_over_a_node_is_refused_before_its_climb(monkeypatch):
    """x0 with a large third sine (A = 0.5 v_c T: the climber runs back thousands of km) crosses a
    node twice, which no traced plan carries: a SimulationError naming the node, and no climb run."""
    import tether_jax.design.suppression as ds
    from tether_jax.integrate.diagnosis import SimulationError

    monkeypatch.setattr(ds, "evaluate", lambda *a, **k: pytest.fail("evaluated"))
    x0 = np.zeros(7)
    x0[2] = 1.0
    wide = SuppressionBounds(profile_coefficient=0.5)
    with pytest.raises(SimulationError, match=r"backs the climber over node\(s\) \[\d+"):
        design_suppression("profile", tj.TetherParams(n_segments=N), harmonics=3, bounds=wide, x0=x0, **SMALL)


# ---------------------------------------------------------------- the design
@pytest.mark.slow
def test_design_lowers_the_resimulated_residual(designed):
    """The optimiser lowered its objective, and tj.climb (its own chunked orchestration of the engine)
    agrees: the design's parked swing (RMS amplitude, lateral and vertical in quadrature, from the
    track) is below the paper profile's, and the paper profile's matches the objective's x = 0."""
    params, design = designed
    assert design.objective_final < design.objective_initial
    assert design.iterations >= 1 and len(design.history) >= 2
    before = resimulate_suppression(design, params, with_design=False)
    after = resimulate_suppression(design, params)
    j0, j1 = np.hypot(*_rms(before)), np.hypot(*_rms(after))
    assert abs(j0 - design.objective_initial) < 0.02 * design.objective_initial, (j0, design.objective_initial)
    assert j1 < j0, (j1, j0)
    assert abs(j1 - design.objective_final) < 0.02 * design.objective_initial, (j1, design.objective_final)


@pytest.mark.slow
def test_design_keeps_its_bounds(designed):
    """The result's anchor (20001 points), trip time and damper mass within the default bounds."""
    _, design = designed
    b = design.bounds
    a = design.suppression.anchor_motion
    ts = jnp.linspace(0.0, float(a.end_time), 20001)
    (e, n), (de, dn) = jax.vmap(a.offsets_and_rates)(ts)
    offset, speed = float(jnp.max(jnp.maximum(jnp.abs(e), jnp.abs(n)))), float(jnp.max(jnp.hypot(de, dn)))
    assert offset <= b.max_anchor_offset and speed <= b.max_anchor_speed
    assert abs(offset - design.checks["anchor_max_offset_m"]) <= 1e-3 * b.max_anchor_offset
    trip0 = float(design.setup.climber.profile.travel_time)
    assert float(design.climber.profile.travel_time) <= (1 + b.max_trip_increase) * trip0 * (1 + 1e-12)
    d = design.suppression.dampers
    mass = float(d.mass_per_coefficient) * float(np.sum(np.asarray(d.coefficients)))
    assert np.all(np.asarray(d.coefficients) >= 0) and mass <= b.max_damper_mass
    assert all(design.checks[k] for k in ("trip_within_bound", "anchor_within_bounds", "damper_mass_within_bound"))


@pytest.mark.slow
def test_gradient_matches_central_differences(designed):
    """d residual_rms / dx by jax.value_and_grad against a central difference, one coefficient of each means
    (the profile's first sine and its trip-time stretch, the anchor's first east sine, the damper on
    spring 0) at a generic point."""
    _, design = designed
    setup = design.setup
    x = np.full(sum(setup.sizes), 0.05)
    _, g, _ = evaluate(x, setup)
    p, a = setup.sizes[0], setup.sizes[1]
    for i, h in ((0, 1e-3), (p - 1, 1e-3), (p, 1e-3), (p + a, 1e-3)):
        up, down = x.copy(), x.copy()
        up[i] += h
        down[i] -= h
        fd = (evaluate(up, setup)[0] - evaluate(down, setup)[0]) / (2 * h)
        # The engine's derivative holds W constant (ROS2 with the same W on the sensitivity
        # equations, order 2: docs/climb.md), so it matches the discrete map's central difference
        # to the method's accuracy at these 400 s steps (measured: 0.5 % for the damper on
        # spring 0), not to round-off.
        assert abs(g[i] - fd) < 1e-2 * abs(fd) + 1e-6 * abs(g).max(), (i, g[i], fd)


# ---------------------------------------------------------------- the CLI
def test_cli_bad_bounds_exit_2_with_one_line(tmp_path, monkeypatch, capsys):
    """Each bad bound: exit 2, one line naming the option, nothing on stdout or on disk; the first as
    a real process (its exit status), the others in this process (main's return, the same path)."""
    from tether_jax.cli import main

    r = subprocess.run(
        [sys.executable, "-m", "tether_jax.cli", "suppress", "all", "--max-anchor-km", "-1", "--no-compile-cache"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert r.returncode == 2 and r.stdout == "", r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "--max-anchor-km" in r.stderr, r.stderr
    monkeypatch.chdir(tmp_path)
    for option, value in (
        ("--max-anchor-speed", "0"),
        ("--max-trip-increase", "1.5"),
        ("--max-profile-coefficient", "-0.1"),
        ("--iterations", "0"),
        ("--segments", "3"),
        ("--resimulate-segments", "6000"),
    ):
        assert main(["suppress", "all", option, value, "--no-compile-cache"]) == 2, option
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and option in lines[0], (option, captured.err)
        assert captured.out == ""
    assert list(tmp_path.iterdir()) == []


CLI_SMALL = [
    "--segments", str(N), "--residual-hours", str(RESIDUAL_H), "--max-dt", str(MAX_DT), "--iterations", "1",
    "--no-compile-cache",
]  # fmt: skip


@pytest.mark.slow
def test_cli_json_fields_and_nothing_written_without_out(designed, tmp_path, monkeypatch, capsys):
    from tether_jax.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["suppress", "all", *CLI_SMALL, "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    for key in (
        "residual_lateral_initial_km",
        "residual_lateral_final_km",
        "residual_vertical_initial_km",
        "residual_vertical_final_km",
        "trip_time_h",
        "anchor_max_offset_km",
        "anchor_max_speed_m_s",
        "damper_mass_kg",
        "harvested_energy_J",
        "drive_work_J",
        "iterations",
        "wall_s",
    ):
        assert key in record and record[key] is not None, key
    assert record["out"] is None and record["bounds_held"]
    assert record["anchor_max_offset_km"] <= 10.0 and record["anchor_max_speed_m_s"] <= 2.0
    assert record["harvested_energy_J"] >= 0.0
    assert list(tmp_path.iterdir()) == []


def test_a_design_rebuilt_at_another_n_is_the_same_motion(designed):
    """rebuild_at (the re-simulation at a finer n): the profile's coefficients, stretch and trip time,
    the anchor's coefficients and window and the dampers' coefficients equal the design's; the
    dampers sit on the springs at the same places (the anchor's, the GEO radius's, the last one),
    which at n = 20 are other indices; at the design's own n it is the design itself."""
    params, design = designed
    fine = tj.TetherParams(n_segments=2 * N)
    climber, supp = rebuild_at(design, fine)
    p0, p1 = design.climber.profile, climber.profile
    for name in ("sine", "cosine", "stretch", "cruise_speed"):
        assert np.allclose(np.asarray(getattr(p1, name)), np.asarray(getattr(p0, name)), rtol=1e-12, atol=0)
    # the trip to GEO at each n's own equilibrium: the same to the tether's discretisation
    assert float(p1.end_time) == pytest.approx(float(p0.end_time), rel=1e-3)
    a0, a1 = design.suppression.anchor_motion, supp.anchor_motion
    for name in ("east_sine", "east_cosine", "north_sine", "north_cosine"):
        assert np.array_equal(np.asarray(getattr(a1, name)), np.asarray(getattr(a0, name)))
    assert float(a1.end_time) == pytest.approx(float(p1.end_time), rel=1e-12)
    c0, c1 = np.asarray(design.suppression.dampers.coefficients), np.asarray(supp.dampers.coefficients)
    springs = damper_springs(tj.solve_equilibrium(fine, 30.0).positions, float(fine.earth.geo_radius))
    assert c1.shape == (c0.shape[0] + N,) and springs[0] == 0 and springs[-1] == c1.shape[0] - 1
    assert springs != design.setup.springs  # other indices at the finer n
    assert np.allclose(c1[list(springs)], c0[list(design.setup.springs)], rtol=1e-12, atol=0)
    assert np.count_nonzero(c1) == np.count_nonzero(c0)
    same, _ = rebuild_at(design, params)
    assert np.array_equal(np.asarray(same.profile.sine), np.asarray(p0.sine))


@pytest.mark.slow
def test_cli_keeps_the_design_when_its_resimulation_fails(designed, tmp_path, monkeypatch, capsys):
    """A re-simulation that fails (SimulationError: exit 1, one line) after the design: --out still
    holds suppress.json with the design's x and the failure, and nothing else."""
    import tether_jax.design.suppression as ds
    from tether_jax.cli import main
    from tether_jax.integrate.diagnosis import SimulationError

    _, design = designed

    def fail(*args, **kwargs):
        raise SimulationError("the climb's energy balance reached 2e7 J by t = 830 s")

    monkeypatch.setattr(ds, "design_suppression", lambda *a, **k: design)
    monkeypatch.setattr(ds, "resimulate_suppression", fail)
    out = tmp_path / "o"
    assert main(["suppress", "all", *CLI_SMALL, "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "simulation failed" in err[0] and "2e7 J" in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["suppress.json"]
    saved = json.loads((out / "suppress.json").read_text())
    assert np.allclose(saved["x"], design.x) and "2e7 J" in saved["resimulation_failed"]


def test_cli_trade_and_start_bad_input_exit_2_with_one_line(tmp_path, capsys):
    """--trade's bound and values, its --out, --checkpoint without it, and --start's file are checked
    before any work (exit 2, one line naming the option); nothing is written."""
    from tether_jax.cli import main

    stored = tmp_path / "x.json"
    stored.write_text(json.dumps({"x": [0.0] * 7, "means": "profile", "harmonics": 3}))
    out = str(tmp_path / "o")
    for argv, needle in (
        (["--trade", "max-anchor-km=1,3", "--json"], "needs --out"),
        (["--trade", "wind=1,2", "--out", out], "BOUND must be one of"),
        (["--trade", "max-anchor-km=1,1", "--out", out], "distinct numbers"),
        (["--trade", "max-anchor-km=3,-1", "--out", out], "--max-anchor-km = -1.0"),
        (["--trade", "max-trip-increase=0.1,2", "--out", out], "--max-trip-increase"),
        (["--checkpoint", str(tmp_path / "c")], "--checkpoint is for --trade"),
        (["--start", str(tmp_path / "none.json")], "not a readable suppress.json"),
        (["--start", str(stored)], "its design is profile with --harmonics 3"),
    ):
        assert main(["suppress", "all", *argv]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and needle in err, (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json"]


@pytest.mark.slow
def test_cli_trade_runs_one_design_per_bound_and_resumes_from_its_checkpoint(designed, tmp_path, monkeypatch, capsys):
    """--trade max-damper-kg=50,200: one design per value, each with that bound (and the others the
    defaults), re-simulated by tj.climb; trade.json has a row per value and trade.png is drawn. Rerun
    with the same --checkpoint, no design is made again and the rows are the same; a changed setting
    (--iterations) is not served by the checkpoint."""
    import tether_jax.design.suppression as ds
    from tether_jax.cli import main

    _, design = designed
    bounds = []

    def stub(*args, **kwargs):
        bounds.append(kwargs["bounds"])
        return design

    monkeypatch.setattr(ds, "design_suppression", stub)
    ck, argv = str(tmp_path / "ck"), ["suppress", "all", *CLI_SMALL, "--trade", "max-damper-kg=50,200", "--json"]
    assert main([*argv, "--checkpoint", ck, "--out", str(tmp_path / "a")]) == 0
    first = json.loads(capsys.readouterr().out)
    assert [b.max_damper_mass for b in bounds] == [50.0, 200.0]
    assert all(b.max_anchor_offset == 1e4 and b.max_trip_increase == 0.1 for b in bounds)
    saved = json.loads((tmp_path / "a" / "trade.json").read_text())
    assert [r["max-damper-kg"] for r in saved["points"]] == [50.0, 200.0] and (tmp_path / "a" / "trade.png").exists()
    for r in first["points"]:
        assert r["residual_lateral_final_km"] < r["residual_lateral_initial_km"]
    monkeypatch.setattr(ds, "design_suppression", lambda *a, **k: pytest.fail("made a design again"))
    assert main([*argv, "--checkpoint", ck, "--out", str(tmp_path / "b")]) == 0
    again = json.loads(capsys.readouterr().out)
    assert [{k: v for k, v in r.items() if k != "wall_s"} for r in again["points"]] == [
        {k: v for k, v in r.items() if k != "wall_s"} for r in first["points"]
    ]
    monkeypatch.setattr(ds, "design_suppression", stub)
    argv[argv.index("--iterations") + 1] = "2"
    assert main([*argv, "--checkpoint", ck, "--out", str(tmp_path / "c")]) == 0
    assert len(bounds) == 4
