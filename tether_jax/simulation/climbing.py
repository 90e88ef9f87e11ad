"""A climbing elevator on the tether: :func:`climb` (MODEL.md sections 6-8, paper IV).

The state (:mod:`tether_jax.physics.climber`) is the tether's displacement from
its equilibrium and velocity, the elevators' positions, velocities, PI
integrals and drive work, and the damping's work. It is advanced by the same
jit-compiled diffrax solvers as the free tether (:mod:`tether_jax.integrate.methods`),
chunk by chunk (:mod:`tether_jax.integrate.chunks`), each chunk checkpointed
(:mod:`tether_jax.integrate.checkpoints`) so an interrupted climb resumes where it
stopped. Every ``save_interval`` the elevators' track, the counterweight, the
largest lateral and vertical node deflections and the energy are saved; every
``snapshot_interval`` the shape of the tether (every k-th node).

Units: SI (s, m, m/s, N, J).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._base.validate import positive_float
from ..equilibrium.chain import Equilibrium
from ..equilibrium.feasibility import ensure_feasible
from ..integrate.checkpoints import Checkpoints, fingerprint
from ..integrate.chunks import run_chunks
from ..integrate.options import (
    Checks,
    RunOptions,
    SaveOptions,
    SolveOptions,
    resolve_options,
)
from ..physics.climber import (
    Climber,
    stack_climbers,
)
from ..physics.elevator import Coupling, check_r_min
from ..physics.params import TetherParams
from ..physics.suppression import Suppression
from .climb_chunk import (
    SCALAR_FIELDS,
    compiled_climb_chunk,
    final_arrays,
    first_track,
    record_keys,
    state_from_record,
)
from .climb_result import Climb
from .climb_rosw import climb_engine, plan_steps, rosw_chunk_solver
from .climb_setup import (
    FIELD_UNITS,
    PAPER_RESIDUAL_TIME,
    ClimbBounds,
    check_climbers,
    choose_residual_time,
    climb_args,
    climb_failure,
    climb_stats,
    energy_balance,
    initial_climb_state,
    jump_times,
    paper_climber,
    plan_climb,
)
from .free import chunk_times

__all__ = ["CLIMB_FORMAT", "climb"]

CLIMB_FORMAT = "tether_jax.climb/1"


# ---------------------------------------------------------------- climb
def climb(
    params: TetherParams,
    equilibrium: Equilibrium,
    climbers: Climber | Sequence[Climber] | None = None,
    *,
    coupling: Coupling | None = None,
    settle: bool = True,
    residual_time: float = PAPER_RESIDUAL_TIME,
    t1: float | None = None,
    solve: SolveOptions | None = None,
    save: SaveOptions | None = None,
    run: RunOptions | None = None,
    checks: Checks | None = None,
    suppression: Suppression | None = None,
    **deprecated,
) -> Climb:
    """Simulate elevators climbing (or descending) the tether from its equilibrium (MODEL.md 6-8).

    Args:
        params: the tether.
        equilibrium: ``solve_equilibrium(params, latitude)``.
        climbers: one :class:`Climber`, a list (K climbers), or None for the
            paper's climber (:func:`paper_climber`: 50 m/s, 1000 kg, from 0.1 km
            to the GEO radius; ``paper_climber(equilibrium, params, speed=...,
            mass=...)`` for another speed or mass).
        coupling: the contact model (:class:`tether_jax.physics.elevator.Coupling`):
            R_min, the drive's reaction on the tether, parking.
        settle: start each climber at rest in its local static equilibrium
            (see :func:`initial_climb_state`).
        residual_time: time simulated after the last arrival (s); the paper's 140 h.
        t1: end time (s); default: the last arrival plus ``residual_time``.
        solve: a :class:`tether_jax.SolveOptions`, as :func:`tether_jax.simulate`
            but ``atol`` defaults to 1 m here and also bounds the elevators'
            positions and the PI integral, ``velocity_atol`` (default ``atol *
            omega_E``) all velocities. At the default atol of 1 m the studies'
            answers agree with a 100x tighter solve to 1e-5 (benchmarks/RESULTS.md);
            the step is then bound by stability, not accuracy. ``max_steps``:
            None allows a mean step of 1 ms. ``native``: step with the native climb
            kernel of :mod:`tether_jax.native.kernel` (the same tableau, tether
            field and climber terms in C++, tested equal to the JAX ones stage by
            stage; several times faster per step at n = 1000). None: when it is
            available and there are no tides; True: require it; False: the
            pure-JAX solvers (the reference, and the derivatives either way).
            ``stats["native"]`` says which ran.
        save: a :class:`tether_jax.SaveOptions`: ``chunk_duration`` (one compiled
            solve, progress tick and checkpoint per chunk; default 4 h),
            ``save_interval`` (the track saves, default 120 s),
            ``snapshot_interval`` (the tether-shape snapshots, default 3600 s),
            ``node_stride`` (snapshot every k-th node and the counterweight;
            None: about 200 nodes).
        run: a :class:`tether_jax.RunOptions`: ``checkpoint_dir`` (write each
            chunk there and resume from it), ``progress``, ``on_chunk``, ``throw``
            as :func:`tether_jax.simulate`; ``max_chunks`` (t1 / chunk_duration)
            and ``max_memory_bytes`` (the saved output, estimated up front by
            :func:`tether_jax.simulation.climb_limits.climb_memory`; default 2 GiB),
            both checked before anything is compiled (ValueError).
        checks: a :class:`tether_jax.Checks`: ``energy_tolerance`` stops the run
            when the energy balance (the Jacobi integral's change less the work of
            the drives and the damping) exceeds this fraction of the drives' work
            plus ten times the climbers' kink energy
            (:func:`tether_jax.physics.climber.kink_energy`, at least 1e6 J); None:
            no check. The coupling law leaves a balance of the order of the kink
            energy (docs/climb.md). ``max_displacement``: stop when a node moves
            farther than this from its equilibrium (m); default 0.1 L. A climber
            farther from its chord than a segment's length stops the run too.
        suppression: a :class:`tether_jax.physics.suppression.Suppression`: harvesting
            dampers and anchor motion (MODEL.md 10; None: neither). Their work is
            in the energy balance; the native kernel does not carry them (pure JAX).
        **deprecated: the keywords of before (``rtol=``, ``chunk_duration=``,
            ``checkpoint_dir=``, ``energy_tolerance=`` ..., and ``speed=``/``mass=``
            of the paper's climber) still work, with a DeprecationWarning.

    Returns:
        A :class:`tether_jax.simulation.climb_result.Climb`.
    """
    climbers = paper_climber_shim(params, equilibrium, climbers, deprecated)
    solve, save, run, checks = resolve_options("climb", solve, save, run, checks, deprecated)
    coupling = Coupling() if coupling is None else coupling
    if not isinstance(coupling, Coupling):
        raise ValueError(f"coupling must be a tether_jax.physics.elevator.Coupling, got {type(coupling).__name__}")
    ensure_feasible(params, equilibrium, "climb")
    check_r_min(coupling, params)
    if suppression is not None and not isinstance(suppression, Suppression):
        raise ValueError(f"suppression must be a tether_jax.physics.Suppression, got {type(suppression).__name__}")
    climbers = stack_climbers(climbers)
    system = equilibrium.system(params) if suppression is None else suppression.apply(equilibrium.system(params))
    solve, solvers, native, native_reason, max_dt = climb_engine(solve, params.n_segments, system, climbers, coupling)
    rosw = max_dt is not None  # the Rosenbrock-W engine: pure JAX (climb_rosw)
    check_climbers(params, equilibrium, climbers)
    residual_time = choose_residual_time(residual_time)
    arrival = float(np.max(np.asarray(climbers.profile.end_time)))
    t1 = positive_float("t1", arrival + residual_time if t1 is None else t1, "s")
    n_nodes = equilibrium.positions.shape[0]
    opts, snap_nodes = plan_climb(params, n_nodes, int(np.size(climbers.mass)), t1, solvers, solve, save, run)
    n_chunks = opts.chunks(t1)[0]

    y0 = initial_climb_state(params, equilibrium, climbers, coupling, settle=settle, suppression=suppression)
    args = climb_args(params, equilibrium, climbers, coupling, suppression)
    controller = opts.controller(y0, n_nodes, jump_times(climbers, coupling))

    # (ros2w's max_dt rides with fixed_dt, so that the explicit solvers' fingerprints are as before)
    choices = (settle, native, solve.solver, solve.dt0, (solve.fixed_dt, max_dt) if rosw else solve.fixed_dt)
    what = climbers if suppression is None else (climbers, suppression)  # (today's fingerprint unchanged)
    fp = _fingerprint(params, equilibrium, what, coupling, y0, choices, opts, t1, snap_nodes)
    store = _store(run.checkpoint_dir, n_chunks, fp, y0)
    records = store.load() if store is not None else []
    timing = {"compile": 0.0}
    energy0 = float(first_track(y0, args)["energy"])  # the Jacobi integral at t = 0
    if rosw:
        plan = plan_steps(
            climbers, np.asarray(args.geometry.arc), t1, n_chunks, opts.chunks(t1)[1], max_dt, float(coupling.r_min)
        )
        solve_chunk = rosw_chunk_solver(plan, _times(opts, t1), args, snap_nodes, energy0, len(records), timing)
    else:
        solve_chunk = _chunk_solver(
            opts, t1, solve.solver, y0, args, controller, snap_nodes, energy0, len(records), timing
        )
    y_start = y0 if not records else state_from_record(records[-1], y0.tidal_work is not None, y0)
    start = time.perf_counter()
    bounds = ClimbBounds.make(params, equilibrium, climbers, checks.energy_tolerance, checks.max_displacement)
    records, failure = run_chunks(
        solve_chunk,
        y_start,
        records,
        n_chunks,
        store=store,
        progress=run.progress,
        check=bounds.check,
        desc=f"climb {t1 / 3600:.4g} h",
        on_chunk=run.on_chunk,
    )
    if failure is not None and run.throw:
        raise failure
    stats = {
        "steps": sum(r["steps"] for r in records),
        "accepted_steps": sum(r["accepted_steps"] for r in records),
        "rejected_steps": sum(r["rejected_steps"] for r in records),
        **climb_stats(records, n_chunks, start, opts, native, compile_s=timing["compile"], native_reason=native_reason),
    }
    if rosw:
        stats.update(max_dt=max_dt, node_crossings=plan.crossings)
    return Climb.from_records(
        records, y0, args, snap_nodes, equilibrium, climbers, coupling, stats, failure, suppression
    )


def paper_climber_shim(params, equilibrium, climbers, deprecated: dict):
    """``climbers``, or the paper's climber of the deprecated ``speed=``/``mass=`` (popped from
    ``deprecated``, with a DeprecationWarning); None: the paper's climber."""
    old = {k: deprecated.pop(k) for k in ("speed", "mass") if k in deprecated}
    if old and climbers is not None:
        raise ValueError(
            f"{', '.join(old)} conflicts with climbers: speed and mass are the paper climber's, "
            "give climbers=tj.paper_climber(equilibrium, params, speed=..., mass=...) instead"
        )
    if old:
        warnings.warn(
            f"tether_jax.climb({', '.join(f'{k}=...' for k in old)}) is deprecated: pass "
            f"climbers=tj.paper_climber(equilibrium, params, {', '.join(f'{k}=...' for k in old)})",
            DeprecationWarning,
            stacklevel=3,
        )
    if climbers is None:
        return paper_climber(equilibrium, params, **old)
    return climbers


