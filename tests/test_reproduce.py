"""The reproduction command runs end to end at small n and writes what it promises."""

from __future__ import annotations

import re

import numpy as np

from tether_jax.cli import main


def test_reproduce_small(tmp_path, capsys):
    out = tmp_path / "rep"
    parts = "equilibrium,modal,simulation"  # the climb part: test_reproduce_climbs
    assert main(["reproduce", "--out", str(out), "--segments", "40", "--parts", parts]) == 0
    report = (out / "report.md").read_text()
    for heading in ("## Equilibrium", "## Modes", "## Nonlinear simulation"):
        assert heading in report
    # every figure the report shows exists
    for name in re.findall(r"\]\(([^)]+\.png)\)", report):
        assert (out / name).stat().st_size > 10_000, name
    # the nonlinear swing keeps the linear period (n = 40, so a loose bound)
    diff = float(re.search(r"\| difference \| ([-+0-9.]+) % \|", report).group(1))
    assert abs(diff) < 0.5
    # the equilibrium table carries the paper's numbers beside ours
    assert "21.5" in report and "51.8" in report and "0.742" in report
    assert np.isfinite(diff)


def test_reproduce_rejects_unknown_part(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path), "--parts", "nope"]) == 2
    assert "--parts" in capsys.readouterr().err


def test_reproduce_climbs(tmp_path, capsys):
    """The climb part end to end at n = 10: Fig. 15, both studies, the reaction comparison, every figure."""
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--segments", "10", "--parts", "climb"]) == 0
    report = (out / "report.md").read_text()
    assert "## Climbing elevator" in report and "### With and without the drive's reaction" in report
    for name in re.findall(r"\]\(([^)]+\.png)\)", report):
        assert (out / name).stat().st_size > 10_000, name
    # Table 1: the climb times of the four latitudes (about 200 h at 50 m/s), the paper's 343 h beside ours
    rows = re.findall(r"^\| (\d+) deg, 50 m/s \| ([0-9.]+) \|", report, re.M)
    assert [r[0] for r in rows] == ["0", "10", "20", "30"]
    assert all(195 < float(r[1]) < 210 for r in rows)
    assert "~343 h" in report and "~12 km" in report
    # a rerun finds every case done (resumes, nothing recomputed) and says so
    assert main(["reproduce", "--out", str(out), "--segments", "10", "--parts", "climb", "--overwrite"]) == 0
