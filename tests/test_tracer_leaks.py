"""Representative calls under ``jax_check_tracer_leaks`` (issue 22, item 3), in a fresh process.

The flag is switched on in a subprocess, so no other test in this worker runs
with it. JAX's leak checker raises when a trace ends with one of its tracers
still referenced (by a default, a constant, a cache). Under it, in this order:
a first use of the equilibrium inside ``jax.jit``, the equilibrium, ``jit`` of
an equilibrium output, the maximum latitude, the modal analysis and mode
periods, and an equilibrium sweep (n = 10).

The checker cannot run through some library code (jax 0.10, optimistix 0.1,
diffrax): it reports JAX's own in-flight tracing arguments as leaks and then
fails in its own report (``IndexError`` in ``jax._src.core._why_alive``).
Three lines reproduce it without tether_jax: ``jax.jit`` of an
``optx.root_find`` with ``optx.Bisection``, and ``jax.grad`` of one with
``optx.Newton`` (equinox issue 997). It is the same with a diffrax solve. So ``jax.grad`` of an
equilibrium output, ``jax.jit`` of the maximum latitude, ``tj.simulate``
(60 s) and ``tj.climb`` (a 460 km climb) run with the checker off. They are checked by
an independent criterion: after each call and a garbage collection, no
``jax.core.Tracer`` is alive anywhere in the process.
"""

from __future__ import annotations

import os
import subprocess
import sys

SCRIPT = r"""
import gc
import jax
import numpy as np

jax.config.update("jax_check_tracer_leaks", True)
import tether_jax as tj


def no_live_tracer(what):
    gc.collect()
    live = [type(o).__name__ for o in gc.get_objects() if isinstance(o, jax.core.Tracer)]
    assert not live, f"{what}: {len(live)} live tracers ({live[:3]})"
    print(what, "ok", flush=True)


def eq_mass(s):
    p = tj.TetherParams(n_segments=10, design_stress=s)
    return tj.solve_equilibrium(p, 20.0, throw=False).counterweight_mass


# ---- under the checker
assert np.isfinite(float(jax.jit(eq_mass)(60e9)))  # the first use, inside jit
no_live_tracer("jit first use of the equilibrium")
p = tj.TetherParams(n_segments=10)
eq = tj.solve_equilibrium(p, 20.0)
no_live_tracer("solve_equilibrium")
assert np.isfinite(float(jax.jit(eq_mass)(55e9)))
no_live_tracer("jit of an equilibrium output")
lat = float(tj.max_latitude(p))
assert 20.0 < lat < 90.0
no_live_tracer("max_latitude")
assert np.all(tj.modal_analysis(p, eq, 3).periods_h > 0)
no_live_tracer("modal_analysis")
assert np.all(np.asarray(tj.mode_periods(p, 20.0, n_modes=2)) > 0)
no_live_tracer("mode_periods")
assert bool(np.all(tj.sweep("equilibrium", {"latitude_deg": [0.0, 10.0]}, p)["feasible"].values))
no_live_tracer("sweep")

# ---- where the checker itself fails inside optimistix/diffrax (see the docstring)
jax.config.update("jax_check_tracer_leaks", False)
assert np.isfinite(float(jax.grad(eq_mass)(60e9)))
no_live_tracer("grad of an equilibrium output")
assert np.isfinite(float(jax.jit(lambda s: tj.max_latitude(tj.TetherParams(n_segments=20, design_stress=s)))(50e9)))
no_live_tracer("jit of max_latitude")
sim = tj.simulate(p, tj.solve_equilibrium(p, 0.0), 60.0)
assert np.all(np.isfinite(np.asarray(sim.energy)))
no_live_tracer("simulate")
prof = tj.SpeedProfile(distance=4.6e5, cruise_speed=100.0, accel_distance=5e4)
c = tj.climb(p, eq, tj.Climber(prof), residual_time=60.0, progress=False, solver="tsit5")
assert np.isfinite(c.speed_error())
no_live_tracer("climb")
print("LEAK-FREE")
"""

CHECKED = (
    "jit first use of the equilibrium",
    "solve_equilibrium",
    "jit of an equilibrium output",
    "max_latitude",
    "modal_analysis",
    "mode_periods",
    "sweep",
    "grad of an equilibrium output",
    "jit of max_latitude",
    "simulate",
    "climb",
)


def test_representative_calls_leak_no_tracer():
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=600
    )
    tail = (proc.stdout + proc.stderr)[-3000:]
    assert proc.returncode == 0, tail
    for what in CHECKED:
        assert f"{what} ok" in proc.stdout, tail
    assert proc.stdout.rstrip().endswith("LEAK-FREE"), tail
