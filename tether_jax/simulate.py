"""Nonlinear time simulation of the tether (issue 4; MODEL.md sections 1-3).

The state is the *displacement* from the equilibrium and the velocity of every
moving node (:class:`TetherDeviation`), wrapped in :class:`SimState` so the
elevator's fields can join it later. The vector field is the one of
:mod:`tether_jax.dynamics` (its displacement form, which forms spring vectors
as d_eq + (dx_j - dx_{j-1}) so the round-off of 1e8 m coordinates never enters
the 1 m motions). Solves are jit-compiled :func:`diffrax.diffeqsolve` calls
with the unrolled RK solvers of :mod:`tether_jax.solvers`, one per chunk of the
time span, on a flat component-major copy of the state (every (N, 3) leaf
stored as (3, N); see ``_pack``); each chunk's reduced output and final state
can be written to a checkpoint directory, and the same call resumes there.

Units: SI (s, m, m/s, J).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float, Int

from . import native as _native
from .dynamics import displacement_accelerations, make_reference, perturbation_energy
from .equilibrium import Equilibrium
from .params import TetherParams
from .solvers import UnrolledDopri5, UnrolledDopri8, UnrolledTsit5, unrolled

__all__ = [
    "RK4",
    "SOLVERS",
    "CheckpointError",
    "MaxStepsError",
    "NonFiniteError",
    "SimState",
    "Simulation",
    "SimulationError",
    "TetherDeviation",
    "initial_state",
    "rhs_evaluations",
    "simulate",
    "state_field",
]

CHECKPOINT_FORMAT = "tether_jax.simulate/1"


# ---------------------------------------------------------------- errors
class SimulationError(RuntimeError):
    """A solve did not reach its end time; the message says when and why."""


class MaxStepsError(SimulationError):
    """The step limit was hit before the end of a chunk."""


class NonFiniteError(SimulationError):
    """The state or its derivative became NaN or inf."""


class CheckpointError(ValueError):
    """A checkpoint directory does not belong to these inputs (or is corrupt)."""


# ---------------------------------------------------------------- state
class TetherDeviation(eqx.Module):
    """The tether's part of the state: displacement from the reference and velocity.

    Attributes:
        displacements: (N, 3) dx = r - r_eq of every moving node, counterweight last (m).
        velocities: (N, 3) r' in the rotating frame (m/s).
    """

    displacements: Float[Array, "N 3"]
    velocities: Float[Array, "N 3"]


class SimState(eqx.Module):
    """The integrated state pytree. The climbing elevator adds its own field here."""

    tether: TetherDeviation


def state_field(t, y: SimState, args) -> SimState:
    """d/dt of the state (diffrax signature); ``args = (system, reference)``."""
    del t
    system, reference = args
    dev = y.tether
    acc = displacement_accelerations(system, reference, dev.displacements, dev.velocities)
    return SimState(TetherDeviation(dev.velocities, acc))


# ---------------------------------------------------------------- RK4
_rk4_tableau = diffrax.ButcherTableau(
    a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
    b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    # No embedded method: RK4 is used with a constant step only.
    b_error=np.array([0.0, 0.0, 0.0, 0.0]),
    c=np.array([0.5, 0.5, 1.0]),
)


class RK4(diffrax.AbstractERK):
    """The classical 4th-order Runge-Kutta method (constant step only), the paper's scheme."""

    tableau: ClassVar[diffrax.ButcherTableau] = _rk4_tableau
    interpolation_cls: ClassVar[Callable[..., diffrax.ThirdOrderHermitePolynomialInterpolation]] = (
        diffrax.ThirdOrderHermitePolynomialInterpolation.from_k
    )

    def order(self, terms):
        del terms
        return 4


# The methods, by name: diffrax's tableaus and interpolations (RK4: the class above).
_METHODS = {"tsit5": diffrax.Tsit5, "dopri5": diffrax.Dopri5, "dopri8": diffrax.Dopri8, "rk4_fixed": RK4}

# Each solver's stages are unrolled (tether_jax.solvers): the same tableaus and
# interpolations as diffrax's classes, at a fraction of the per-step overhead.
SOLVERS = {
    "tsit5": UnrolledTsit5,
    "dopri5": UnrolledDopri5,
    "dopri8": UnrolledDopri8,
    "rk4_fixed": unrolled(RK4, "UnrolledRK4"),
}

# The same methods, each step computed by the native kernel of tether_jax.native
# (used when it builds; see simulate's ``native``).
NATIVE_SOLVERS = {name: _native.native_solver(method) for name, method in _METHODS.items()}


