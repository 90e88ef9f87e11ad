"""Sharded sweeps agree with the unsharded computation (4 forced CPU devices)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import tether_jax as tj
from tether_jax.sweep import equilibrium_sweep

SCRIPT = textwrap.dedent(
    """
    import os
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
    import jax, numpy as np
    import tether_jax as tj
    from tether_jax.sweep import equilibrium_sweep
    assert len(jax.devices()) == 4
    p = tj.TetherParams(n_segments=30)
    lats = np.linspace(-45, 45, 7)  # 7 cases on 4 devices: padded
    eqs = equilibrium_sweep(p, lats)
    assert len(eqs.counterweight_mass.sharding.device_set) >= 1
    np.save(os.environ["OUT"], np.asarray(eqs.counterweight_mass))
    """
)


def test_sharded_sweep_matches_loop(tmp_path):
    out = tmp_path / "mc.npy"
    env = {**os.environ, "OUT": str(out)}
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    sharded = np.load(out)
    p = tj.TetherParams(n_segments=30)
    loop = [float(tj.solve_equilibrium(p, lat).counterweight_mass) for lat in np.linspace(-45, 45, 7)]
    np.testing.assert_allclose(sharded, loop, rtol=1e-12)


def test_sweep_keeps_failures_as_values():
    p = tj.TetherParams(n_segments=20)
    eqs = equilibrium_sweep(p, [0.0, 30.0, 85.0])
    assert np.asarray(eqs.feasible).tolist() == [True, True, False]


def test_sweep_rejects_bad_latitudes():
    with pytest.raises(ValueError, match="latitudes_deg"):
        equilibrium_sweep(tj.TetherParams(n_segments=20), [0.0, 120.0])
