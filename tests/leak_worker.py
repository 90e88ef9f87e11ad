"""Run in a fresh process by tests/test_no_leaks.py (issue 22): first uses under a transform, then eager calls.

    python leak_worker.py TRANSFORM[,TRANSFORM...] [FAMILY ...]

TRANSFORM is jit, vmap, grad or filter_jit. Each FAMILY (default: all, in
:data:`FAMILIES` order) is first touched inside its own ``TRANSFORM(f)(x)``
(then under the next TRANSFORM, if several):
``tj.<name>`` is looked up there for the first time, so its lazily imported
module is imported and its classes are built inside the trace. Then every
family runs eagerly, and no tracer may remain in any tether_jax module's
globals or in any class's field defaults. Prints ``LEAK-FREE`` at the end.
"""

from __future__ import annotations

import dataclasses
import inspect
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import tether_jax as tj

N = 10  # segments: every compiled piece stays small


def _params(x, **kw):
    return tj.TetherParams(n_segments=N, design_stress=60e9 * x, **kw)


# ---------------------------------------------------------------- first uses (x ~ 1, a scalar -> a scalar)
def first_params(x):
    earth = tj.Earth(j2=tj.J2_EARTH * x)
    tides = tj.Tides(epoch_tt_days=9000.0 * x)
    p = _params(x, earth=earth, tides=tides, damping_time=10.0 * x)
    q = _params(x)  # the default Earth
    return (
        p.strain * 1e3
        + p.earth.geo_radius / 4.2e7
        + q.earth.geo_radius / 4.2e7
        + jnp.sum(q.spring_rest_lengths) / 1e8
    )


def first_equilibrium(x):
    p = _params(x)
    eq = tj.solve_equilibrium(p, 30.0 * x, throw=False)
    return eq.counterweight_mass / 1e6 + tj.closure_residual(p, 30.0, eq.launch_angle)


def first_max_latitude(x):
    return tj.max_latitude(_params(x)) / 50.0


def first_modal(x):
    assert tj.modal_analysis is not None and tj.ModalResult is not None  # the host-level names, imported here
    return tj.mode_periods(_params(x), 30.0, n_modes=2)[0]


def first_simulate(x):
    """tj.simulate is host-level (chunked diffrax solves): its inputs and its vector field are traced here."""
    assert tj.simulate is not None and tj.Simulation is not None
    p = _params(x)
    eq = tj.solve_equilibrium(p, 0.0, throw=False)
    y0 = tj.initial_state(eq, counterweight_offset=1.0)
    system = eq.system(p)
    state = tj.TetherState(eq.positions + y0.tether.displacements, y0.tether.velocities)
    dx = tj.vector_field(0.0, state, system)
    return jnp.sum(dx.velocities**2) + tj.jacobi_integral(system, state) / 1e12


def first_climb(x):
    """tj.climb is host-level: the climber's modules load here, its inputs are built and its pieces traced.

    The traced start state and drive force (the whole traced climb,
    tj.climb_outputs, would cost ~10 s of compilation per transform).
    """
    assert tj.climb is not None and tj.Climb is not None and tj.paper_climber is not None
    assert tj.climb_outputs is not None and tj.ClimbOutputs is not None
    from tether_jax.physics.control import drive_force
    from tether_jax.simulation.traced import start_state

    p = _params(x)
    base = tj.SpeedProfile(distance=2e6 * x, cruise_speed=1000.0, accel_distance=2e5)
    shaped = tj.ShapedSpeedProfile.flat(base, 2)
    climber = tj.Climber(profile=shaped, mass=1000.0 * x)  # the default gains
    explicit = tj.Climber(profile=base, gains=tj.PIGains(kp=0.1 * x), start_distance=100.0 * x)
    problem = tj.ClimbProblem(latitude_deg=20.0 * x)  # the default coupling
    value = explicit.end_distance / 1e6 + shaped.speed(100.0) + base.travelled(500.0) / 1e5
    value += drive_force(climber.gains, base.speed(50.0), 0.0, 1.0, 0.0) + problem.coupling.r_min / 1e3
    eq = tj.solve_equilibrium(p, 20.0, throw=False)
    state = start_state(eq, eq.system(p), explicit, tj.Coupling(), False)
    return value + sum(jnp.sum(leaf) for leaf in jax.tree_util.tree_leaves(state)) / 1e8