def _fingerprint(params, equilibrium, climbers, coupling, y0, choices, opts, t1, snap_nodes):
    """What a checkpointed climb chunk depends on (not max_steps or the physics bounds);
    ``choices`` = (settle, native, solver, dt0, fixed_dt) as given."""
    settle, native, solver, dt0, fixed_dt = choices
    n_chunks, _, saves, snaps = opts.chunks(t1)
    return fingerprint(
        CLIMB_FORMAT,
        [params.n_segments, coupling.parking, settle, native],
        (params, equilibrium.positions, equilibrium.masses, climbers, coupling, y0),
        t1,
        solver,
        opts.rtol,
        opts.atol,
        opts.velocity_atol,
        dt0,
        fixed_dt,
        n_chunks,
        saves,
        snaps,
        snap_nodes,
    )


def _store(checkpoint_dir, n_chunks: int, fp: str, y0) -> Checkpoints | None:
    if checkpoint_dir is None:
        return None
    track_keys, final_keys = record_keys(y0)
    return Checkpoints(
        checkpoint_dir,
        fp,
        n_chunks,
        fmt=CLIMB_FORMAT,
        array_keys=("ts", "snapshot_ts", "snapshots") + track_keys + final_keys,
        scalar_keys=SCALAR_FIELDS,
        units=FIELD_UNITS,
    )