def rhs_evaluations(solver: str, steps: int, *, automatic_dt0: bool) -> int:
    """Vector-field evaluations of an explicit RK solve with ``steps`` steps (accepted + rejected).

    Counted from the tableau: s stages per step, one fewer when the last stage
    is reused (FSAL, whose first evaluation is made once at the start).
    diffrax's automatic first step adds none (checked by a direct count in
    the tests); ``automatic_dt0`` is kept so the count can change with it.
    """
    del automatic_dt0
    tab = SOLVERS[solver].tableau
    stages = len(tab.c) + 1
    fsal = 1 if tab.fsal else 0
    return steps * (stages - fsal) + fsal


# ---------------------------------------------------------------- initial conditions
def initial_state(
    equilibrium: Equilibrium,
    *,
    displacement=None,
    velocity=None,
    counterweight_offset=None,
) -> SimState:
    """The equilibrium at rest, plus an optional perturbation.

    Args:
        equilibrium: the reference configuration.
        displacement: optional (N, 3) displacement field (m), for example a mode shape.
        velocity: optional (N, 3) initial velocity field (m/s).
        counterweight_offset: optional displacement of the counterweight alone (m):
            a 3-vector in the rotating frame, or a scalar meaning that many
            metres east (+y, out of the meridian plane).
    """
    n_nodes = equilibrium.positions.shape[0]
    dx = np.zeros((n_nodes, 3))
    v = np.zeros((n_nodes, 3))
    if displacement is not None:
        dx = dx + _check_field("displacement", displacement, n_nodes, "m")
    if velocity is not None:
        v = v + _check_field("velocity", velocity, n_nodes, "m/s")
    if counterweight_offset is not None:
        off = np.asarray(counterweight_offset, dtype=float)
        if off.shape == ():
            off = np.array([0.0, float(off), 0.0])
        if off.shape != (3,) or not np.all(np.isfinite(off)):
            raise ValueError(
                f"counterweight_offset = {counterweight_offset!r} is invalid: it must be a finite "
                "scalar (m east) or a finite 3-vector (m)"
            )
        dx[-1] += off
    return SimState(TetherDeviation(jnp.asarray(dx), jnp.asarray(v)))


def _check_field(name, value, n_nodes, unit):
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n_nodes, 3):
        raise ValueError(
            f"{name} has shape {arr.shape}: it must be ({n_nodes}, 3) ({unit}), one row per node"
        )
    if not np.all(np.isfinite(arr)):
        i = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ValueError(f"{name} is not finite at node {i}: every entry must be a finite number ({unit})")
    return arr


# ---------------------------------------------------------------- result
class Simulation(eqx.Module):
    """The result of :func:`simulate` (SI units).

    Attributes:
        ts: (T,) save times, t = 0 first (s).
        node_indices: (K,) indices of the saved nodes (the counterweight, N - 1, is last).
        reference_positions: (K, 3) equilibrium positions of the saved nodes (m).
        displacements: (T, K, 3) saved displacements from equilibrium (m).
        velocities: (T, K, 3) saved velocities (m/s).
        energy: (T,) perturbation Jacobi integral H(t) - H(equilibrium) (J).
        final_state: the full state at t1.
        stats: steps, accepted_steps, rejected_steps, rhs_evaluations, chunks,
            chunks_resumed (int); wall_time_s, compile_time_s (float, this call).
        result: "successful" (failures raise; with throw=False a message).
    """

    ts: Float[Array, " T"]
    node_indices: Int[Array, " K"]
    reference_positions: Float[Array, "K 3"]
    displacements: Float[Array, "T K 3"]
    velocities: Float[Array, "T K 3"]
    energy: Float[Array, " T"]
    final_state: SimState
    stats: dict = eqx.field(static=True)
    result: str = eqx.field(static=True)

    @property
    def positions(self) -> Float[Array, "T K 3"]:
        """Absolute positions of the saved nodes (m), formed only for output."""
        return self.reference_positions[None] + self.displacements

    @property
    def counterweight_displacement(self) -> Float[Array, "T 3"]:
        return self.displacements[:, -1, :]

    @property
    def jacobi_drift(self) -> float:
        """max |H(t) - H(0)| / |H(0) - H(eq)|: the drift relative to the perturbation's energy."""
        e = np.asarray(self.energy)
        scale = abs(e[0])
        return float(np.max(np.abs(e - e[0])) / scale) if scale > 0 else float(np.max(np.abs(e - e[0])))


