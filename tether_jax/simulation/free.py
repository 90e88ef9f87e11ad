"""Nonlinear time simulation of the free tether: :func:`simulate` (MODEL.md sections 1-3).

The state (:mod:`tether_jax.integrate.state`) is the displacement from the equilibrium
and the velocity of every moving node. Solves are jit-compiled
:func:`diffrax.diffeqsolve` calls with the solvers of
:mod:`tether_jax.integrate.methods`, one per chunk of the time span
(:mod:`tether_jax.integrate.chunks`), on a flat component-major copy of the state; each
chunk's reduced output and final state can be written to a checkpoint
directory (:mod:`tether_jax.integrate.checkpoints`), and the same call resumes there. A
failed chunk is explained by :mod:`tether_jax.integrate.diagnosis`, and every solved
chunk is checked against physics there too (:class:`~tether_jax.integrate.diagnosis.PhysicsBounds`:
energy drift, runaway nodes, nodes inside the Earth) before it is kept.
The start is checked as well: the equilibrium must be feasible, the initial
state inside the bounds, and the run's chunks, steps and memory within the
stated limits, all before anything is compiled.

Units: SI (s, m, m/s, J).
"""

from __future__ import annotations

import time

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..equilibrium.chain import Equilibrium
from ..integrate.checkpoints import Checkpoints, fingerprint
from ..integrate.diagnosis import diagnose, state_from_record
from ..integrate.methods import SOLVERS, rhs_evaluations
from ..integrate.options import Checks, RunOptions, SaveOptions, SolveOptions, resolve_options
from ..integrate.setup import (  # noqa: F401  (chunk_times, estimate_memory, saved_nodes: re-exported)
    MAX_STEPS_LIMIT,
    RunPlan,
    chunk_times,
    estimate_memory,
    physics_bounds,
    plan_run,
    saved_nodes,
    start_state,
)
from ..integrate.state import SimState, TetherDeviation, component_major, flat_field, pack
from ..native.dispatch import NATIVE_SOLVERS, native_choice
from ..physics.dynamics import FreeArgs, make_reference, perturbation_energy
from ..physics.params import TetherParams
from .outcome import RunResult, Stats, result_item, result_name, result_of

# The option objects are re-exported here (their home is integrate/options.py) for tether_jax.simulation.free.
__all__ = [
    "CHECKPOINT_FORMAT",
    "MAX_STEPS_LIMIT",
    "Checks",
    "RunOptions",
    "SaveOptions",
    "Simulation",
    "SolveOptions",
    "estimate_memory",
    "simulate",
]

