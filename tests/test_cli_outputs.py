"""Files only where asked (issue 18, item 2), and a sweep that checks its file can be written (item 1).

The rules (tether_jax._base.outputs.output_dir), for every command that writes files:

* without ``--out`` nothing is written (the working folder stays empty), the
  summary is printed and the text output ends with NOT_SAVED;
* with ``--out`` an existing non-empty folder is refused (exit 2, one line,
  before any work) unless ``--overwrite``, which replaces it as a whole;
  the folder appears only complete (atomic); every input is checked first.
"""

from __future__ import annotations

import json
import os
import sys

import pytest
from helpers import patch_everywhere

from tether_jax._base.outputs import NOT_SAVED
from tether_jax.cli import main

TINY = {
    "simulate": ["simulate", "--latitude", "10", "--segments", "10", "--hours", "0.05", "--chunk-hours", "0.05"],
    "climb": [
        *("climb", "--latitude", "20", "--speed", "1000", "--accel-km", "500"),
        *("--residual-hours", "0.5", "--segments", "10"),
    ],
    "design taper": ["design", "taper", "--segments", "20", "--max-iterations", "25"],  # converges (exit 0)
    "study tides": ["study", "tides", "--segments", "10", "--days", "0.02", "--latitudes", "30"],
    "sweep": ["sweep", "--what", "equilibrium", "--latitudes", "0,30", "--segments", "10"],
}

#: Every command with --out, at its cheapest (the refusal comes before any work).
ALL_WRITERS = {
    **TINY,
    "design period": ["design", "period", "--segments", "10", "--max-iterations", "2"],
    "design climb": ["design", "climb", "--segments", "10"],
    "study j2": ["study", "j2", "--segments", "10"],
    "reproduce": ["reproduce", "--segments", "10", "--parts", "equilibrium"],
}


