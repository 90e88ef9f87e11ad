"""Every notebook runs end to end at reduced size (SMOKE_TEST=1)."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest

NOTEBOOKS = sorted((pathlib.Path(__file__).parents[1] / "notebooks").glob("*.py"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path):
    root = str(pathlib.Path(__file__).parents[1])  # the checkout, installed or not
    path_env = os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "SMOKE_TEST": "1", "MPLBACKEND": "Agg", "PYTHONPATH": path_env}
    proc = subprocess.run([sys.executable, str(path)], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
