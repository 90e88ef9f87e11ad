"""The native climb kernel (C++, XLA FFI) against the pure-JAX climb step, stage by stage, and a whole climb.

The kernel repeats the climb's vector field (tether, coupling, drive and
parking): on the same state every stage must equal the pure-JAX one to
round-off, before the start, climbing and parked, in every coupling mode.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.integrate import methods as integrate
from tether_jax.integrate import state as st
from tether_jax.native import kernel as native
from tether_jax.physics.climber import ClimbArgs
from tether_jax.physics.dynamics import make_reference

needs_native = pytest.mark.skipif(
    not native.available(), reason=f"native kernel: {native.unavailable_reason()}"
)


# ---------------------------------------------------------------- the climb kernel
def _climb_problem(parking="friction", reaction=True, damping_time=0.0, n_climbers=1, j2=None, seed=3):
    """A perturbed climb state at n = 12 and the solver's (component-major) args."""
    import equinox as eqx

    from tether_jax.physics.climber import Climber, climb_geometry, stack_climbers
    from tether_jax.physics.control import SpeedProfile
    from tether_jax.physics.elevator import Coupling
    from tether_jax.simulation.climb_setup import initial_climb_state

    earth = tj.Earth() if j2 is None else tj.Earth(j2=j2)
    p = tj.TetherParams(n_segments=12, damping_time=damping_time, earth=earth)
    eq = tj.solve_equilibrium(p, 30.0)
    starts = [3.3e6, 41.7e6][:n_climbers]
    climbers = stack_climbers(
        [
            Climber(
                SpeedProfile(distance=2e7, cruise_speed=300.0, accel_distance=3e5, start_time=500.0),
                start_distance=s,
                mass=800.0 + 400.0 * i,
                direction=1.0 if i == 0 else -1.0,
            )
            for i, s in enumerate(starts)
        ]
    )
    coupling = Coupling(r_min=1500.0, reaction=reaction, parking=parking)
    y = initial_climb_state(p, eq, climbers, coupling)
    rng = np.random.default_rng(seed)
    n_nodes = p.n_segments + 1
    y = eqx.tree_at(
        lambda s: (s.tether.displacements, s.tether.velocities),
        y,
        (
            jnp.asarray(rng.normal(scale=200.0, size=(n_nodes, 3))),
            jnp.asarray(rng.normal(scale=0.3, size=(n_nodes, 3))),
        ),
    )
    y = eqx.tree_at(
        lambda s: (s.elevator.positions, s.elevator.velocities, s.elevator.integral),
        y,
        (
            y.elevator.positions + jnp.asarray(rng.normal(scale=30.0, size=(n_climbers, 3))),
            jnp.asarray(rng.normal(scale=5.0, size=(n_climbers, 3))),
            jnp.asarray(rng.normal(scale=3.0, size=n_climbers)),
        ),
    )
    system = eq.system(p)
    reference = make_reference(system, eq.positions)
    args = ClimbArgs(system, reference, climb_geometry(eq), climbers, coupling).component_major()
    flat, unpack = st.pack(y)
    return flat, unpack, args


@needs_native
@pytest.mark.parametrize(
    "case",
    [
        dict(),
        dict(parking="controller"),
        dict(reaction=False),
        dict(damping_time=20.0),
        dict(n_climbers=2),
        dict(j2=1.08263e-3, parking="controller"),
    ],
    ids=["friction", "controller", "no-reaction", "damped", "two-climbers", "j2"],
)
def test_climb_kernel_step_matches_pure_jax(case):
    """Every stage of the climb kernel equals the pure-JAX climb step: before the start, moving, parked."""
    from tether_jax.physics.climber import climb_field

    flat, unpack, args = _climb_problem(**case)
    vf = lambda t, y, a: st.flat_rows(climb_field(t, unpack(y), a, axis=0)[0])  # noqa: E731
    # Dopri8's 13 stages once; the other cases check the climb field with RK4's 4 (the
    # free tether's tests cover the stage combinations of every tableau).
    tab = integrate.SOLVERS["dopri8" if not case else "rk4_fixed"].tableau
    for t0 in (100.0, 2000.0, 9.0e4):  # parked before the start, climbing, arrived
        f0 = vf(t0, flat, args)
        nat = native._stages_native_climb(tab, t0, flat, f0, 1.7, False, args)
        ref = native._stages_jax(tab, vf, t0, flat, f0, 1.7, False, args)
        stage_scale = np.max(np.abs(np.asarray(ref[2])), axis=0) + 1e-300  # per state entry
        for name, a, b in zip(("y1", "y_err", "ks", "f_last"), nat[:4], ref[:4], strict=True):
            a, b = np.asarray(a), np.asarray(b)
            # The error estimate is a difference of stages: compared on the stages' scale.
            scale = stage_scale if name == "y_err" else np.max(np.abs(b), axis=-1, keepdims=True) + 1e-300
            assert np.max(np.abs(a - b) / scale) < 1e-10, (name, t0, np.max(np.abs(a - b) / scale))
        assert float(nat[4]) == 1.0


@needs_native
def test_native_climb_matches_pure_jax():
    """A whole (short) climb with the kernel equals the pure-JAX one, and stats say which ran."""
    p = tj.TetherParams(n_segments=10)
    eq = tj.solve_equilibrium(p, 20.0)
    cl = tj.paper_climber(eq, p, speed=1000.0, accel_distance=5e5)
    kw = dict(t1=6 * 3600.0, progress=False)
    a, b = tj.climb(p, eq, cl, native=True, **kw), tj.climb(p, eq, cl, native=False, **kw)
    assert a.stats["native"] and not b.stats["native"]
    # Round-off in the error estimate moves a few accept/reject decisions (1 % of the steps here).
    assert abs(a.stats["steps"] - b.stats["steps"]) <= 0.03 * b.stats["steps"]
    for key in ("counterweight_displacement", "positions", "energy"):
        x, y = a.track[key], b.track[key]
        assert np.max(np.abs(x - y)) <= 1e-6 * np.max(np.abs(y)) + 1e-6, key