def first_sweep(x):
    """tj.sweep is host-level: its modules load here, and its per-case function (the equilibrium) is traced."""
    assert tj.sweep is not None and tj.load_sweep is not None and tj.ClimbBatch is not None
    from tether_jax.sweeps import climbs as sweep_climbs  # noqa: F401 - imported inside the trace
    from tether_jax.sweeps import modes as sweep_modal  # noqa: F401 - imported inside the trace
    from tether_jax.sweeps.runs import _EqCall, residual_tolerance_for

    tj.Grid(latitude_deg=[0.0, 10.0])
    tj.CaseList([{"latitude_deg": 0.0}])
    eq = _EqCall(residual_tolerance_for(None))((_params(x), 10.0 * x), None)
    return eq.counterweight_mass / 1e6


FAMILIES = {
    "params": first_params,
    "equilibrium": first_equilibrium,
    "max_latitude": first_max_latitude,
    "modal": first_modal,
    "simulate": first_simulate,
    "climb": first_climb,
    "sweep": first_sweep,
}


def traced(transform, f):
    if transform == "jit":
        return jax.jit(f)(1.0)
    if transform == "filter_jit":
        return eqx.filter_jit(f)(jnp.asarray(1.0))
    if transform == "vmap":
        return jax.vmap(f)(jnp.array([1.0, 1.01]))
    if transform == "grad":
        return jax.grad(f)(1.0)
    raise SystemExit(f"unknown transform {transform!r}")


# ---------------------------------------------------------------- eager calls, then the leak scan
def _concrete(tree, what):
    for leaf in jax.tree_util.tree_leaves(tree):
        if isinstance(leaf, jax.core.Tracer):
            raise AssertionError(f"{what} holds a tracer: {type(leaf).__name__}")


def eager():
    p = tj.TetherParams(n_segments=N)
    prof = tj.SpeedProfile(distance=4.6e5, cruise_speed=100.0, accel_distance=5e4)
    for obj, what in (
        (p, "TetherParams()"),
        (tj.Climber(prof), "Climber(profile)"),
        (tj.ClimbProblem(), "ClimbProblem()"),
    ):
        _concrete(obj, what)
    eq = tj.solve_equilibrium(p, 20.0)
    assert bool(eq.feasible)
    lat = float(tj.max_latitude(p))
    assert 20.0 < lat < 90.0, lat
    modes = tj.modal_analysis(p, eq, 3)
    assert np.all(np.asarray(modes.periods_h) > 0)
    periods = np.asarray(tj.mode_periods(p, 20.0, n_modes=2))
    assert np.all(np.isfinite(periods)) and np.all(periods > 0)
    eq0 = tj.solve_equilibrium(p, 0.0)
    sim = tj.simulate(p, eq0, 60.0)  # the call of issue 22
    assert np.all(np.isfinite(np.asarray(sim.energy)))
    c = tj.climb(p, eq, tj.Climber(prof), residual_time=60.0, progress=False, solver="tsit5")
    assert np.isfinite(c.speed_error())
    ds = tj.sweep("equilibrium", {"latitude_deg": [0.0, 10.0]}, p)
    assert bool(np.all(ds["feasible"].values))


def scan_for_tracers():
    """No tracer in any tether_jax module's globals, nor in any class's field defaults."""
    for name, module in sorted(sys.modules.items()):
        if not name.startswith("tether_jax"):
            continue
        for attr, value in vars(module).items():
            if attr.startswith("__"):
                continue
            _concrete_safe(value, f"{name}.{attr}")
            if inspect.isclass(value) and dataclasses.is_dataclass(value):
                for field in dataclasses.fields(value):
                    if field.default is not dataclasses.MISSING:
                        _concrete_safe(field.default, f"{name}.{attr}.{field.name} (default)")


def _concrete_safe(value, what):
    try:
        leaves = jax.tree_util.tree_leaves(value)
    except Exception:  # noqa: BLE001 - not a pytree
        return
    _concrete(leaves, what)


if __name__ == "__main__":
    argv = sys.argv[1:]
    for family in argv[1:] or list(FAMILIES):
        for transform in argv[0].split(","):
            value = traced(transform, FAMILIES[family])
            assert np.all(np.isfinite(np.asarray(value))), (family, value)
            print(f"{transform} first use of {family}: ok", flush=True)
    scan_for_tracers()
    eager()
    scan_for_tracers()
    print("LEAK-FREE")