# ---------------------------------------------------------------- compiled chunk
# The solver sees one flat vector (diffrax's per-stage tree_maps cost a kernel
# per leaf, and the state will gain the elevator's leaves) in component-major
# order: every (N, 3) leaf is stored transposed, as (3, N), so that the vector
# field's loops run over contiguous rows (1.6x faster per step at n = 1000 than
# the node-major order; docs/simulation.md). The physics is the same
# forces/dynamics code, called with ``axis=0``.


def _component_major(tree):
    """Every 2-D leaf transposed (its own inverse). State leaves must therefore be
    scalars, 1-D, or (N, 3) node-by-component arrays; a future leaf of another
    2-D shape would need its own rule here."""
    return jax.tree_util.tree_map(lambda x: x.T if jnp.ndim(x) == 2 else x, tree)


def _pack(state: SimState):
    """(flat vector, unpack) for ``state``; unpack returns the component-major pytree."""
    return ravel_pytree(_component_major(state))


def component_major_field(t, y: SimState, args) -> SimState:
    """:func:`state_field` for a state whose (N, 3) leaves are stored as (3, N).

    ``args = (system, reference)`` with a component-major reference
    (``Reference.component_major()``, transposed once outside the solve rather
    than at every evaluation).
    """
    del t
    system, reference = args
    dev = y.tether
    acc = displacement_accelerations(system, reference, dev.displacements, dev.velocities, axis=0)
    return SimState(TetherDeviation(dev.velocities, acc))


def _flat_rows(tree):
    """The flat vector of ``_pack``'s layout, built from the rows of each (3, N) leaf.

    Same values and order as ``ravel_pytree``; concatenating 1-D rows keeps XLA
    from re-laying-out the (3, N) arrays (1.5x per step at n = 1000).
    """
    rows = []
    for leaf in jax.tree_util.tree_leaves(tree):
        rows.extend(list(leaf) if jnp.ndim(leaf) == 2 else [jnp.ravel(leaf)])
    return jnp.concatenate(rows)


def _flat_field(unpack):
    def field(t, y_flat, args):
        system, _, reference_cm = args  # (system, reference, component-major reference)
        return _flat_rows(component_major_field(t, unpack(y_flat), (system, reference_cm)))

    return field


def _save_fn(unpack, node_indices):
    def fn(t, y_flat, args):
        del t
        system, reference = args[0], args[1]
        dev = _component_major(unpack(y_flat)).tether
        return (
            dev.displacements[node_indices],
            dev.velocities[node_indices],
            perturbation_energy(system, reference, dev.displacements, dev.velocities),
        )

    return fn


@eqx.filter_jit
def _solve_chunk(y0, t0, t1, ts, dt0, system, reference, node_indices, solver, controller, max_steps):
    y0_flat, unpack = _pack(y0)
    saveat = diffrax.SaveAt(
        subs=[diffrax.SubSaveAt(ts=ts, fn=_save_fn(unpack, node_indices)), diffrax.SubSaveAt(t1=True)]
    )
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_flat_field(unpack)),
        solver,
        t0,
        t1,
        dt0,
        y0_flat,
        args=(system, reference, reference.component_major()),
        saveat=saveat,
        stepsize_controller=controller,
        max_steps=max_steps,
        # The solvers end the solve at the first non-finite accepted state
        # (solvers.finite_result; constant-step solvers accept every step, so
        # this is where a NaN is caught there).
        adjoint=diffrax.ForwardMode(),
        throw=False,
    )
    saved, last = sol.ys
    stats = {k: sol.stats[k] for k in ("num_steps", "num_accepted_steps", "num_rejected_steps")}
    ok = sol.result == diffrax.RESULTS.successful
    hit_max = sol.result == diffrax.RESULTS.max_steps_reached
    return saved, sol.ts[1][0], _component_major(unpack(last[0])), ok, hit_max, stats


