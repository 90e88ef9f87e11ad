"""The design studies (tether_jax.design) and `tether-jax design`: tiny n, few iterations.

Each study's optimum is checked against what it must be, computed another way:
the taper against the all-active uniform-stress vertex and the envelope
theorem, the period design against a fresh modal analysis and finite differences.
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

import tether_jax as tj
from tether_jax.cli import main

N_TAPER = 12
N_PERIOD = 20
PERIOD_BOX = dict(length_bounds=(0.5e8, 1.2e8), stress_bounds=(45e9, 70e9))


@pytest.fixture(scope="module")
def taper():
    return tj.design.design_taper(N_TAPER, 30.0, max_iterations=80)


@pytest.fixture(scope="module")
def period():
    return tj.design.design_period(N_PERIOD, 0.0, 130.0, max_iterations=20, **PERIOD_BOX)


def test_facade_exposes_the_three_studies():
    for name in ("design_taper", "design_period", "design_climb"):
        assert callable(getattr(tj.design, name))
    try:
        import tether_jax.design.climb  # noqa: F401
    except ModuleNotFoundError:
        with pytest.raises(NotImplementedError, match="design_climb.py"):
            tj.design.design_climb(n_segments=10, latitude=30.0)


def test_taper_design_reaches_the_uniform_stress_vertex(taper):
    r = taper
    json.dumps(r, allow_nan=False)  # JSON-able as it is
    assert r["objective_final"] < 0.8 * r["objective_initial"]  # the start is the 48 GPa taper
    np.testing.assert_allclose(r["objective_resolved"], r["objective_final"], rtol=1e-12)
    c = r["constraints"]
    assert c["max_stress_over_sigma_max"] <= 1.0 + 1e-8 and c["force_residual"] < 1e-9
    # Every stress constraint is active: the optimum is the uniform-stress taper ...
    assert c["active"] == c["count"] == N_TAPER + 1
    assert r["uniform_stress"]["max_area_deviation"] < 1e-7
    assert abs(r["uniform_stress"]["optimum_over_vertex_minus_1"]) < 1e-10
    # ... and that vertex is a KKT point: every multiplier is positive.
    assert r["uniform_stress"]["multipliers_min_kg"] > 0


def test_taper_multipliers_obey_the_envelope_theorem(taper):
    """sum_j lambda_j = -dM/d(ln sigma_max) of the uniform-stress taper at fixed anchor tension."""
    p = tj.TetherParams(n_segments=N_TAPER)
    tension = float(p.design_stress * p.anchor_area)

    def mass(log_sigma):
        s = 60e9 * float(np.exp(log_sigma))  # a Python float, like the defaults: no recompilation
        eq = tj.solve_equilibrium(dataclasses.replace(p, design_stress=s, anchor_area=tension / s), 30.0)
        return float(eq.tether_mass + eq.counterweight_mass)

    h = 1e-4
    dm = (mass(h) - mass(-h)) / (2 * h)  # central difference of fresh equilibria
    np.testing.assert_allclose(-dm, taper["uniform_stress"]["multipliers_sum_kg"], rtol=1e-6)


def test_taper_design_with_a_parked_climber():
    r = tj.design.design_taper(N_TAPER, 30.0, climber_mass=5000.0, climber_height=1.0e7, max_iterations=80)
    u = r["uniform_stress"]
    # the classical taper overloads the springs above the climber; the optimum carries it
    assert u["classical_max_stress_over_sigma_max"] > 1.0 + 1e-3
    assert r["constraints"]["max_stress_over_sigma_max"] <= 1.0 + 1e-8
    assert u["max_area_deviation"] < 1e-7 and u["multipliers_min_kg"] > 0
    # carrying it costs more mass than the climber's own: below GEO its weight adds tension all the
    # way up, and the taper above grows with it; for a small load the cost is linear in the load
    extra = r["objective_final"] - u["classical_mass"]
    assert extra > 5000.0
    half = tj.design.design_taper(N_TAPER, 30.0, climber_mass=2500.0, climber_height=1.0e7, max_iterations=80)
    np.testing.assert_allclose(extra / (half["objective_final"] - u["classical_mass"]), 2.0, rtol=0.02)
    np.testing.assert_allclose(r["objective_resolved"], r["objective_final"], rtol=1e-12)


def test_period_design_meets_the_target_for_less_mass(period):
    r = period
    json.dumps(r, allow_nan=False)
    assert r["reachable"]
    assert r["objective_final"] < r["objective_initial"]
    c = r["constraints"]
    assert abs(c["period_minus_target_h"]) < 1e-6 * 130.0
    # a fresh equilibrium and modal analysis (not the differentiable path) agree
    np.testing.assert_allclose(c["period_resolved_h"], 130.0, rtol=1e-8)
    np.testing.assert_allclose(r["objective_resolved"], r["objective_final"], rtol=1e-10)
    assert c["length_within_bounds"] and c["stress_within_bounds"]
    # mass falls with the stress everywhere in the box: the design stress sits at its bound
    assert r["design"]["design_stress_pa"] == pytest.approx(70e9, rel=1e-9)
    # the target lies above the shortest reachable period
    assert r["minimum_period"]["period_h"] < 130.0 < r["start"]["periods_h"][0]


def test_period_sensitivities_against_finite_differences(period):
    """The table's dP/dL and dP/dsigma against central differences of fresh modal analyses."""
    d = period["design"]
    params = tj.TetherParams(n_segments=N_PERIOD)
    tension = period["anchor_tension_n"]

    def periods(length, stress):
        p = dataclasses.replace(params, length=length, design_stress=stress, anchor_area=tension / stress)
        return tj.modal_analysis(p, tj.solve_equilibrium(p, 0.0), 7).periods_h

    length, stress = d["length_m"], d["design_stress_pa"]
    hl, hs = 1e-4 * length, 1e-4 * stress
    fd_l = (periods(length + hl, stress) - periods(length - hl, stress)) / (2 * hl) * 1e6
    fd_s = (periods(length, stress + hs) - periods(length, stress - hs)) / (2 * hs) * 1e9
    for k in (0, 1):  # the fundamental and the pinned diurnal mode
        m = period["modes"][k]
        np.testing.assert_allclose(m["dperiod_dlength_h_per_1000km"], fd_l[k], rtol=1e-4)
        np.testing.assert_allclose(m["dperiod_dstress_h_per_gpa"], fd_s[k], rtol=1e-4)
    # mode 2 stays within 2 % over the whole box, near a day: pinned; the fundamental is not
    assert period["modes"][1]["pinned"] and not period["modes"][0]["pinned"]
    assert 22.0 < period["modes"][1]["period_h"] < 24.0