def _times(opts, t1):
    """``times(k) = (start, end, save times, snapshot times)`` of chunk k (s)."""
    n_chunks, chunk_len, saves, snaps = opts.chunks(t1)

    def times(k):
        ta, tb, ts = chunk_times(k, n_chunks, chunk_len, t1, saves)
        return ta, tb, ts, chunk_times(k, n_chunks, chunk_len, t1, snaps)[2]

    return times


def _chunk_solver(opts, t1, solver, y0, args, controller, snap_nodes, energy0, first: int, timing: dict):
    """``solve_chunk(k, y) -> (record, final state, failure or None)`` for :func:`run_chunks`;
    the first chunk solved here also records the compile time in ``timing``."""
    n_chunks, chunk_len, saves, snaps = opts.chunks(t1)
    nodes_j = jnp.asarray(snap_nodes)

    def solve_chunk(k, y):
        ta, tb, ts = chunk_times(k, n_chunks, chunk_len, t1, saves)
        _, _, snap_ts = chunk_times(k, n_chunks, chunk_len, t1, snaps)
        call = (y, jnp.asarray(ta), jnp.asarray(tb), jnp.asarray(ts), jnp.asarray(snap_ts), opts.dt0, args)
        call = (*call, nodes_j, opts.solver_obj, controller, opts.max_steps)
        if k == first:
            c0 = time.perf_counter()
            compiled_climb_chunk.lower(*call).compile()
            timing["compile"] = time.perf_counter() - c0
        c0 = time.perf_counter()
        track, snap, t_end, y_end, ok, hit_max, stats = jax.block_until_ready(compiled_climb_chunk(*call))
        record = {
            "index": k,
            "t_start": ta,
            "t_end": float(t_end),
            "ts": ts,
            "snapshot_ts": snap_ts,
            "snapshots": np.asarray(snap),
        }
        track_keys, final_keys = record_keys(y)
        record.update({key: np.asarray(track[key]) for key in track_keys})
        record.update(final_arrays(y_end))
        record.update(
            steps=int(stats["num_steps"]),
            accepted_steps=int(stats["num_accepted_steps"]),
            rejected_steps=int(stats["num_rejected_steps"]),
            wall_time_s=time.perf_counter() - c0,
        )
        record["energy_balance"] = energy_balance(record, energy0)
        if bool(ok) and all(np.all(np.isfinite(record[key])) for key in track_keys + final_keys):
            return record, y_end, None
        return record, y_end, climb_failure(record, bool(hit_max), opts.max_steps, solver, tb)

    return solve_chunk