# ---------------------------------------------------------------- simulate
def simulate(
    params: TetherParams,
    equilibrium: Equilibrium,
    t1: float,
    *,
    y0: SimState | None = None,
    displacement=None,
    velocity=None,
    counterweight_offset=None,
    solver: str = "dopri8",
    rtol: float = 1e-8,
    atol: float = 1e-6,
    velocity_atol: float | None = None,
    dt0: float | None = None,
    fixed_dt: float = 0.05,
    chunk_duration: float = 3600.0,
    saves_per_chunk: int = 60,
    node_stride: int | None = None,
    max_steps: int | None = None,
    checkpoint_dir: str | os.PathLike | None = None,
    progress: bool | None = None,
    on_chunk: Callable[[int, dict], None] | None = None,
    throw: bool = True,
    native: bool | None = None,
) -> Simulation:
    """Integrate the free tether from its equilibrium (plus a perturbation) over [0, t1] s.

    Args:
        params: the tether (its ``damping_time`` sets C_j = eta K_j).
        equilibrium: ``solve_equilibrium(params, latitude)``: the reference.
        t1: end time (s).
        y0: a full initial :class:`SimState`; otherwise built by
            :func:`initial_state` from ``displacement``, ``velocity`` and
            ``counterweight_offset`` (all optional; none = at rest at equilibrium).
        solver: "dopri8" (default), "tsit5", "dopri5" (adaptive, PID step control) or
            "rk4_fixed" (classical RK4 at the constant step ``fixed_dt``, the paper's scheme).
            Dopri8 is the default because at these tolerances it took 2.6 times less
            time than Tsit5 at n = 1000 (benchmarks/RESULTS.md).
        rtol, atol: error tolerances of the adaptive solvers; the error norm is
            the RMS over all displacement (m) and velocity (m/s) components,
            each scaled by its own ``atol_i + rtol |y_i|``. ``atol`` is the
            displacement's (m).
        velocity_atol: the velocities' absolute tolerance (m/s); None uses
            ``atol * omega_E``. A mode of angular frequency w carries as much
            energy in a velocity error dv as in a displacement error w dv; the
            slow pendular and bending modes that matter here have w of order
            omega_E (periods of 4-150 h), so an equal m/s tolerance would let
            their kinetic energy drift 1e4 times more than their potential.
        dt0: first step (s); None lets diffrax choose.
        fixed_dt: the constant step of "rk4_fixed" (s); the paper's is 0.05 s.
        chunk_duration: the span is split into ceil(t1 / chunk_duration) equal
            chunks (s); each is one compiled solve, a progress tick and a checkpoint.
        saves_per_chunk: equally spaced save times per chunk (the chunk's end included).
        node_stride: save every k-th tether node and the counterweight; None
            saves all nodes when N <= 101, else about 100 nodes.
        max_steps: step limit per chunk; None allows a mean step of 1 ms.
        checkpoint_dir: write each chunk's output there (atomically) and resume
            from the last finished chunk when called again with the same inputs.
        progress: a tqdm bar over chunks; None shows it on a terminal when there
            is more than one chunk.
        on_chunk: called as ``on_chunk(index, record)`` after each chunk is
            finished (and written); for logging, or to interrupt a run.
        throw: raise :class:`SimulationError` on failure; else return what was
            finished with ``result`` giving the message (never labelled successful).
        native: step with the native CPU kernel of :mod:`tether_jax.native` (the
            same tableau and vector field in C++; 2-3x faster per step at
            n = 1000). None: when it is available (it needs a C++ compiler and
            the CPU backend); True: require it (error if unavailable); False:
            the pure-JAX solvers. Results agree to round-off either way;
            ``stats["native"]`` says which ran.

    Returns:
        A :class:`Simulation`.

    Raises:
        ValueError: invalid input (before anything is compiled).
        CheckpointError: ``checkpoint_dir`` holds a run with other inputs.
        MaxStepsError, NonFiniteError: the solve failed; the message says at
            which time, where and why.
    """
    t1 = _check_pos("t1", t1, "s")
    if solver not in SOLVERS:
        raise ValueError(f"solver = {solver!r} is invalid: valid choices are {', '.join(SOLVERS)}")
    adaptive = solver != "rk4_fixed"
    if adaptive:
        rtol = _check_pos("rtol", rtol, "")
        atol = _check_pos("atol", atol, "")
        if velocity_atol is None:
            velocity_atol = atol * float(params.earth.omega)
        velocity_atol = _check_pos("velocity_atol", velocity_atol, "m/s")
        if rtol >= 1:
            raise ValueError(f"rtol = {rtol} is invalid: valid range is (0, 1)")
    fixed_dt = _check_pos("fixed_dt", fixed_dt, "s")
    if native not in (None, True, False):
        raise ValueError(f"native = {native!r} is invalid: valid values are None, True, False")
    if native is None:
        native = _native.available()
    elif native and not _native.available():
        raise ValueError(
            f"native = True, but the native kernel is unavailable: {_native.unavailable_reason()}"
        )
    solvers = NATIVE_SOLVERS if native else SOLVERS
    if dt0 is not None:
        dt0 = _check_pos("dt0", dt0, "s")
    chunk_duration = _check_pos("chunk_duration", chunk_duration, "s")
    saves_per_chunk = _check_count("saves_per_chunk", saves_per_chunk, 1, 10_000_000)
    n_nodes = equilibrium.positions.shape[0]
    if equilibrium.positions.shape != (params.n_segments + 1, 3):
        raise ValueError(
            f"equilibrium has {n_nodes} nodes but params.n_segments = {params.n_segments} needs "
            f"{params.n_segments + 1}: solve the equilibrium with these params"
        )
    if node_stride is None:
        node_stride = 1 if n_nodes <= 101 else math.ceil((n_nodes - 1) / 100)
    node_stride = _check_count("node_stride", node_stride, 1, n_nodes)
    node_indices = np.unique(np.concatenate([np.arange(0, n_nodes - 1, node_stride), [n_nodes - 1]]))

    n_chunks = max(1, math.ceil(t1 / chunk_duration - 1e-9))
    chunk_len = t1 / n_chunks
    if not adaptive and fixed_dt > chunk_len:
        raise ValueError(f"fixed_dt = {fixed_dt} s is invalid: it exceeds the chunk length {chunk_len} s")
    steps_per_chunk = math.ceil(chunk_len / fixed_dt - 1e-9) if not adaptive else None
    if max_steps is None:
        max_steps = steps_per_chunk + 16 if not adaptive else max(16_384, math.ceil(chunk_len / 1e-3))
    max_steps = _check_count("max_steps", max_steps, 1, 2**31 - 1)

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
        _check_field("y0.tether.displacements", y0.tether.displacements, n_nodes, "m")
        _check_field("y0.tether.velocities", y0.tether.velocities, n_nodes, "m/s")

    system = equilibrium.system(params)
    reference = make_reference(system, equilibrium.positions)
    node_idx = jnp.asarray(node_indices)
    if adaptive:
        solver_obj = solvers[solver]()
        # One tolerance per state component (diffrax broadcasts an array atol).
        atol_tree = SimState(
            TetherDeviation(
                jnp.full((n_nodes, 3), atol, jnp.float64), jnp.full((n_nodes, 3), velocity_atol, jnp.float64)
            )
        )
        controller = diffrax.PIDController(rtol=rtol, atol=_pack(atol_tree)[0])
        dt0_arr = None if dt0 is None else jnp.asarray(dt0)
    else:
        solver_obj = solvers["rk4_fixed"]()
        controller = diffrax.ConstantStepSize()
        dt0_arr = jnp.asarray(fixed_dt)

    fingerprint = _fingerprint(
        params,
        equilibrium,
        y0,
        t1,
        solver,
        rtol,
        atol,
        velocity_atol,
        dt0,
        fixed_dt,
        n_chunks,
        saves_per_chunk,
        node_indices,
    )  # not max_steps: raising it to resume after a MaxStepsError changes no finished chunk
    store = _Checkpoints(checkpoint_dir, fingerprint, n_chunks) if checkpoint_dir is not None else None
    records = store.load() if store is not None else []

    if progress is None:
        progress = n_chunks > 1 and sys.stderr.isatty()
    from tqdm.auto import tqdm

    bar = tqdm(
        total=n_chunks,
        initial=len(records),
        disable=not progress,
        unit="chunk",
        desc=f"simulate {t1 / 3600:.3g} h",
    )
    y = y0 if not records else _state_from_record(records[-1])
    start = time.perf_counter()
    compile_time = 0.0
    failure = None
    first = len(records)
    try:
        for k in range(first, n_chunks):
            ta, tb = k * chunk_len, (k + 1) * chunk_len if k + 1 < n_chunks else t1
            ts = ta + (tb - ta) * np.arange(1, saves_per_chunk + 1) / saves_per_chunk
            ts[-1] = tb
            args = (
                y,
                jnp.asarray(ta),
                jnp.asarray(tb),
                jnp.asarray(ts),
                dt0_arr,
                system,
                reference,
                node_idx,
                solver_obj,
                controller,
                max_steps,
            )
            if k == first:
                c0 = time.perf_counter()
                _solve_chunk.lower(*args).compile()
                compile_time = time.perf_counter() - c0
            c0 = time.perf_counter()
            saved, t_end, y_end, ok, hit_max, stats = _solve_chunk(*args)
            saved = jax.block_until_ready(saved)
            wall = time.perf_counter() - c0
            ok, hit_max = bool(ok), bool(hit_max)
            record = {
                "index": k,
                "t_start": ta,
                "t_end": float(t_end),
                "ts": ts,
                "displacements": np.asarray(saved[0]),
                "velocities": np.asarray(saved[1]),
                "energy": np.asarray(saved[2]),
                "final_displacements": np.asarray(y_end.tether.displacements),
                "final_velocities": np.asarray(y_end.tether.velocities),
                "steps": int(stats["num_steps"]),
                "accepted_steps": int(stats["num_accepted_steps"]),
                "rejected_steps": int(stats["num_rejected_steps"]),
                "wall_time_s": wall,
            }
            if not ok or not _all_finite(record):

                def rerun(t_end, args=args):
                    out = _solve_chunk(
                        *args[:2], jnp.asarray(t_end), jnp.full_like(args[3], t_end), *args[4:]
                    )
                    return out[2]

                record["initial_state"] = y
                failure = _diagnose(
                    record, hit_max, system, reference, solver, max_steps, tb, fixed_dt, rerun
                )
                break
            if store is not None:
                store.write(record)
            records.append(record)
            bar.update(1)
            bar.set_postfix(steps=sum(r["steps"] for r in records), t_h=f"{tb / 3600:.3g}")
            if on_chunk is not None:
                on_chunk(k, record)
            y = y_end
    finally:
        bar.close()
    wall_total = time.perf_counter() - start
    if failure is not None and throw:
        raise failure
    return _assemble(
        records,
        y0,
        equilibrium,
        system,
        reference,
        node_indices,
        solver,
        dt0 is None and adaptive,
        n_chunks,
        wall_total,
        compile_time,
        "successful" if failure is None else str(failure),
        native,
    )