def test_unreachable_period_target_reports_the_shortest():
    r = tj.design.design_period(N_PERIOD, 0.0, 100.0, max_iterations=20, **PERIOD_BOX)
    assert not r["reachable"]
    p_min = r["objective_final"]
    assert p_min < r["objective_initial"] and p_min > 100.0
    np.testing.assert_allclose(r["objective_resolved"], p_min, rtol=1e-8)


@pytest.mark.parametrize(
    "call, needle",
    [
        (lambda: tj.design.design_taper(1), "n_segments = 1 is invalid"),
        (lambda: tj.design.design_taper(10, 95.0), "latitude_deg = 95.0 is invalid"),
        (lambda: tj.design.design_taper(10, climber_mass=-1.0), "climber_mass = -1.0 is invalid"),
        (lambda: tj.design.design_period(10, target_period_h=-5.0), "target_period_h = -5.0 is invalid"),
        (lambda: tj.design.design_period(10, stress_bounds=(70e9, 30e9)), "stress_bounds"),
        (lambda: tj.design.design_period(10, start=(2e8, 60e9)), r"start\[0\]"),
    ],
)
def test_bad_input_is_refused_before_compiling(call, needle):
    with pytest.raises(ValueError, match=needle):
        call()


def test_cli_design_taper_writes_json_and_figure(tmp_path, capsys, taper):
    out = tmp_path / "taper"
    argv = ["design", "taper", "--segments", str(N_TAPER), "--latitude", "30", "--max-iterations", "80"]
    assert main([*argv, "--json", "--out", str(out)]) == 0
    record = json.loads(capsys.readouterr().out)
    for key in (
        "objective_initial",
        "objective_final",
        "objective_resolved",
        "constraints",
        "iterations",
        "wall_s",
    ):
        assert key in record
    assert record["objective_final"] == pytest.approx(taper["objective_final"], rel=1e-12)
    assert sorted(os.listdir(out)) == ["design.json", "taper.png"]
    assert json.loads((out / "design.json").read_text())["objective_resolved"] == record["objective_resolved"]


