"""A free-tether run's set-up, checked before anything is compiled (for :func:`tether_jax.simulate`).

:func:`plan_run` validates the solver options and sizes the run (chunks,
steps per chunk, saved nodes, memory) into a :class:`RunPlan`;
:func:`start_state` builds or checks the initial state; :func:`physics_bounds`
the physical bounds every chunk is checked against. Every bad input raises a
ValueError that names the parameter, its value and the valid range.

Units: SI (s, m, m/s, J).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .._base.validate import count, positive_float
from ..equilibrium.feasibility import ensure_feasible
from .diagnosis import ENERGY_CHECKS, PhysicsBounds
from .methods import SOLVERS
from .options import RunOptions, SaveOptions, SolveOptions
from .state import SimState, check_field, initial_state

__all__ = [
    "MAX_STEPS_LIMIT",
    "RunPlan",
    "chunk_times",
    "estimate_memory",
    "physics_bounds",
    "plan_run",
    "saved_nodes",
    "start_state",
]

#: The most steps one compiled chunk can count (diffrax's int32 step counter).
MAX_STEPS_LIMIT = 2**31 - 1


class RunPlan(NamedTuple):
    """The validated options and the size of a run."""

    t1: float
    solver: str
    adaptive: bool
    rtol: float
    atol: float
    velocity_atol: float | None
    fixed_dt: float
    dt0: float | None
    n_chunks: int
    chunk_len: float
    saves_per_chunk: int
    max_steps: int
    node_indices: np.ndarray


def plan_run(params, equilibrium, t1, solve: SolveOptions, save: SaveOptions, run: RunOptions) -> RunPlan:
    """Check the options of :func:`tether_jax.simulate` and size the run (see its docstring).

    ``solve``, ``save``, ``run``: resolved for simulate
    (:func:`tether_jax.integrate.options.resolve_options`, no field left at None but those None means).
    """
    solver, rtol, atol, velocity_atol = solve.solver, solve.rtol, solve.atol, solve.velocity_atol
    dt0, fixed_dt, max_steps = solve.dt0, solve.fixed_dt, solve.max_steps
    chunk_duration, saves_per_chunk, node_stride = save.chunk_duration, save.saves_per_chunk, save.node_stride
    max_chunks, max_memory_bytes = run.max_chunks, run.max_memory_bytes
    t1 = positive_float("t1", t1, "s")
    if solver not in SOLVERS:
        raise ValueError(f"solver = {solver!r} is invalid: valid choices are {', '.join(SOLVERS)}")
    adaptive = solver != "rk4_fixed"
    if adaptive:
        rtol = positive_float("rtol", rtol, "")
        atol = positive_float("atol", atol, "")
        if velocity_atol is None:
            velocity_atol = atol * float(params.earth.omega)
        velocity_atol = positive_float("velocity_atol", velocity_atol, "m/s")
        if rtol >= 1:
            raise ValueError(f"rtol = {rtol} is invalid: valid range is (0, 1)")
    fixed_dt = positive_float("fixed_dt", fixed_dt, "s")
    if dt0 is not None:
        dt0 = positive_float("dt0", dt0, "s")
    chunk_duration = positive_float("chunk_duration", chunk_duration, "s")
    saves_per_chunk = count("saves_per_chunk", saves_per_chunk, 1, 10_000_000)
    n_nodes = equilibrium.positions.shape[0]
    if equilibrium.positions.shape != (params.n_segments + 1, 3):
        raise ValueError(
            f"equilibrium has {n_nodes} nodes but params.n_segments = {params.n_segments} needs "
            f"{params.n_segments + 1}: solve the equilibrium with these params"
        )
    ensure_feasible(params, equilibrium, "simulate")
    node_indices = saved_nodes(n_nodes, node_stride)
    n_chunks, chunk_len = chunk_count(t1, chunk_duration, max_chunks)
    max_steps = _max_steps(adaptive, fixed_dt, chunk_len, max_steps)
    need = estimate_memory(n_chunks, saves_per_chunk, len(node_indices), n_nodes)
    if not (isinstance(max_memory_bytes, (int, float)) and max_memory_bytes > 0):
        raise ValueError(f"max_memory_bytes = {max_memory_bytes!r} is invalid: valid range is (0, inf)")
    if need > max_memory_bytes:
        raise ValueError(
            f"the output would take about {need / 1e9:.3g} GB ({n_chunks} chunks x {saves_per_chunk} saves x "
            f"{len(node_indices)} saved nodes, and each chunk's final state): more than max_memory_bytes = "
            f"{max_memory_bytes / 1e9:.3g} GB; save fewer nodes (node_stride) or times (saves_per_chunk), or "
            "raise max_memory_bytes"
        )
    return RunPlan(
        t1, solver, adaptive, rtol, atol, velocity_atol, fixed_dt, dt0, n_chunks, chunk_len,
        saves_per_chunk, max_steps, node_indices,
    )  # fmt: skip


def chunk_count(t1: float, chunk_duration: float, max_chunks: int) -> tuple[int, float]:
    max_chunks = count("max_chunks", max_chunks, 1, 10**9)
    n_chunks_exact = t1 / chunk_duration
    if n_chunks_exact > max_chunks + 1e-9:
        raise ValueError(
            f"chunk_duration = {chunk_duration:.6g} s splits t1 = {t1:.6g} s into {math.ceil(n_chunks_exact):.6g} "
            f"chunks, more than max_chunks = {max_chunks}: lengthen chunk_duration or raise max_chunks"
        )
    n_chunks = max(1, math.ceil(n_chunks_exact - 1e-9))
    return n_chunks, t1 / n_chunks


def _max_steps(adaptive: bool, fixed_dt: float, chunk_len: float, max_steps: int | None) -> int:
    if not adaptive and fixed_dt > chunk_len:
        raise ValueError(f"fixed_dt = {fixed_dt} s is invalid: it exceeds the chunk length {chunk_len} s")
    steps_per_chunk = math.ceil(chunk_len / fixed_dt - 1e-9) if not adaptive else None
    if not adaptive and steps_per_chunk + 16 > MAX_STEPS_LIMIT:
        raise ValueError(
            f"rk4_fixed at fixed_dt = {fixed_dt:.6g} s needs {steps_per_chunk:.3g} steps in each chunk of "
            f"{chunk_len:.6g} s, beyond the {MAX_STEPS_LIMIT} steps one compiled solve can count: raise "
            "fixed_dt or shorten chunk_duration"
        )
    if max_steps is None:
        if adaptive:
            max_steps = min(max(16_384, math.ceil(chunk_len / 1e-3)), MAX_STEPS_LIMIT)
        else:
            max_steps = steps_per_chunk + 16
    max_steps = count("max_steps", max_steps, 1, MAX_STEPS_LIMIT)
    if not adaptive and max_steps < steps_per_chunk:
        raise ValueError(
            f"max_steps = {max_steps} is below the {steps_per_chunk} steps of fixed_dt = {fixed_dt:.6g} s in "
            f"each chunk of {chunk_len:.6g} s: raise max_steps or fixed_dt"
        )
    return max_steps


def start_state(params, equilibrium, y0, displacement, velocity, counterweight_offset) -> SimState:
    """The initial state: ``y0`` checked, or built from the perturbation (none = at rest)."""
    n_nodes = equilibrium.positions.shape[0]
    if y0 is None:
        y0 = initial_state(
            equilibrium,
            displacement=displacement,
            velocity=velocity,
            counterweight_offset=counterweight_offset,
        )
    elif any(x is not None for x in (displacement, velocity, counterweight_offset)):
        raise ValueError("give either y0 or displacement/velocity/counterweight_offset, not both")
    else:
        check_field("y0.tether.displacements", y0.tether.displacements, n_nodes, "m")
        check_field("y0.tether.velocities", y0.tether.velocities, n_nodes, "m/s")
    tides = params.tides is not None
    if tides and y0.tidal_work is None:
        y0 = SimState(y0.tether, jnp.zeros((), jnp.float64))  # the work is counted from t = 0
    elif not tides and y0.tidal_work is not None:
        raise ValueError("y0.tidal_work is set but params.tides is None: there is no tidal work to integrate")
    return y0


def chunk_times(k: int, n_chunks: int, chunk_len: float, t1: float, saves_per_chunk: int):
    """(start, end, save times) of chunk k of ``n_chunks`` equal chunks of [0, t1] (s)."""
    ta, tb = k * chunk_len, (k + 1) * chunk_len if k + 1 < n_chunks else t1
    ts = ta + (tb - ta) * np.arange(1, saves_per_chunk + 1) / saves_per_chunk
    ts[-1] = tb
    return ta, tb, ts


def estimate_memory(n_chunks: int, saves_per_chunk: int, saved_nodes: int, n_nodes: int) -> float:
    """Bytes the saved output of a run takes (float64): every chunk's saves and final state, then
    the assembled arrays (a second copy of the saves)."""
    per_save = 8 * (6 * saved_nodes + 2)  # displacements, velocities, energy, time
    saves = n_chunks * saves_per_chunk + 1
    return float(2 * saves * per_save + n_chunks * 8 * 6 * n_nodes)


def physics_bounds(params, eq, node_indices, e0, energy_check, tolerance, floor, max_displacement):
    """The :class:`PhysicsBounds` a run's chunks must keep (see :func:`tether_jax.simulate`)."""
    if energy_check == "auto":
        energy_check = "conserved" if float(params.damping_time) == 0 else "dissipative"
    if energy_check is not None and energy_check not in ENERGY_CHECKS:
        raise ValueError(
            f"energy_check = {energy_check!r} is invalid: valid values are 'auto', "
            f"{', '.join(repr(c) for c in ENERGY_CHECKS)}, None"
        )
    tolerance = positive_float("energy_tolerance", tolerance, "")
    if not (isinstance(floor, (int, float)) and math.isfinite(floor) and floor >= 0):
        raise ValueError(f"energy_floor = {floor!r} is invalid: valid range is [0, inf) (J)")
    if max_displacement is None:
        max_displacement = 0.1 * float(params.length)
    if not (isinstance(max_displacement, (int, float)) and max_displacement > 0):
        raise ValueError(f"max_displacement = {max_displacement!r} is invalid: valid range is (0, inf] (m)")
    positions = np.asarray(eq.positions)
    return PhysicsBounds(
        e0=e0,
        energy_check=energy_check,
        energy_tolerance=tolerance,
        energy_floor=float(floor),
        max_displacement=float(max_displacement),
        min_radius=float(params.earth.radius),
        saved_reference=positions[node_indices],
        saved_nodes=np.asarray(node_indices),
        reference=positions,
    )


def saved_nodes(n_nodes: int, node_stride: int | None) -> np.ndarray:
    """Indices of the saved nodes: every ``node_stride``-th tether node and the counterweight.

    None saves all nodes when N <= 101, else about 100 nodes.
    """
    if node_stride is None:
        node_stride = 1 if n_nodes <= 101 else math.ceil((n_nodes - 1) / 100)
    node_stride = count("node_stride", node_stride, 1, n_nodes)
    return np.unique(np.concatenate([np.arange(0, n_nodes - 1, node_stride), [n_nodes - 1]]))