# ---------------------------------------------------------------- helpers
def _check_pos(name, value, unit):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a number") from None
    if not (math.isfinite(v) and v > 0):
        u = f" ({unit})" if unit else ""
        raise ValueError(f"{name} = {v} is invalid: valid range is (0, inf){u}")
    return v


def _check_count(name, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise ValueError(f"{name} = {value!r} is invalid: it must be an integer in [{lo}, {hi}]")
    return int(value)


def _all_finite(record):
    return all(
        np.all(np.isfinite(record[k]))
        for k in ("displacements", "velocities", "energy", "final_displacements", "final_velocities")
    )


def _state_from_record(record) -> SimState:
    return SimState(
        TetherDeviation(jnp.asarray(record["final_displacements"]), jnp.asarray(record["final_velocities"]))
    )


def _bad_nodes(arr):
    """Indices of the nodes (rows) of an (N, 3) array with a non-finite entry."""
    return np.nonzero(~np.all(np.isfinite(arr), axis=-1))[0]


def _nodes_text(nodes, n_nodes):
    span = f"node {int(nodes[0])}" if nodes.size == 1 else f"nodes {int(nodes[0])}-{int(nodes[-1])}"
    return f"{span} of {n_nodes} (the counterweight is node {n_nodes - 1})"


def _field_np(system, reference, y: SimState):
    return np.asarray(state_field(0.0, y, (system, reference)).tether.velocities)


def _locate_in_step(system, reference, y: SimState, dt, solver):
    """The first RK stage of one step from finite ``y`` whose acceleration is non-finite, and where."""
    tab = SOLVERS[solver].tableau
    x0 = np.asarray(y.tether.displacements)
    v0 = np.asarray(y.tether.velocities)
    ks = []
    for stage, a_row in enumerate([np.zeros(0)] + [np.asarray(a) for a in tab.a_lower]):
        x = x0 + dt * sum((a * kv for a, (kv, _) in zip(a_row, ks, strict=True)), np.zeros_like(x0))
        v = v0 + dt * sum((a * ka for a, (_, ka) in zip(a_row, ks, strict=True)), np.zeros_like(v0))
        for name, arr in (("displacement", x), ("velocity", v)):
            nodes = _bad_nodes(arr)
            if nodes.size:
                return f"the {name} of stage {stage + 1}", nodes
        acc = _field_np(system, reference, SimState(TetherDeviation(jnp.asarray(x), jnp.asarray(v))))
        nodes = _bad_nodes(acc)
        if nodes.size:
            return f"the acceleration (gravity, springs) of stage {stage + 1}", nodes
        ks.append((v, acc))
    return None, np.zeros(0, int)


def _diagnose(record, hit_max, system, reference, solver, max_steps, t_goal, fixed_dt, rerun):
    """A SimulationError that says when, where and why the chunk failed."""
    k, ta, t_stop = record["index"], record["t_start"], record["t_end"]
    where_chunk = f"in chunk {k} ([{ta:.6g}, {t_goal:.6g}] s)"
    tail = f"the solve stopped there; no result for t > {t_stop:.6g} s exists"
    n_nodes = record["final_displacements"].shape[0]
    final_bad = np.union1d(_bad_nodes(record["final_displacements"]), _bad_nodes(record["final_velocities"]))
    if final_bad.size:
        # Constant step: the solve stopped at the first non-finite state. Re-run
        # to the step before and replay that step stage by stage to find where
        # it began (a NaN spreads one node per stage).
        t_prev = t_stop - fixed_dt if solver == "rk4_fixed" else None
        if t_prev is not None and t_prev >= ta:
            y_prev = rerun(t_prev) if t_prev > ta else record["initial_state"]
            what, nodes = _locate_in_step(system, reference, y_prev, fixed_dt, solver)
            if nodes.size:
                return NonFiniteError(
                    f"{what} became non-finite (NaN/inf) in the step from t = {t_prev:.6g} s to "
                    f"t = {t_stop:.6g} s {where_chunk}, at {_nodes_text(nodes, n_nodes)}; {tail}"
                )
        return NonFiniteError(
            f"the state became non-finite (NaN/inf) by t = {t_stop:.6g} s {where_chunk}, at "
            f"{_nodes_text(final_bad, n_nodes)}; {tail}"
        )
    y = _state_from_record(record)
    nodes = _bad_nodes(_field_np(system, reference, y))
    if nodes.size:
        return NonFiniteError(
            f"the acceleration (gravity, springs) is non-finite (NaN/inf) at t = {t_stop:.6g} s "
            f"{where_chunk}, at {_nodes_text(nodes, n_nodes)}: every step from there was rejected until "
            f"max_steps = {max_steps} ran out; {tail}"
        )
    if hit_max:
        steps = record["steps"]
        mean_dt = (t_stop - ta) / max(steps, 1)
        return MaxStepsError(
            f"max_steps = {max_steps} reached at t = {t_stop:.6g} s {where_chunk} with solver {solver!r} "
            f"(mean step {mean_dt:.3g} s, {record['rejected_steps']} rejected): the solve stopped before "
            f"t = {t_goal:.6g} s; raise max_steps or loosen rtol/atol"
        )
    for name in ("displacements", "velocities", "energy"):
        arr = record[name]
        if not np.all(np.isfinite(arr)):
            row = int(np.argmax(~np.isfinite(arr.reshape(arr.shape[0], -1)).any(axis=1)))
            return NonFiniteError(
                f"the saved {name} are non-finite from t = {record['ts'][row]:.6g} s {where_chunk}"
            )
    return SimulationError(
        f"the solve failed at t = {t_stop:.6g} s {where_chunk} (diffrax result not successful)"
    )


def _assemble(
    records,
    y0,
    equilibrium,
    system,
    reference,
    node_indices,
    solver,
    automatic_dt0,
    n_chunks,
    wall,
    compile_time,
    result,
    native,
):
    dev0 = y0.tether
    d0 = np.asarray(dev0.displacements)[node_indices][None]
    v0 = np.asarray(dev0.velocities)[node_indices][None]
    system_energy = None
    if records:
        ts = np.concatenate([[0.0]] + [r["ts"] for r in records])
        disp = np.concatenate([d0] + [r["displacements"] for r in records])
        vel = np.concatenate([v0] + [r["velocities"] for r in records])
        system_energy = [r["energy"] for r in records]
        final = _state_from_record(records[-1])
    else:
        ts, disp, vel, final = np.zeros(1), d0, v0, y0
    e0 = np.asarray(_energy_jit(system, reference, y0))
    energy = np.concatenate([[e0]] + (system_energy or []))
    steps = sum(r["steps"] for r in records)
    stats = {
        "steps": steps,
        "accepted_steps": sum(r["accepted_steps"] for r in records),
        "rejected_steps": sum(r["rejected_steps"] for r in records),
        "rhs_evaluations": sum(
            rhs_evaluations(solver, r["steps"], automatic_dt0=automatic_dt0) for r in records
        ),
        "chunks": n_chunks,
        "chunks_done": len(records),
        "wall_time_s": wall,
        "compile_time_s": compile_time,
        "solve_time_s": sum(r["wall_time_s"] for r in records),
        "native": bool(native),
    }
    return Simulation(
        ts=jnp.asarray(ts),
        node_indices=jnp.asarray(node_indices),
        reference_positions=jnp.asarray(np.asarray(equilibrium.positions)[node_indices]),
        displacements=jnp.asarray(disp),
        velocities=jnp.asarray(vel),
        energy=jnp.asarray(energy),
        final_state=final,
        stats=stats,
        result=result,
    )


_energy_jit = eqx.filter_jit(
    lambda system, reference, y: perturbation_energy(
        system, reference, y.tether.displacements, y.tether.velocities
    )
)


# ---------------------------------------------------------------- checkpoints
def _fingerprint(params, equilibrium, y0, *scalars) -> str:
    import diffrax as _dfx

    from . import __version__

    h = hashlib.sha256()
    versions = f"tether_jax {__version__} diffrax {_dfx.__version__} jax {jax.__version__}"
    h.update(f"{CHECKPOINT_FORMAT} {versions}".encode())
    h.update(repr(params.n_segments).encode())
    for leaf in jax.tree_util.tree_leaves((params, equilibrium.positions, equilibrium.masses, y0)):
        a = np.ascontiguousarray(np.asarray(leaf, dtype=np.float64))
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    for s in scalars:
        h.update(repr(np.asarray(s).tolist() if isinstance(s, np.ndarray) else s).encode())
    return h.hexdigest()


def _atomic_write(path: str, write: Callable[[str], None]) -> None:
    directory = os.path.dirname(path)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=os.path.splitext(path)[1])
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file ordinary permissions
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


