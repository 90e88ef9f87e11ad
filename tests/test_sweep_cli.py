"""``tether-jax sweep``: the labelled file, the summary JSON and the figures; bad input fails before compiling.

The cases have the shapes of tests/sweep_setup.py's (the compilations are shared with
tests/test_sweep.py, which runs first in one pytest process); the physics of the sweeps is checked there against the
single runs, here the command's output is checked against the library's sweep of the same cases.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import sweep_setup as S

from tether_jax.cli import main
from tether_jax.sweeps import load_sweep


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_equilibrium_sweep_command_writes_the_labelled_file(tmp_path, capsys):
    out = tmp_path / "eq"
    code, stdout, err = _run(
        capsys,
        "sweep",
        "--what",
        "equilibrium",
        "--latitudes",
        "0,30,60",
        "--param",
        "design_stress=50e9,60e9",
        "--segments",
        str(S.EQ_N),
        "--out",
        str(out),
        "--json",
    )
    assert code == 0, err
    record = json.loads(stdout)
    want = S.equilibrium_sweep()
    ds = load_sweep(out / "sweep.nc")
    np.testing.assert_array_equal(ds.counterweight_mass.values, want.counterweight_mass.values)
    assert ds.feasible.values.tolist() == want.feasible.values.tolist()
    assert record["cases"] == 6 and record["feasible"] == int(want.feasible.sum())
    assert record["dims"] == {"latitude_deg": 3, "design_stress": 2}
    row = record["rows"][5]  # C order: latitude 60, 60 GPa (beyond the maximum latitude)
    assert (row["latitude_deg"], row["design_stress"]) == (60.0, 60e9)
    assert not row["feasible"] and "maximum reachable latitude" in row["reason"]
    assert row["counterweight_mass_kg"] is None  # NaN is null in strict JSON
    for name in ("sweep.json", "droop_mass_vs_latitude_deg.png", "droop_mass_vs_design_stress.png"):
        assert os.path.getsize(out / name) > 0, name
    assert json.loads((out / "sweep.json").read_text())["inputs"]["what"] == "equilibrium"


def test_modal_sweep_command_periods(tmp_path, capsys):
    out = tmp_path / "modal"
    code, stdout, err = _run(
        capsys,
        *("sweep", "--what", "modal", "--latitudes", "0,30,60", "--param", "design_stress=50e9,60e9"),
        *("--segments", str(S.MODAL_N), "--modes", str(S.N_MODES), "--out", str(out), "--json"),
    )
    assert code == 0, err
    rows = json.loads(stdout)["rows"]
    want = S.modal_sweep().period_h.values.reshape(6, S.N_MODES)
    for row, periods in zip(rows, want, strict=True):
        np.testing.assert_array_equal(np.array(row["period_h"], float), periods)  # null -> nan
    assert os.path.getsize(out / "periods_vs_latitude_deg.png") > 0


def test_climb_sweep_command_figures(tmp_path, capsys):
    """Five latitudes at 1000 m/s, one beyond the maximum (the shapes of sweep_setup's batch)."""
    out = tmp_path / "climb"
    code, stdout, err = _run(
        capsys,
        *("sweep", "--what", "climb", "--latitudes", "0,10,20,30,70", "--speeds", "1000"),
        *("--segments", str(S.CLIMB_N), "--accel-km", "500", "--hours", "12", "--out", str(out), "--json"),
    )
    assert code == 0, err
    record = json.loads(stdout)
    assert record["dims"] == {"latitude_deg": 5, "speed": 1} and record["feasible"] == 4
    ds = load_sweep(out / "sweep.nc")
    status = ds.climb_status.values[:, 0].astype(str).tolist()
    assert status == ["successful"] * 4 + ["beyond_max_latitude"]
    assert "maximum reachable latitude" in record["rows"][4]["reason"]
    row = record["rows"][3]
    assert (row["latitude_deg"], row["speed"]) == (30.0, 1000.0)
    amp = float(ds.residual_lateral_amplitude.sel(latitude_deg=30.0, speed=1000.0))
    assert amp > 0 and row["residual_lateral_amplitude_km"] == pytest.approx(amp / 1e3, rel=1e-12)
    for axis in ("latitude_deg", "speed"):
        for stem in ("residual", "deflection"):
            assert os.path.getsize(out / f"{stem}_vs_{axis}.png") > 0


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--what", "equilibrium", "--speeds", "50"], "--speeds is invalid with --what equilibrium"),
        (["--what", "equilibrium", "--latitudes", "0,abc"], "--latitudes = '0,abc' is invalid"),
        (["--what", "equilibrium", "--latitudes", "0,95"], "latitude_deg = [0.0, 95.0] is invalid"),
        (
            ["--what", "climb", "--speeds", "50,-5"],
            "speed = [50.0, -5.0] is invalid: valid range is (0, inf)",
        ),
        (["--what", "modal", "--param", "stiffness=1"], "sweep parameter 'stiffness' is unknown"),
        (["--what", "modal", "--param", "mass=1,2"], "no effect on a modal sweep"),
        (["--what", "modal", "--param", "design_stress"], "write NAME=V1,V2"),
        (["--what", "climb", "--speeds", "50", "--param", "speed=60"], "speed is already an axis"),
        (["--what", "modal", "--param", "latitude=5"], "parameter 'latitude_deg' is given twice"),
        (["--what", "modal", "--modes", "0"], "--modes = 0 is invalid"),
        (["--what", "climb", "--mass", "-1"], "--mass = -1.0 is invalid"),
        (["--what", "equilibrium", "--stress", "-1"], "design_stress"),
    ],
)
def test_sweep_command_bad_input(tmp_path, capsys, argv, needle):
    """Exit 2 and one line naming the option, before anything is compiled or written."""
    out = tmp_path / "bad"
    code, stdout, err = _run(capsys, "sweep", *argv, "--segments", "10", "--out", str(out))
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
