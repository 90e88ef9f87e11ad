"""Cost of the derivatives (issue 12, item 2): derivative time / forward time at n = 1000.

(a) the equilibrium's outputs (counterweight mass, tether mass, droop angle),
(b) the modal periods (7 slowest modes), (c) the climb over its first 24 h
(:func:`tether_jax.simulation.objective.climb_outputs`, 30 deg, 50 m/s, a 24 h trip
and a 10 min parked window; Tsit5, rtol 1e-8, atol 1 m). For each: the
compiled forward time, one forward-mode direction (``jax.jvp``) and the full
reverse-mode gradient (``jax.grad`` with respect to every float leaf of the
inputs), each the best of a few calls after compilation, all in this process.
Peak memory of the climb's reverse gradient: the maximum resident set size of a
fresh subprocess per horizon (12 h and 24 h trips, same checkpoint counts), less
that of the same subprocess after compiling only.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

N = 1000
HOUR = 3600.0
SPEED = 50.0
PARK = 600.0
CHECKPOINTS = 64


def _best(fn, repeats):
    import jax

    jax.block_until_ready(fn())  # compile
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def _statics():
    import jax
    import jax.numpy as jnp

    import tether_jax as tj

    p = tj.TetherParams(n_segments=N)
    lat = jnp.asarray(30.0)

    def outputs(p, lat):
        eq = tj.solve_equilibrium(p, lat, throw=False)
        return jnp.stack([eq.counterweight_mass, eq.tether_mass, eq.droop_angle_deg])

    fwd = jax.jit(outputs)
    jvp = jax.jit(
        lambda p, lat: jax.jvp(lambda s: outputs(eqxset(p, s), lat), (p.design_stress,), (jnp.asarray(1.0),))
    )
    grad = jax.jit(jax.grad(lambda p, lat: outputs(p, lat)[0], argnums=(0, 1)))
    t = [_best(lambda f=f: f(p, lat), 10) for f in (fwd, jvp, grad)]

    def periods(p, lat):
        return tj.mode_periods(p, lat, 7)

    mfwd = jax.jit(periods)
    mjvp = jax.jit(
        lambda p, lat: jax.jvp(lambda s: periods(eqxset(p, s), lat), (p.design_stress,), (jnp.asarray(1.0),))
    )
    mgrad = jax.jit(jax.grad(lambda p, lat: periods(p, lat)[0], argnums=(0, 1)))
    m = [_best(lambda f=f: f(p, lat), 3) for f in (mfwd, mjvp, mgrad)]
    return t, m


def eqxset(p, stress):
    import equinox as eqx

    return eqx.tree_at(lambda q: q.design_stress, p, stress)


def _climb_case(hours):
    import tether_jax as tj
    from tether_jax.physics.climber import Climber
    from tether_jax.physics.control import SpeedProfile
    from tether_jax.simulation.objective import ClimbProblem

    p = tj.TetherParams(n_segments=N)
    ha = 25e3
    # Travel time = H_f / v + T_a / 2: a trip of ``hours``.
    profile = SpeedProfile(distance=SPEED * (hours * HOUR - 500.0), cruise_speed=SPEED, accel_distance=ha)
    climber = Climber(profile, mass=1000.0)
    kw = dict(latitude_deg=30.0, residual_time=PARK, to_geo=False, solver="tsit5", saves=200)
    return p, climber, ClimbProblem(**kw), ClimbProblem(adjoint="reverse", checkpoints=CHECKPOINTS, **kw)


def _climb():
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from tether_jax.simulation.objective import climb_jvp, climb_outputs, climb_value_and_grad

    p, c, fwd_problem, rev_problem = _climb_case(24.0)
    fwd = jax.jit(lambda p, c: climb_outputs(p, c, fwd_problem).residual_rms)
    zp = jax.tree_util.tree_map(jnp.zeros_like, p)
    dc = eqx.tree_at(lambda d: d.mass, jax.tree_util.tree_map(jnp.zeros_like, c), jnp.asarray(1.0))
    out = jax.block_until_ready(climb_outputs(p, c, fwd_problem))
    t = [
        _best(lambda: fwd(p, c), 1),
        _best(lambda: climb_jvp(p, c, fwd_problem, zp, dc), 1),
        _best(lambda: climb_value_and_grad(p, c, rev_problem), 1),
    ]
    return t, int(out.steps), int(out.switches)


def _memory_child(hours):
    """In a subprocess: compile the reverse gradient, then run it; print max RSS (MB) after each."""
    import resource

    import jax

    from tether_jax.simulation.objective import climb_value_and_grad

    jax.config.update("jax_enable_x64", True)
    p, c, _, rev_problem = _climb_case(hours)
    f = jax.jit(lambda p, c: climb_value_and_grad(p, c, rev_problem))
    compiled = f.lower(p, c).compile()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out, _ = jax.block_until_ready(compiled(p, c))
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"hours": hours, "compiled_mb": before, "peak_mb": after, "steps": int(out.steps)}))


def _memory(hours):
    env = dict(
        os.environ, JAX_ENABLE_X64="1", PYTHONPATH=os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    )
    code = f"import sys; sys.path.insert(0, {os.path.dirname(__file__)!r}); import bench_grad; bench_grad._memory_child({hours})"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=3600)
    if res.returncode != 0:
        return {"hours": hours, "error": res.stderr.strip().splitlines()[-1] if res.stderr else "failed"}
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> str:
    import jax

    jax.config.update("jax_enable_x64", True)
    rows = []
    (t_eq, t_modes) = _statics()
    rows.append(("(a) equilibrium: counterweight mass, tether mass, droop", t_eq))
    rows.append(("(b) modal periods (7 modes)", t_modes))
    print("statics", t_eq, t_modes, flush=True)
    t_climb, steps, switches = _climb()
    rows.append((f"(c) climb, first 24 h ({steps} steps, {switches} node crossings)", t_climb))
    print("climb", t_climb, flush=True)
    mem = [_memory(h) for h in (12.0, 24.0)]
    print("memory", mem, flush=True)
    lines = [
        "## Derivative cost (`benchmarks/bench_grad.py`)",
        "",
        f"n = {N}, 30 deg. Forward: the compiled value; jvp: one forward-mode direction (the design stress; "
        "for the climb the elevator mass); grad: the full reverse-mode gradient (every float leaf of the "
        "inputs). Best of repeated calls after compilation. Goals (issue 12): jvp / forward <= 3, "
        "grad / forward <= 5. The climb: `climb_outputs`, 50 m/s, a 24 h trip plus 10 min parked, Tsit5 "
        f"(diffrax's class), rtol 1e-8, atol 1 m; reverse: RecursiveCheckpointAdjoint({CHECKPOINTS}) per stretch.",
        "",
        "| outputs | forward (s) | jvp (s) | grad (s) | jvp / forward | grad / forward |",
        "|---|---|---|---|---|---|",
    ]
    for name, (f, j, g) in rows:
        lines.append(f"| {name} | {f:.4g} | {j:.4g} | {g:.4g} | {j / f:.2f} | {g / f:.2f} |")
    lines += [
        "",
        "Peak memory of the climb's reverse gradient (max RSS of a fresh process; compiled: after compiling only):",
        "",
        "| trip (h) | steps | compiled (MB) | peak (MB) | peak - compiled (MB) |",
        "|---|---|---|---|---|",
    ]
    for m in mem:
        if "error" in m:
            lines.append(f"| {m['hours']:g} | failed: {m['error']} | | | |")
        else:
            lines.append(
                f"| {m['hours']:g} | {m['steps']} | {m['compiled_mb']:.0f} | {m['peak_mb']:.0f} | "
                f"{m['peak_mb'] - m['compiled_mb']:.0f} |"
            )
    lines += ["", "Machine: 2-core CPU (shared, loaded)."]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
