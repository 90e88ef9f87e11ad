"""The perturbation studies run end to end at small n, and their numbers are the library's."""

from __future__ import annotations

import json

import numpy as np
import pytest

import tether_jax as tj
from tether_jax.cli import main
from tether_jax.physics.constants import J2_EARTH
from tether_jax.studies.j2 import j2_study
from tether_jax.studies.tides import components, harmonic_fit, spectrum


def test_harmonic_fit_and_spectrum_recover_known_lines():
    """Two sinusoids 0.6 cycles apart over the record (like K1 and mode 2 over a month) and a third."""
    t = np.arange(0, 30 * 86400.0, 600.0)
    periods = {"a": 23.93, "b": 23.47, "c": 12.42}
    x = (
        5.0
        + 3000 * np.cos(2 * np.pi * t / (23.93 * 3600) + 0.3)
        + 2000 * np.sin(2 * np.pi * t / (23.47 * 3600))
    )
    x += 300 * np.cos(2 * np.pi * t / (12.42 * 3600) - 1.0)
    amps, info = harmonic_fit(t, x, periods)
    assert amps["a"] == pytest.approx(3000, rel=1e-9) and amps["b"] == pytest.approx(2000, rel=1e-9)
    assert amps["c"] == pytest.approx(300, rel=1e-9) and info["mean"] == pytest.approx(5.0, abs=1e-6)
    period, amp = spectrum(t, 300 * np.cos(2 * np.pi * t / (12.42 * 3600)))
    k = np.argmax(amp)
    assert period[k] == pytest.approx(12.42, rel=2e-3) and amp[k] == pytest.approx(300, rel=0.02)


def test_components_of_a_chord():
    """At the equator the chord is x: vertical is z, lateral y, longitudinal x."""
    d = np.array([[1.0, 2.0, 3.0]])
    c = components(np.array([6.4e6, 0, 0]), np.array([1e8, 0, 0]), d)
    assert (c["lateral"][0], c["vertical"][0], c["longitudinal"][0]) == (2.0, 3.0, 1.0)


def test_study_tides_command(tmp_path, capsys):
    out = tmp_path / "tides"
    argv = ["study", "tides", "--segments", "10", "--days", "0.25", "--latitudes", "30", "--out", str(out)]
    assert main([*argv, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["report"].endswith("report.md")
    res = json.loads((out / "tides_results.json").read_text())
    assert [(c["latitude_deg"], c["damping_time_s"]) for c in res["cases"]] == [(30.0, 0.0), (30.0, 20.0)]
    assert res["cases"][0]["jacobi_drift"] < 1e-7  # the energy bookkeeping of the undamped run
    with np.load(out / "counterweight_lat30_eta0.npz") as z:
        assert z["t_s"][-1] == pytest.approx(0.25 * 86400) and np.max(np.abs(z["vertical_m"])) > 1.0
    for name in ("report.md", "fig_tides_response.png", "fig_tides_spectrum.png"):
        assert (out / name).stat().st_size > 0
    # the same folder again is refused; with --overwrite it resumes from the checkpoints
    # (beside --out, in tides.checkpoints): the same numbers
    assert main(argv) == 2
    assert main([*argv, "--overwrite"]) == 0
    again = json.loads((out / "tides_results.json").read_text())
    assert again["cases"][0]["fits"] == res["cases"][0]["fits"]


def test_j2_study_numbers_are_the_library_s(tmp_path):
    # the cases of tests/test_j2.py, whose derivative tests check these numbers against finite differences
    p = tj.TetherParams(n_segments=20)
    j2_study(tmp_path, p, latitudes=(20.0,), stresses=(60e9,), n_modes=3, n_lat=5, log=lambda m: None)
    res = json.loads((tmp_path / "j2_results.json").read_text())
    eq = tj.solve_equilibrium(tj.TetherParams(n_segments=20, earth=tj.Earth(j2=J2_EARTH)), 20.0)
    row = next(r for r in res["equilibrium"] if r["quantity"] == "counterweight_mass_kg")
    assert row["with_j2"] == pytest.approx(float(eq.counterweight_mass), rel=1e-12)
    # the effect is linear in J2: the derivative predicts the difference
    for r in res["equilibrium"] + res["max_latitude"] + res["modes"]:
        diff = r["with_j2"] - r["without"]
        assert diff == pytest.approx(J2_EARTH * r["derivative"], rel=0.02, abs=1e-9 * abs(r["without"]))
    assert (tmp_path / "fig_j2_droop_and_max_latitude.png").stat().st_size > 0
