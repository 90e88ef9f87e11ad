"""--j2 and --tides on the command line: passed to the library, recorded in every output."""

from __future__ import annotations

import json

import numpy as np
import pytest

import tether_jax as tj
from tether_jax.cli import main
from tether_jax.physics.constants import J2_EARTH


def _json(capsys, argv):
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_equilibrium_with_j2_matches_library_and_is_recorded(capsys):
    plain = _json(capsys, ["equilibrium", "--latitude", "25", "--segments", "20"])
    assert plain["perturbations"] == {"j2": None, "tides": None}
    rec = _json(capsys, ["equilibrium", "--latitude", "25", "--segments", "20", "--j2"])
    assert rec["perturbations"]["j2"] == J2_EARTH
    eq = tj.solve_equilibrium(tj.TetherParams(n_segments=20, earth=tj.Earth(j2=J2_EARTH)), 25.0)
    assert rec["droop_angle_deg"] == pytest.approx(float(eq.droop_angle_deg), rel=1e-12)
    assert rec["droop_angle_deg"] != pytest.approx(plain["droop_angle_deg"], rel=1e-6)
    # --j2 VALUE; 0 is the point-mass answer
    zero = _json(capsys, ["equilibrium", "--latitude", "25", "--segments", "20", "--j2", "0"])
    assert zero["droop_angle_deg"] == plain["droop_angle_deg"]


def test_max_latitude_and_modal_record_tides_as_tide_free(capsys):
    rec = _json(
        capsys, ["max-latitude", "--segments", "20", "--j2", "--tides", "--epoch", "2030-01-01T00:00"]
    )
    assert rec["max_latitude_deg"] == pytest.approx(
        float(tj.max_latitude(tj.TetherParams(n_segments=20, earth=tj.Earth(j2=J2_EARTH)))), rel=1e-12
    )
    tides = rec["perturbations"]["tides"]
    assert (
        tides["epoch_utc"] == "2030-01-01T00:00"
        and tides["bodies"] == "moon+sun"
        and "tide-free" in tides["note"]
    )
    modal = _json(
        capsys, ["modal", "--latitude", "20", "--segments", "20", "--modes", "3", "--tides", "moon"]
    )
    plain = _json(capsys, ["modal", "--latitude", "20", "--segments", "20", "--modes", "3"])
    assert modal["perturbations"]["tides"]["bodies"] == "moon"
    assert [m["period_h"] for m in modal["modes"]] == [m["period_h"] for m in plain["modes"]]


def test_simulate_with_tides_records_the_work(capsys, tmp_path):
    out = tmp_path / "run"
    argv = [
        "simulate",
        "--latitude",
        "30",
        "--hours",
        "0.5",
        "--segments",
        "10",
        "--tides",
        "--solver",
        "rk4_fixed",
    ]
    rec = _json(capsys, [*argv, "--fixed-dt", "10", "--out", str(out)])
    assert (
        rec["perturbations"]["tides"]["bodies"] == "moon+sun" and "note" not in rec["perturbations"]["tides"]
    )
    assert rec["jacobi_drift"] < 1e-8  # H(t) - H(0) is the tides' work
    side = json.loads((out / "simulation.json").read_text())
    assert side["inputs"]["perturbations"] == rec["perturbations"]
    with np.load(out / "simulation.npz") as z:
        np.testing.assert_allclose(
            z["energy_J"] - z["energy_J"][0], z["tidal_work_J"], atol=1e-8 * np.max(np.abs(z["energy_J"]))
        )
        assert z["tidal_work_J"][-1] == pytest.approx(rec["tidal_work_J"])


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["equilibrium", "--latitude", "10", "--tides", "--epoch", "March"], "epoch"),
        (["equilibrium", "--latitude", "10", "--tides", "--anchor-longitude", "500"], "longitude_deg"),
        (["equilibrium", "--latitude", "10", "--j2", "nan"], "Earth.j2"),
    ],
)
def test_bad_perturbation_options_exit_2(capsys, argv, needle):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