def _run(capsys, argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("name", list(TINY))
def test_without_out_nothing_is_written(name, tmp_path, monkeypatch, capsys):
    """In an empty working folder, a command without --out leaves it empty and says how to save."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    code, out, err = _run(capsys, TINY[name])
    assert code == 0, err
    assert os.listdir(cwd) == []
    assert os.listdir(tmp_path) == ["cwd"]  # nothing beside it either (checkpoints, .tmp- folders)
    assert out.rstrip().splitlines()[-1] == NOT_SAVED
    code, out, err = _run(capsys, [*TINY[name], "--json"])
    assert code == 0, err
    record = json.loads(out)  # one strict JSON object, no note mixed in
    assert record["out"] is None
    assert os.listdir(cwd) == []


@pytest.mark.parametrize("name", list(ALL_WRITERS))
def test_existing_folder_refused_before_any_work(name, tmp_path, capsys, monkeypatch):
    """Every command: an existing non-empty --out is one line, exit 2, and left as it was."""
    import tether_jax.equilibrium.uniform as equilibrium

    def no_work(*a, **k):
        raise AssertionError("work started before the --out check")

    assert patch_everywhere(monkeypatch, equilibrium, "solve_equilibrium", no_work) > 1
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    code, stdout, err = _run(capsys, [*ALL_WRITERS[name], "--out", out])
    assert code == 2, err
    line = _one_line(err)
    assert "exists and is not empty" in line and "--overwrite" in line
    assert stdout == ""
    assert os.listdir(out) == ["keep.txt"] and sorted(os.listdir(tmp_path)) == ["out"]


@pytest.mark.parametrize("name", ["simulate", "design climb", "sweep"])
def test_overwrite_without_out_is_refused(name, capsys):
    code, _, err = _run(capsys, [*ALL_WRITERS[name], "--overwrite"])
    assert code == 2 and "--overwrite needs --out" in _one_line(err)


def _fake_design_climb(monkeypatch, calls):
    """design climb's optimisation replaced by a stub (its physics has its own tests): the CLI's rules."""
    import tether_jax.design.climb as dc
    import tether_jax.studies.design_plots as design_plots

    def design_climb(n_segments):
        calls.append(n_segments)
        return {
            "n_segments": n_segments,
            "latitude_deg": 30.0,
            "speed_m_s": 50.0,
            "harmonics": 2,
            "mode": "stub",
            "iterations": 1,
            "converged": True,
            "convergence": "converged",
            "wall_s": 0.0,
            "objective_initial": 2.0,
            "objective_final": 1.0,
            "objective_resolved": 1.0,
        }

    monkeypatch.setattr(dc, "design_climb", design_climb)
    monkeypatch.setattr(design_plots, "plot_climb_design", lambda report, path: open(path, "w").close())


def test_design_climb_honours_overwrite_after_design_taper(tmp_path, capsys, monkeypatch):
    """design taper, then design climb in the same folder: refused without --overwrite, replaced with it."""
    out = tmp_path / "design"
    code, _, err = _run(capsys, [*TINY["design taper"], "--out", out])
    assert code == 0, err
    assert sorted(os.listdir(out)) == ["design.json", "taper.png"]
    calls: list = []
    _fake_design_climb(monkeypatch, calls)
    code, _, err = _run(capsys, ["design", "climb", "--segments", "10", "--out", out])
    assert code == 2 and "exists and is not empty" in _one_line(err)
    assert calls == [] and sorted(os.listdir(out)) == ["design.json", "taper.png"]
    code, _, err = _run(capsys, ["design", "climb", "--segments", "10", "--out", out, "--overwrite"])
    assert code == 0, err
    assert calls == [10]
    assert sorted(os.listdir(out)) == ["design_climb.json", "design_climb.png"]  # replaced as a whole
    assert json.loads((out / "design_climb.json").read_text())["n_segments"] == 10
    # and without --out: printed, nothing written
    monkeypatch.chdir(tmp_path)
    code, text, err = _run(capsys, ["design", "climb", "--segments", "10"])
    assert code == 0 and text.rstrip().splitlines()[-1] == NOT_SAVED
    assert sorted(os.listdir(tmp_path)) == ["design"]


def test_study_tides_checks_every_latitude_first(tmp_path, capsys, monkeypatch):
    """A latitude without an equilibrium (70 deg > the 51.5 deg maximum) or a repeated one: exit 2, no work."""
    import tether_jax.studies.tides as st

    def no_work(*a, **k):
        raise AssertionError("a simulation started before every latitude was checked")

    monkeypatch.setattr(st, "run_case", no_work)
    out = tmp_path / "tides"
    base = ["study", "tides", "--segments", "10", "--days", "0.02", "--out", out]
    code, _, err = _run(capsys, [*base, "--latitudes", "0,70"])
    assert code == 2
    line = _one_line(err)
    assert "--latitudes 70" in line and "maximum reachable latitude" in line
    code, _, err = _run(capsys, [*base, "--latitudes", "30,30"])
    assert code == 2 and "repeated" in _one_line(err)
    assert os.listdir(tmp_path) == []


def test_study_output_is_atomic(tmp_path, capsys, monkeypatch):
    """A study that fails half-way leaves no --out folder (its files were in a temporary one)."""
    import tether_jax.studies.j2 as sj

    def half_way(out_dir, *a, **k):
        open(os.path.join(out_dir, "partial.png"), "w").close()
        raise KeyboardInterrupt("interrupted half-way")

    monkeypatch.setattr(sj, "j2_study", half_way)
    code, _, err = _run(capsys, ["study", "j2", "--segments", "10", "--out", tmp_path / "j2"])
    assert code == 1 and "interrupted" in _one_line(err)
    assert os.listdir(tmp_path) == []


def test_study_tides_out_and_resume_beside_it(tmp_path, capsys):
    """--out is complete when it appears; the checkpoints live beside it, and a rerun resumes from them."""
    out = tmp_path / "tides"
    code, stdout, err = _run(capsys, [*TINY["study tides"], "--out", out, "--json"])
    assert code == 0, err
    record = json.loads(stdout)
    assert record["report"] == os.path.join(str(out), "report.md") and os.path.getsize(record["report"]) > 0
    assert "checkpoints" not in os.listdir(out)
    assert sorted(os.listdir(tmp_path)) == ["tides", "tides.checkpoints"]
    first = json.loads((out / "tides_results.json").read_text())
    code, _, err = _run(capsys, [*TINY["study tides"], "--out", out])
    assert code == 2 and "exists and is not empty" in _one_line(err)
    code, _, err = _run(capsys, [*TINY["study tides"], "--out", out, "--overwrite"])
    assert code == 0, err
    again = json.loads((out / "tides_results.json").read_text())
    assert again["cases"][0]["fits"] == first["cases"][0]["fits"]


# ---------------------------------------------------------------- item 1: the sweep's file
def h5netcdf_modules() -> list:
    """The names of h5netcdf's modules in sys.modules."""
    return [k for k in sys.modules if k == "h5netcdf" or k.startswith("h5netcdf.")]


def test_sweep_without_h5py_fails_before_computing(tmp_path, capsys, monkeypatch):
    """h5py missing (as on a fresh install of h5netcdf >= 1.9 without its extra): one line, exit 1, no work."""
    import tether_jax.sweeps as sweeps
    from tether_jax.sweeps.dataset import MissingDependencyError, check_writable

    # h5netcdf decides at its first import whether h5py is there (h5netcdf.core.no_h5py) and keeps
    # that: a first import under the block below would leave every later NetCDF write of this
    # worker failing (seen: the sweep tests after this one, on the same xdist worker). So its
    # modules are set aside for the test and whatever it imports under the block is dropped.
    for name in h5netcdf_modules():
        monkeypatch.delitem(sys.modules, name)  # (restored at teardown)
    monkeypatch.setitem(sys.modules, "h5py", None)  # `import h5py` now raises ImportError
    try:
        with pytest.raises(MissingDependencyError, match=r"h5netcdf\[h5py\]"):
            check_writable(tmp_path / "x.nc")

        def no_work(*a, **k):
            raise AssertionError("the sweep computed before checking that it can write its file")

        monkeypatch.setattr(sweeps, "sweep", no_work)
        code, _, err = _run(capsys, [*TINY["sweep"], "--out", tmp_path / "s"])
    finally:
        for name in h5netcdf_modules():
            del sys.modules[name]
    assert code == 1
    line = _one_line(err)
    assert line.startswith("tether-jax: error: missing dependency:") and "h5py" in line
    assert os.listdir(tmp_path) == []


def test_a_missing_h5py_leaves_later_netcdf_writes_working(tmp_path, capsys, monkeypatch):
    """The test above, run where h5netcdf was never imported (its modules set aside first), leaves
    no h5netcdf behind that believes h5py missing: a fresh import after it sees h5py."""
    for name in h5netcdf_modules():
        monkeypatch.delitem(sys.modules, name)
    (tmp_path / "a").mkdir()
    test_sweep_without_h5py_fails_before_computing(tmp_path / "a", capsys, monkeypatch)
    monkeypatch.delitem(sys.modules, "h5py")  # (the block's None; the real h5py imports again)
    import h5netcdf.core

    from tether_jax.sweeps.dataset import check_writable

    assert not h5netcdf.core.no_h5py
    check_writable(tmp_path / "ok.nc")


def test_check_writable_names_an_unwritable_folder(tmp_path):
    from tether_jax.sweeps.dataset import check_writable

    check_writable(tmp_path / "ok.nc")
    assert os.listdir(tmp_path) == []  # the probe leaves nothing
    with pytest.raises(OSError) as info:
        check_writable(tmp_path / "missing" / "x.nc")
    assert info.value.filename == str(tmp_path / "missing")


def test_reproduce_requires_out(tmp_path, monkeypatch, capsys):
    """reproduce's product is its folder: without --out it is refused (exit 2, naming --out) and the
    working folder stays empty (no default folder appears in it)."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as err:
        main(["reproduce", "--segments", "10", "--parts", "equilibrium"])
    assert err.value.code == 2
    assert "--out" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