# /2: the manifest holds each chunk's SHA-256; the fingerprint includes the native/pure-JAX choice.
CHECKPOINT_FORMAT = "tether_jax.simulate/2"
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
        stats: a :class:`~tether_jax.simulation.outcome.Stats` (a mapping): steps,
            accepted_steps, rejected_steps, rhs_evaluations, chunks, chunks_done
            (int); wall_time_s, compile_time_s, solve_time_s (float, this call); native.
        result: a :class:`~tether_jax.simulation.outcome.RunResult` item:
            ``RunResult.successful`` (failures raise; with throw=False the
            failure's item). It also compares equal to its name (``"successful"``).
        message: "" when successful, else the failure's message (when, where, why).
    """

    ts: Float[Array, " T"]
    node_indices: Int[Array, " K"]
    reference_positions: Float[Array, "K 3"]
    displacements: Float[Array, "T K 3"]
    velocities: Float[Array, "T K 3"]
    energy: Float[Array, " T"]
    final_state: SimState
    stats: Stats = eqx.field(converter=Stats.of)
    result: RunResult = eqx.field(converter=result_item)
    tidal_work: Float[Array, " T"] | None = None
    message: str = eqx.field(default="", static=True)

    @property
    def result_name(self) -> str:
        """The name of :attr:`result`: "successful", "max_steps_reached", ... (as the JSON writes it)."""
        return result_name(self.result)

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
def _save(unpack, node_indices, t, y_flat, args):
    del t
    system, reference = args.system, args.reference
    y = component_major(unpack(y_flat))
    dev = y.tether
    saved = (
        dev.displacements[node_indices],
        dev.velocities[node_indices],
        perturbation_energy(system, reference, dev.displacements, dev.velocities),
    )
    return saved if y.tidal_work is None else (*saved, y.tidal_work)


def _save_fn(unpack, node_indices):
    # A pytree (node_indices a leaf), not a closure over the traced indices:
    # diffrax's caches keep the function, and a closure kept the tracer alive (issue 22).
    return jax.tree_util.Partial(_save, unpack, node_indices)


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
        args=FreeArgs(system, reference, reference.component_major()),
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
    solve: SolveOptions | None = None,
    save: SaveOptions | None = None,
    run: RunOptions | None = None,
    checks: Checks | None = None,
    **deprecated,
) -> Simulation:
    """Integrate the free tether from its equilibrium (plus a perturbation) over [0, t1] s.

    Args:
        params: the tether (its ``damping_time`` sets C_j = eta K_j).
        equilibrium: ``solve_equilibrium(params, latitude)``: the reference.
        t1: end time (s).
        y0: a full initial :class:`SimState`; otherwise built by
            :func:`initial_state` from ``displacement``, ``velocity`` and
            ``counterweight_offset`` (all optional; none = at rest at equilibrium).
        solve: a :class:`tether_jax.SolveOptions` (default ``SolveOptions()``,
            its ``atol`` 1e-6 here):

            - ``solver``: "dopri8" (default), "tsit5", "dopri5" (adaptive, PID step
              control) or "rk4_fixed" (classical RK4 at the constant step ``fixed_dt``,
              the paper's scheme). Dopri8 is the default because at these tolerances
              it took 2.6 times less time than Tsit5 at n = 1000 (benchmarks/RESULTS.md).
            - ``rtol``, ``atol``: error tolerances of the adaptive solvers; the error
              norm is the RMS over all displacement (m) and velocity (m/s) components,
              each scaled by its own ``atol_i + rtol |y_i|``. ``atol`` is the
              displacement's (m). (With tides the integrated tidal work rides on
              the steps the tether needs; it is not in the error norm.)
            - ``velocity_atol``: the velocities' absolute tolerance (m/s); None uses
              ``atol * omega_E``. A mode of angular frequency w carries as much
              energy in a velocity error dv as in a displacement error w dv; the
              slow pendular and bending modes that matter here have w of order
              omega_E (periods of 4-150 h), so an equal m/s tolerance would let
              their kinetic energy drift 1e4 times more than their potential.
            - ``dt0``: first step (s); None lets diffrax choose. ``fixed_dt``: the
              constant step of "rk4_fixed" (s); the paper's is 0.05 s.
            - ``max_steps``: step limit per chunk; None allows a mean step of 1 ms
              (the constant steps plus 16 for "rk4_fixed"), at most ``MAX_STEPS_LIMIT``.
            - ``native``: step with the native CPU kernel of :mod:`tether_jax.native.kernel`
              (the same tableau and vector field in C++; 2-3x faster per step at
              n = 1000). None: when it is available (it needs a C++ compiler and
              the CPU backend); True: require it (error if unavailable); False:
              the pure-JAX solvers. Results agree to round-off either way;
              ``stats["native"]`` says which ran (and is part of the checkpoint
              fingerprint). The kernel carries J2 and the tides (their body
              positions computed in JAX once per step).
        save: a :class:`tether_jax.SaveOptions`: ``chunk_duration`` (default 1 h:
            the span is split into ceil(t1 / chunk_duration) equal chunks, each one
            compiled solve, a progress tick and a checkpoint), ``saves_per_chunk``
            (default 60 equally spaced save times per chunk, the chunk's end
            included), ``node_stride`` (save every k-th tether node and the
            counterweight; None saves all nodes when N <= 101, else about 100).
        run: a :class:`tether_jax.RunOptions`:

            - ``checkpoint_dir``: write each chunk's output there (atomically) and
              resume from the last finished chunk when called again with the same inputs.
            - ``progress``: a tqdm bar over chunks; None shows it on a terminal when
              there is more than one chunk.
            - ``on_chunk``: called as ``on_chunk(index, record)`` after each chunk is
              finished (and written); for logging, or to interrupt a run.
            - ``throw``: raise :class:`SimulationError` on failure (default); False
              returns what was finished with ``result`` the failure's item and
              ``message`` its message (never labelled successful).
            - ``max_chunks`` (default 10,000), ``max_memory_bytes`` (the most memory
              the saved output may take, estimated up front by :func:`estimate_memory`;
              default 2 GiB).
        checks: a :class:`tether_jax.Checks`:

            - ``physics_checks``: check every chunk against physics (below) and the
              initial state against the state bounds. False only to study a failure.
            - ``energy_check``: "conserved" (|H(t) - H(0)| bounded), "dissipative"
              (H(t) - H(0) bounded above), None (no energy check), or "auto":
              conserved when ``params.damping_time`` is 0, else dissipative.
            - ``energy_tolerance``: the energy bound, as a fraction of the
              perturbation energy |H(0) - H_eq| (default 1e-3) plus ``energy_floor``
              joules (default 1 J; a start at rest has none).
            - ``max_displacement``: no node may move farther than this from its
              equilibrium (m); None: 0.1 L (10,000 km for the paper's tether).
              No node may go inside the Earth either.
        **deprecated: the keywords of before (``rtol=``, ``chunk_duration=``,
            ``checkpoint_dir=``, ``energy_check=`` ...: every field of the four
            objects) still work, mapped onto the objects with a DeprecationWarning.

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
        tether_jax.integrate.chunks.Interrupted: a KeyboardInterrupt, naming the chunk.
    """
    solve, save, run, checks = resolve_options("simulate", solve, save, run, checks, deprecated)
    plan = plan_run(params, equilibrium, t1, solve, save, run)
    system = equilibrium.system(params)
    native, native_reason = native_choice(solve.native, system)
    solvers = NATIVE_SOLVERS if native else SOLVERS
    y0 = start_state(params, equilibrium, y0, displacement, velocity, counterweight_offset)
    reference = make_reference(system, equilibrium.positions)
    e0 = float(_energy_jit(system, reference, y0))
    bounds = physics_bounds(
        params,
        equilibrium,
        plan.node_indices,
        e0,
        checks.energy_check,
        checks.energy_tolerance,
        checks.energy_floor,
        checks.max_displacement,
    )
    if checks.physics_checks:
        bounds.check_initial(y0.tether.displacements)
    store = None
    if run.checkpoint_dir is not None:
        store = Checkpoints(
            run.checkpoint_dir,
            _fingerprint(plan, params, equilibrium, y0, native),
            plan.n_chunks,
            fmt=CHECKPOINT_FORMAT,
            array_keys=_ARRAY_KEYS + (_TIDE_KEYS if params.tides is not None else ()),
            scalar_keys=_SCALAR_KEYS,
            units=_UNITS,
        )
    records = store.load() if store is not None else []
    timing = {"compile": 0.0}
    solve_chunk = _chunk_solver(plan, solvers, system, reference, y0, len(records), timing)

    from ..integrate.chunks import run_chunks

    start = time.perf_counter()
    records, failure = run_chunks(
        solve_chunk,
        y0 if not records else state_from_record(records[-1]),
        records,
        plan.n_chunks,
        store=store,
        check=bounds if checks.physics_checks else None,
        progress=run.progress,
        desc=f"simulate {plan.t1 / 3600:.3g} h",
        on_chunk=run.on_chunk,
    )
    wall_total = time.perf_counter() - start
    if failure is not None and run.throw:
        raise failure
    return _assemble(
        records,
        y0,
        e0,
        equilibrium,
        plan.node_indices,
        plan.solver,
        plan.dt0 is None and plan.adaptive,
        plan.n_chunks,
        wall_total,
        timing["compile"],
        failure,
        native,
        native_reason,
    )


def _fingerprint(plan: RunPlan, params, equilibrium, y0, native) -> str:
    """What a checkpointed chunk depends on: not max_steps or the physics bounds (changing them
    to resume changes no finished chunk)."""
    tides = params.tides is not None
    return fingerprint(
        CHECKPOINT_FORMAT,
        # The tides' static choices (which bodies) are not array leaves: named here.
        [params.n_segments] + ([("tides", params.tides.moon, params.tides.sun)] if tides else []),
        (params, equilibrium.positions, equilibrium.masses, y0),
        plan.t1,
        plan.solver,
        plan.rtol,
        plan.atol,
        plan.velocity_atol,
        plan.dt0,
        plan.fixed_dt,
        plan.n_chunks,
        plan.saves_per_chunk,
        plan.node_indices,
        bool(native),
    )


def _step_control(plan: RunPlan, solvers, n_nodes: int, tides: bool):
    """(solver, step-size controller, first step) of a run."""
    if not plan.adaptive:
        return solvers["rk4_fixed"](), diffrax.ConstantStepSize(), jnp.asarray(plan.fixed_dt)
    # One tolerance per state component (diffrax broadcasts an array atol).
    atol_tree = SimState(
        TetherDeviation(
            jnp.full((n_nodes, 3), plan.atol, jnp.float64),
            jnp.full((n_nodes, 3), plan.velocity_atol, jnp.float64),
        ),
        # The tidal work (J) stays out of the error norm: an atol this large scales it to zero.
        jnp.asarray(1e300) if tides else None,
    )
    controller = diffrax.PIDController(rtol=plan.rtol, atol=pack(atol_tree)[0])
    return solvers[plan.solver](), controller, None if plan.dt0 is None else jnp.asarray(plan.dt0)


def _chunk_solver(plan: RunPlan, solvers, system, reference, y0, first: int, timing: dict):
    """``solve_chunk(k, y) -> (record, final state, failure or None)`` for :func:`run_chunks`;
    the first chunk solved here also records the compile time in ``timing``."""
    tides = y0.tidal_work is not None
    solver_obj, controller, dt0_arr = _step_control(plan, solvers, y0.tether.displacements.shape[0], tides)
    node_idx = jnp.asarray(plan.node_indices)

    def solve_chunk(k, y):
        ta, tb, ts = chunk_times(k, plan.n_chunks, plan.chunk_len, plan.t1, plan.saves_per_chunk)
        args = (y, jnp.asarray(ta), jnp.asarray(tb), jnp.asarray(ts), dt0_arr, system, reference, node_idx)
        args = (*args, solver_obj, controller, plan.max_steps)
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
        failure = diagnose(
            record, bool(hit_max), system, reference, plan.solver, plan.max_steps, tb, plan.fixed_dt, rerun
        )
        return record, y_end, failure

    return solve_chunk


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
    failure,
    native,
    native_reason=None,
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
        final = state_from_record(records[-1])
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
        "native_reason": native_reason,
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
        result=result_of(failure),
        message="" if failure is None else str(failure),
    )


_energy_jit = eqx.filter_jit(
    lambda system, reference, y: perturbation_energy(
        system, reference, y.tether.displacements, y.tether.velocities
    )
)