def test_cli_design_period_human_output(tmp_path, capsys, period):
    out = tmp_path / "period"
    argv = [
        "design",
        "period",
        "--segments",
        str(N_PERIOD),
        "--target-hours",
        "130",
        "--max-iterations",
        "20",
    ]
    argv += ["--length-km", "50000", "120000", "--stress-gpa", "45", "70", "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "objective_resolved" in text and "mode 2" in text and "(pinned)" in text
    assert sorted(os.listdir(out)) == ["design.json", "period.png"]


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["design", "taper", "--segments", "3"], "--segments = 3 is invalid"),
        (["design", "period", "--target-hours", "0"], "--target-hours = 0.0 is invalid"),
        (["design", "period", "--stress-gpa", "70", "30"], "--stress-gpa = 70.0 30.0 is invalid"),
        (["design", "taper", "--climber-height-km", "2e5"], "--climber-height-km"),
    ],
)
def test_cli_bad_input_is_one_line(argv, needle, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err
    assert not (tmp_path / "x").exists()


def test_cli_design_climb_without_part_a(capsys, tmp_path):
    try:
        import tether_jax.design.climb  # noqa: F401

        pytest.skip("tether_jax.design.climb is present: its own tests cover the command")
    except ModuleNotFoundError:
        pass
    assert main(["design", "climb", "--segments", "10", "--out", str(tmp_path / "c")]) == 1
    err = capsys.readouterr().err.strip()
    assert "design climb is not available" in err and "\n" not in err


def _quadratic_climb_design(monkeypatch, target, stale_once=False):
    """design_climb's optimiser, constraints and re-planning on a closed-form objective (no climb):
    J(x) = J0 (1 + |x - target|^2), its exact gradient; the re-simulations stubbed."""
    import types

    import tether_jax.design.climb as dc

    target = np.asarray(target, float)
    calls = []

    def objective(params, climber, problem, x):
        calls.append(np.array(x))
        j = 1e4 * (1.0 + np.sum((x - target) ** 2))
        out = types.SimpleNamespace(successful=True, residual_rms=j, trip_time=7e5, max_lateral=1e5)
        return j, 2e4 * (x - target), out

    stale = iter([stale_once])
    monkeypatch.setattr(dc, "_objective_and_gradient", objective)
    monkeypatch.setattr(dc, "_fresh_plan", lambda params, climber, problem: problem if next(stale, False) else None)
    monkeypatch.setattr(dc, "resimulate_climb", lambda *a, **k: {"residual_rms": 0.0})
    return dc.design_climb(10, resimulate_segments=None), calls


def test_climb_design_finds_an_interior_optimum_and_says_so(monkeypatch):
    """A minimum inside the box and the speed bounds is found (to 1e-4) and reported interior; a
    re-plan continues from the first round's optimum without evaluating x = 0 again."""
    target = [0.3, -0.2, 0.1, 0.05]
    r, calls = _quadratic_climb_design(monkeypatch, target, stale_once=True)
    assert np.allclose(r["sine"] + r["cosine"], target, atol=1e-4)
    assert r["interior"] and not any(r["active"].values())
    assert r["replans"] == 1 and r["rounds"] == 2
    assert sum(1 for x in calls if not np.any(x)) == 1  # x = 0 once, in the first round
    assert 0.25 < r["constraints"]["min_speed_factor"] and r["constraints"]["max_speed_factor"] < 2.0


def test_climb_design_stops_on_the_speed_floor_and_says_so(monkeypatch):
    """A minimum beyond the speed floor along c_1 (m = -sin^2(pi u) cos(4 pi u) c_1: 1 + m reaches
    0.25 at c_1 = -0.75, inside the box): the optimum sits on the floor, reported as such and not
    interior, and is at least as good as that feasible point (the other coefficients may help)."""
    target = np.array([0.0, 0.0, -1.5, 0.0])
    r, _ = _quadratic_climb_design(monkeypatch, target)
    assert r["active"]["speed_floor"] and not r["interior"]
    assert r["constraints"]["min_speed_factor"] == pytest.approx(0.25, abs=2e-3)
    assert r["constraints"]["min_speed_factor"] >= 0.25 - 1e-6
    x = np.array(r["sine"] + r["cosine"])
    assert np.sum((x - target) ** 2) <= np.sum((np.array([0, 0, -0.75, 0]) - target) ** 2) + 1e-6
