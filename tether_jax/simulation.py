"""Nonlinear time simulation of the free tether: :func:`simulate` (MODEL.md sections 1-3).

The state (:mod:`tether_jax.state`) is the displacement from the equilibrium
and the velocity of every moving node. Solves are jit-compiled
:func:`diffrax.diffeqsolve` calls with the solvers of
:mod:`tether_jax.integrate`, one per chunk of the time span
(:mod:`tether_jax.chunks`), on a flat component-major copy of the state; each
chunk's reduced output and final state can be written to a checkpoint
directory (:mod:`tether_jax.checkpoints`), and the same call resumes there. A
failed chunk is explained by :mod:`tether_jax.diagnosis`, and every solved
chunk is checked against physics there too (:class:`~tether_jax.diagnosis.PhysicsBounds`:
energy drift, runaway nodes, nodes inside the Earth) before it is kept.
The start is checked as well: the equilibrium must be feasible, the initial
state inside the bounds, and the run's chunks, steps and memory within the
stated limits, all before anything is compiled.

Units: SI (s, m, m/s, J).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._validate import count, positive_float
from .checkpoints import Checkpoints, fingerprint
from .diagnosis import ENERGY_CHECKS, PhysicsBounds, _state_from_record, diagnose
from .dynamics import make_reference, perturbation_energy
from .equilibrium import Equilibrium, ensure_feasible
from .integrate import SOLVERS, choose_solvers, rhs_evaluations
from .params import TetherParams
from .state import SimState, TetherDeviation, check_field, component_major, flat_field, initial_state, pack

__all__ = ["CHECKPOINT_FORMAT", "MAX_STEPS_LIMIT", "Simulation", "estimate_memory", "simulate"]

# /2: the manifest holds each chunk's SHA-256; the fingerprint includes the native/pure-JAX choice.
CHECKPOINT_FORMAT = "tether_jax.simulate/2"
#: The most steps one compiled chunk can count (diffrax's int32 step counter).
MAX_STEPS_LIMIT = 2**31 - 1
_ARRAY_KEYS = ("ts", "displacements", "velocities", "energy", "final_displacements", "final_velocities")
# With tides: the saved tidal work and its final value (SimState.tidal_work).
_TIDE_KEYS = ("tidal_work", "final_tidal_work")
_SCALAR_KEYS = ("index", "t_start", "t_end", "steps", "accepted_steps", "rejected_steps", "wall_time_s")
_UNITS = {"ts": "s", "displacements": "m", "velocities": "m/s", "energy": "J", "tidal_work": "J"}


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
        tidal_work: (T,) with tides, the work of the tidal forces since t = 0
            (J): undamped, energy - tidal_work stays at energy[0]; None without tides.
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
    tidal_work: Float[Array, " T"] | None = None

    @property
    def positions(self) -> Float[Array, "T K 3"]:
        """Absolute positions of the saved nodes (m), formed only for output."""
        return self.reference_positions[None] + self.displacements

    @property
    def counterweight_displacement(self) -> Float[Array, "T 3"]:
        return self.displacements[:, -1, :]

    @property
    def energy_residual(self) -> np.ndarray:
        """H(t) - H(0) - W_tide(t) (J): zero for an exact undamped solve (W_tide = 0 without tides)."""
        e = np.asarray(self.energy)
        w = np.zeros_like(e) if self.tidal_work is None else np.asarray(self.tidal_work)
        return e - e[0] - w

    @property
    def jacobi_drift(self) -> float:
        """max |H(t) - H(0) - W_tide(t)| / scale: the energy bookkeeping's error (undamped).

        The scale is |H(0) - H(eq)|, the perturbation's energy; with tides it
        is the largest |H(t) - H(eq)| (a run from rest starts at zero energy).
        """
        e = np.asarray(self.energy)
        scale = abs(e[0]) if self.tidal_work is None else float(np.max(np.abs(e)))
        drift = float(np.max(np.abs(self.energy_residual)))
        return drift / scale if scale > 0 else drift


# ---------------------------------------------------------------- compiled chunk
def _save_fn(unpack, node_indices):
    def fn(t, y_flat, args):
        del t
        system, reference = args[0], args[1]
        y = component_major(unpack(y_flat))
        dev = y.tether
        saved = (
            dev.displacements[node_indices],
            dev.velocities[node_indices],
            perturbation_energy(system, reference, dev.displacements, dev.velocities),
        )
        return saved if y.tidal_work is None else (*saved, y.tidal_work)

    return fn


@eqx.filter_jit
def _solve_chunk(y0, t0, t1, ts, dt0, system, reference, node_indices, solver, controller, max_steps):
    y0_flat, unpack = pack(y0)
    saveat = diffrax.SaveAt(
        subs=[diffrax.SubSaveAt(ts=ts, fn=_save_fn(unpack, node_indices)), diffrax.SubSaveAt(t1=True)]
    )
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(flat_field(unpack)),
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
    return saved, sol.ts[1][0], component_major(unpack(last[0])), ok, hit_max, stats


def chunk_times(k: int, n_chunks: int, chunk_len: float, t1: float, saves_per_chunk: int):
    """(start, end, save times) of chunk k of ``n_chunks`` equal chunks of [0, t1] (s)."""
    ta, tb = k * chunk_len, (k + 1) * chunk_len if k + 1 < n_chunks else t1
    ts = ta + (tb - ta) * np.arange(1, saves_per_chunk + 1) / saves_per_chunk
    ts[-1] = tb
    return ta, tb, ts


def _all_finite(record):
    keys = ("displacements", "velocities", "energy", "final_displacements", "final_velocities")
    return all(np.all(np.isfinite(record[k])) for k in keys + _TIDE_KEYS if k in record)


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
    physics_checks: bool = True,
    energy_check: str | None = "auto",
    energy_tolerance: float = 1e-3,
    energy_floor: float = 1.0,
    max_displacement: float | None = None,
    max_chunks: int = 10_000,
    max_memory_bytes: float = 2 * 2**30,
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
            displacement's (m). (With tides the integrated tidal work rides on
            the steps the tether needs; it is not in the error norm.)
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
        max_steps: step limit per chunk; None allows a mean step of 1 ms (the
            constant steps plus 16 for "rk4_fixed"), at most ``MAX_STEPS_LIMIT``.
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
            ``stats["native"]`` says which ran (and is part of the checkpoint
            fingerprint). The kernel carries J2 and the tides (their body
            positions computed in JAX once per step).
        physics_checks: check every chunk against physics (below) and the
            initial state against the state bounds. False only to study a failure.
        energy_check: "conserved" (|H(t) - H(0)| bounded), "dissipative"
            (H(t) - H(0) bounded above), None (no energy check), or "auto":
            conserved when ``params.damping_time`` is 0, else dissipative.
        energy_tolerance: the energy bound, as a fraction of the perturbation
            energy |H(0) - H_eq| (default 1e-3) ...
        energy_floor: ... plus this many joules (default 1 J; a start at rest has none).
        max_displacement: no node may move farther than this from its
            equilibrium (m); None: 0.1 L (10,000 km for the paper's tether).
            No node may go inside the Earth either.
        max_chunks: the most chunks a run may have (t1 / chunk_duration).
        max_memory_bytes: the most memory the saved output may take (estimated
            up front by :func:`estimate_memory`; default 2 GiB).

    Returns:
        A :class:`Simulation`.

    Raises:
        ValueError: invalid input, a limit exceeded, an initial state beyond
            the bounds (before anything is compiled).
        NoEquilibriumError: ``equilibrium`` is not feasible (the reason given).
        CheckpointError: ``checkpoint_dir`` holds a run with other inputs, or an
            unreadable manifest (a bad chunk file is dropped with a warning).
        MaxStepsError, NonFiniteError: the solve failed; the message says at
            which time, where and why.
        EnergyDriftError, StateBoundError: a chunk broke a physical bound; the
            message says when, in which chunk, and the cause.
        tether_jax.chunks.Interrupted: a KeyboardInterrupt, naming the chunk.
    """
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
    solvers, native = choose_solvers(native)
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

    max_chunks = count("max_chunks", max_chunks, 1, 10**9)
    n_chunks_exact = t1 / chunk_duration
    if n_chunks_exact > max_chunks + 1e-9:
        raise ValueError(
            f"chunk_duration = {chunk_duration:.6g} s splits t1 = {t1:.6g} s into {math.ceil(n_chunks_exact):.6g} "
            f"chunks, more than max_chunks = {max_chunks}: lengthen chunk_duration or raise max_chunks"
        )
    n_chunks = max(1, math.ceil(n_chunks_exact - 1e-9))
    chunk_len = t1 / n_chunks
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

    system = equilibrium.system(params)
    reference = make_reference(system, equilibrium.positions)
    e0 = float(_energy_jit(system, reference, y0))
    bounds = _physics_bounds(
        params, equilibrium, node_indices, e0, energy_check, energy_tolerance, energy_floor, max_displacement
    )
    if physics_checks:
        bounds.check_initial(y0.tether.displacements)
    if adaptive:
        solver_obj = solvers[solver]()
        # One tolerance per state component (diffrax broadcasts an array atol).
        atol_tree = SimState(
            TetherDeviation(
                jnp.full((n_nodes, 3), atol, jnp.float64), jnp.full((n_nodes, 3), velocity_atol, jnp.float64)
            ),
            # The tidal work (J) stays out of the error norm: an atol this large scales it to zero.
            jnp.asarray(1e300) if tides else None,
        )
        controller = diffrax.PIDController(rtol=rtol, atol=pack(atol_tree)[0])
        dt0_arr = None if dt0 is None else jnp.asarray(dt0)
    else:
        solver_obj = solvers["rk4_fixed"]()
        controller = diffrax.ConstantStepSize()
        dt0_arr = jnp.asarray(fixed_dt)

    fp = fingerprint(
        CHECKPOINT_FORMAT,
        # The tides' static choices (which bodies) are not array leaves: named here.
        [params.n_segments] + ([("tides", params.tides.moon, params.tides.sun)] if tides else []),
        (params, equilibrium.positions, equilibrium.masses, y0),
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
        bool(native),
    )  # not max_steps or the physics bounds: changing them to resume changes no finished chunk
    store = None
    if checkpoint_dir is not None:
        store = Checkpoints(
            checkpoint_dir,
            fp,
            n_chunks,
            fmt=CHECKPOINT_FORMAT,
            array_keys=_ARRAY_KEYS + (_TIDE_KEYS if tides else ()),
            scalar_keys=_SCALAR_KEYS,
            units=_UNITS,
        )
    records = store.load() if store is not None else []

    timing = {"compile": 0.0}
    first = len(records)
    node_idx = jnp.asarray(node_indices)

    def solve_chunk(k, y):
        ta, tb, ts = chunk_times(k, n_chunks, chunk_len, t1, saves_per_chunk)
        args = (y, jnp.asarray(ta), jnp.asarray(tb), jnp.asarray(ts), dt0_arr, system, reference, node_idx)
        args = (*args, solver_obj, controller, max_steps)
        if k == first:
            c0 = time.perf_counter()
            _solve_chunk.lower(*args).compile()
            timing["compile"] = time.perf_counter() - c0
        c0 = time.perf_counter()
        saved, t_end, y_end, ok, hit_max, stats = _solve_chunk(*args)
        saved = jax.block_until_ready(saved)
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
            **(
                {"tidal_work": np.asarray(saved[3]), "final_tidal_work": np.asarray(y_end.tidal_work)}
                if tides
                else {}
            ),
            "steps": int(stats["num_steps"]),
            "accepted_steps": int(stats["num_accepted_steps"]),
            "rejected_steps": int(stats["num_rejected_steps"]),
            "wall_time_s": time.perf_counter() - c0,
        }
        if bool(ok) and _all_finite(record):
            return record, y_end, None

        def rerun(t_end, args=args):
            return _solve_chunk(*args[:2], jnp.asarray(t_end), jnp.full_like(args[3], t_end), *args[4:])[2]

        record["initial_state"] = y
        failure = diagnose(record, bool(hit_max), system, reference, solver, max_steps, tb, fixed_dt, rerun)
        return record, y_end, failure

    from .chunks import run_chunks

    y_start = y0 if not records else _state_from_record(records[-1])
    start = time.perf_counter()
    records, failure = run_chunks(
        solve_chunk,
        y_start,
        records,
        n_chunks,
        store=store,
        check=bounds if physics_checks else None,
        progress=progress,
        desc=f"simulate {t1 / 3600:.3g} h",
        on_chunk=on_chunk,
    )
    wall_total = time.perf_counter() - start
    if failure is not None and throw:
        raise failure
    return _assemble(
        records,
        y0,
        e0,
        equilibrium,
        node_indices,
        solver,
        dt0 is None and adaptive,
        n_chunks,
        wall_total,
        timing["compile"],
        "successful" if failure is None else str(failure),
        native,
    )


def estimate_memory(n_chunks: int, saves_per_chunk: int, saved_nodes: int, n_nodes: int) -> float:
    """Bytes the saved output of a run takes (float64): every chunk's saves and final state, then
    the assembled arrays (a second copy of the saves)."""
    per_save = 8 * (6 * saved_nodes + 2)  # displacements, velocities, energy, time
    saves = n_chunks * saves_per_chunk + 1
    return float(2 * saves * per_save + n_chunks * 8 * 6 * n_nodes)


def _physics_bounds(params, eq, node_indices, e0, energy_check, tolerance, floor, max_displacement):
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


# ---------------------------------------------------------------- result assembly
def _assemble(
    records,
    y0,
    e0,
    equilibrium,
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
    energy = np.concatenate([[e0]] + (system_energy or []))
    tidal_work = None
    if y0.tidal_work is not None:
        tidal_work = np.concatenate([[float(y0.tidal_work)]] + [r["tidal_work"] for r in records])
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
        tidal_work=None if tidal_work is None else jnp.asarray(tidal_work),
        stats=stats,
        result=result,
    )


_energy_jit = eqx.filter_jit(
    lambda system, reference, y: perturbation_energy(
        system, reference, y.tether.displacements, y.tether.velocities
    )
)
