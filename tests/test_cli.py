"""The command line: JSON contract, human output, and bad input (exit 2, one line)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import tether_jax as tj
from tether_jax.cli import main

EQ_KEYS = {
    "latitude_deg",
    "droop_angle_deg",
    "counterweight_mass_kg",
    "tether_mass_kg",
    "mass_ratio",
    "top_radius_km",
    "top_z_km",
    "max_area_ratio",
    "max_force_residual_N",
}


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "tether_jax.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_equilibrium_json_matches_library(capsys):
    assert main(["equilibrium", "--latitude", "20", "--segments", "30", "--json"]) == 0
    out = capsys.readouterr().out
    record = json.loads(out)  # one JSON object, nothing else
    assert EQ_KEYS <= set(record)
    eq = tj.solve_equilibrium(tj.TetherParams(n_segments=30), 20.0)
    assert record["mass_ratio"] == pytest.approx(float(eq.mass_ratio), rel=1e-12)
    assert record["top_z_km"] == pytest.approx(float(eq.positions[-1, 2]) / 1e3, rel=1e-12)
    assert record["top_radius_km"] == pytest.approx(np.linalg.norm(eq.positions[-1]) / 1e3, rel=1e-12)
    assert record["max_force_residual_N"] < 1e-9 * 60e9 * 5e-6


def test_equilibrium_human_output(capsys):
    assert main(["equilibrium", "--latitude", "0", "--segments", "20", "--stress", "50e9"]) == 0
    out = capsys.readouterr().out
    assert "droop_angle_deg" in out and "mass_ratio" in out


def test_max_latitude_json(capsys):
    assert main(["max-latitude", "--segments", "30", "--stress", "70e9", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    expected = float(tj.max_latitude(tj.TetherParams(n_segments=30, design_stress=70e9)))
    assert record["max_latitude_deg"] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["equilibrium", "--latitude", "95"], "latitude_deg"),
        (["equilibrium", "--latitude", "80", "--segments", "20"], "maximum reachable latitude"),
        (["equilibrium", "--latitude", "10", "--stress", "-1"], "design_stress"),
        (["max-latitude", "--segments", "1"], "n_segments"),
        (["equilibrium"], "--latitude"),
        (["equilibrium", "--latitude", "abc"], "invalid float"),
    ],
)
def test_bad_input_exit_2_one_line(args, needle):
    proc = run_cli(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""