_ARRAY_KEYS = ("ts", "displacements", "velocities", "energy", "final_displacements", "final_velocities")
_SCALAR_KEYS = ("index", "t_start", "t_end", "steps", "accepted_steps", "rejected_steps", "wall_time_s")


class _Checkpoints:
    """A directory with ``manifest.json`` and one ``chunk_NNNNN.npz`` per finished chunk."""

    def __init__(self, directory, fingerprint, n_chunks):
        self.dir = os.fspath(directory)
        self.fingerprint = fingerprint
        self.n_chunks = n_chunks
        os.makedirs(self.dir, exist_ok=True)
        self.manifest = os.path.join(self.dir, "manifest.json")

    def _chunk_path(self, k):
        return os.path.join(self.dir, f"chunk_{k:05d}.npz")

    def load(self) -> list[dict]:
        if not os.path.exists(self.manifest):
            self._write_manifest(0)
            return []
        with open(self.manifest) as f:
            man = json.load(f)
        if man.get("format") != CHECKPOINT_FORMAT or man.get("fingerprint") != self.fingerprint:
            raise CheckpointError(
                f"checkpoint directory {self.dir!r} holds a run with different inputs (fingerprint "
                f"{str(man.get('fingerprint'))[:12]}..., these inputs give {self.fingerprint[:12]}...): "
                "use another directory, or delete it to start over"
            )
        records = []
        for k in range(int(man["completed"])):
            with np.load(self._chunk_path(k)) as z:
                if str(z["fingerprint"]) != self.fingerprint:
                    raise CheckpointError(f"{self._chunk_path(k)!r} belongs to another run")
                rec = {key: np.array(z[key]) for key in _ARRAY_KEYS}
                rec.update({key: z[key].item() for key in _SCALAR_KEYS})
            records.append(rec)
        return records

    def write(self, record: dict) -> None:
        k = record["index"]
        payload = {key: record[key] for key in _ARRAY_KEYS}
        payload.update({key: np.asarray(record[key]) for key in _SCALAR_KEYS})
        payload["fingerprint"] = np.asarray(self.fingerprint)

        def write_npz(tmp):
            with open(tmp, "wb") as f:
                np.savez(f, **payload)

        _atomic_write(self._chunk_path(k), write_npz)
        self._write_manifest(k + 1)

    def _write_manifest(self, completed):
        man = {
            "format": CHECKPOINT_FORMAT,
            "fingerprint": self.fingerprint,
            "n_chunks": self.n_chunks,
            "completed": completed,
            "units": {"ts": "s", "displacements": "m", "velocities": "m/s", "energy": "J"},
        }

        def write_json(tmp):
            with open(tmp, "w") as f:
                json.dump(man, f, indent=1)

        _atomic_write(self.manifest, write_json)
