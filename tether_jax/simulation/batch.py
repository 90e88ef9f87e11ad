"""Many climbs as one computation: :func:`climb_batch`, the batched :func:`tether_jax.climb` (issue 11).

Each chunk of the run is one jit-compiled ``vmap`` of the climb's chunk solve
(:func:`tether_jax.simulation.climbing._solve_chunk`) over the cases, the batch sharded over
every device (and process) by :func:`tether_jax.integrate.batching.run_batched`. Every case
has its own state, equilibrium, climbers, coupling leaves, jump times, step
size and contact springs: the contact search is a pure function of each
case's state, so a case switches segments on its own (cases that sit on
different springs at the same time give the answers of their single runs,
tested). All cases of one batch share n, the number of climbers K, the
parking law and the solver options (shapes and static choices).

Times: every case runs to the longest end time of the batch (its arrival
plus its ``residual_time``, or ``t1``) on one shared time grid; each case's
result (:meth:`ClimbBatch.case`) is cut at its own end, so its residual is
taken over its own [arrival, arrival + residual_time] window.

Failures are per case, never exceptions: a case that runs out of steps,
turns non-finite or leaves the physical bounds of :func:`climb` is marked
with its code and message (:data:`CASE_CODES`); its rows from the failing
chunk on are NaN (as :func:`climb` with ``throw=False`` keeps only the
chunks that finished), it restarts from its initial state so the batch stays
finite, and the others go on. Checkpoints hold the whole batch per chunk, so
a long sweep resumes where it stopped.

The per-case set-up (the settled start point of each climber, the jump
times) is NumPy on the host, milliseconds per case; the solves are one
compiled computation per chunk for the whole batch.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import jax
import numpy as np

from .._base.validate import positive_float
from ..equilibrium.chain import Equilibrium
from ..equilibrium.feasibility import ensure_feasible
from ..integrate.checkpoints import fingerprint
from ..integrate.chunks import run_chunks
from ..integrate.options import (
    Checks,
    RunOptions,
    SaveOptions,
    SolveOptions,
    resolve_options,
)
from ..physics.climber import Climber, stack_climbers
from ..physics.elevator import Coupling, check_r_min
from ..physics.params import TetherParams
from .batch_chunks import CLIMB_BATCH_FORMAT, BatchChunks, open_store
from .batch_result import CASE_CODES, ClimbBatch, assemble
from .batch_rosw import RosWBatchChunks
from .climb_rosw import climb_engine
from .climb_setup import (
    PAPER_RESIDUAL_TIME,
    ClimbBounds,
    check_climbers,
    choose_residual_time,
    climb_args,
    climb_stats,
    initial_climb_state,
    jump_times,
    plan_climb,
)

__all__ = ["CASE_CODES", "CLIMB_BATCH_FORMAT", "ClimbBatch", "climb_batch"]


def _stack(trees):
    return jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(v) for v in x]), *trees)


def _per_case(name, value, size, kind):
    if isinstance(value, kind) or value is None:
        return [value] * size
    value = list(value)
    if len(value) != size:
        raise ValueError(f"{name} has {len(value)} entries for {size} cases: give one, or one per case")
    return value


def climb_batch(
    params: TetherParams | Sequence[TetherParams],
    equilibria: Sequence[Equilibrium],
    climbers: Sequence[Climber | Sequence[Climber]],
    couplings: Coupling | Sequence[Coupling] | None = None,
    *,
    settle: bool = True,
    residual_time: float | Sequence[float] = PAPER_RESIDUAL_TIME,
    t1: float | None = None,
    solve: SolveOptions | None = None,
    save: SaveOptions | None = None,
    run: RunOptions | None = None,
    checks: Checks | None = None,
    devices=None,
    **deprecated,
) -> ClimbBatch:
    """Simulate B climbs at once, one compiled computation per chunk, sharded over devices.

    Args:
        params: the tether, one for all cases or one per case (equal ``n_segments``).
        equilibria: one feasible equilibrium per case (``solve_equilibrium(params_i, latitude_i)``).
        climbers: per case, a :class:`Climber` or a list of K (equal K for all cases).
        couplings: one :class:`Coupling` for all, or one per case (equal ``parking``).
        residual_time: time parked after each case's last arrival (s), one or one per case.
        t1: the end time of every case (s); default: each case's arrival plus its residual time.
        solve, save, checks: as :func:`tether_jax.climb` (shared by every case).
        run: as :func:`tether_jax.climb` but without ``throw`` (a batch never
            raises for a case: ``status``/``messages`` carry it);
            ``max_memory_bytes`` is for the whole batch (checked before anything is compiled).
        devices: the mesh's devices (default: all, of every process).
        **deprecated: the keywords of before, with a DeprecationWarning (as :func:`tether_jax.climb`).

    Returns:
        A :class:`ClimbBatch`; ``status``/``messages`` say per case whether it finished.

    Raises:
        ValueError: bad inputs (before anything is compiled), an infeasible
            equilibrium, or cases that cannot share one batch (n, K, parking).
    """
    solve, save, run, checks = resolve_options("climb_batch", solve, save, run, checks, deprecated)
    equilibria = list(equilibria)
    size = len(equilibria)
    params_l, climbers_l, couplings_l, residual_l = _validated(
        params, equilibria, climbers, couplings, residual_time
    )
    solve, solvers, native, native_reason, max_dt = climb_engine(
        solve, params_l[0].n_segments, equilibria[0].system(params_l[0]), climbers_l[0], couplings_l[0]
    )
    rosw = max_dt is not None  # the Rosenbrock-W engine, each case on its own step plan (batch_rosw)
    arrivals = [float(np.max(np.asarray(cl.profile.end_time))) for cl in climbers_l]
    ends = np.array([a + r if t1 is None else float(t1) for a, r in zip(arrivals, residual_l, strict=True)])
    t_run = positive_float("t1", float(np.max(ends)), "s")
    n_nodes = equilibria[0].positions.shape[0]
    n_climbers = int(np.size(climbers_l[0].mass))
    opts, snap_nodes = plan_climb(params_l[0], n_nodes, n_climbers, t_run, solvers, solve, save, run, size)
    n_chunks, chunk_len, saves, snaps = opts.chunks(t_run)

    y0, args, controller, batched_jumps, bounds = _batch_state(
        params_l, equilibria, climbers_l, couplings_l, settle, opts, checks
    )

    fp = fingerprint(
        CLIMB_BATCH_FORMAT,
        [params_l[0].n_segments, couplings_l[0].parking, settle, native, size],
        (
            params_l,
            [eq.positions for eq in equilibria],
            [eq.masses for eq in equilibria],
            climbers_l,
            couplings_l,
            y0,
        ),
        ends,
        solve.solver,
        (opts.rtol, opts.atol, opts.velocity_atol, solve.dt0, (solve.fixed_dt, max_dt) if rosw else solve.fixed_dt),
        (n_chunks, saves, snaps),
        snap_nodes,
    )
    store, records = open_store(run.checkpoint_dir, fp, n_chunks)
    start = time.perf_counter()
    times = (n_chunks, chunk_len, t_run, saves, snaps)
    if rosw:
        solve_chunks = RosWBatchChunks(
            y0, args, climbers_l, opts, bounds, times, snap_nodes, records, devices, max_dt
        )
    else:
        solve_chunks = BatchChunks(
            y0, args, batched_jumps, controller, opts, bounds, times, snap_nodes, records, devices
        )
    records, _ = run_chunks(
        solve_chunks,
        solve_chunks.start(records),
        records,
        n_chunks,
        store=store,
        progress=run.progress,
        desc=f"{size} climbs {t_run / 3600:.4g} h",
        on_chunk=run.on_chunk,
    )
    stats = {
        **climb_stats(
            records, n_chunks, start, opts, native, first_s=records[0]["wall_time_s"] if records else 0.0,
            native_reason=native_reason,
        ),  # fmt: skip
        "devices": len(jax.devices()) if devices is None else len(list(devices)),
        "processes": jax.process_count(),
    }
    if rosw:
        stats.update(max_dt=max_dt)
    return assemble(
        records, solve_chunks.first, y0, args, snap_nodes, equilibria, climbers_l, ends, solve_chunks.cases, stats
    )


def _validated(params, equilibria, climbers, couplings, residual_time):
    """Per-case lists (params, stacked climbers, couplings, residual times), every input checked."""
    size = len(equilibria)
    if size == 0:
        raise ValueError("climb_batch: no cases (equilibria is empty)")
    params_l = _per_case("params", params, size, TetherParams)
    couplings_l = [Coupling() if c is None else c for c in _per_case("couplings", couplings, size, Coupling)]
    residual_l = [choose_residual_time(r) for r in _per_case("residual_time", residual_time, size, (int, float))]
    climbers = list(climbers)
    if len(climbers) != size:
        raise ValueError(f"climbers has {len(climbers)} entries for {size} cases: give one per case")
    climbers_l = [stack_climbers(c) for c in climbers]
    for i, (p, eq, cl, cp) in enumerate(zip(params_l, equilibria, climbers_l, couplings_l, strict=True)):
        if not isinstance(cp, Coupling):
            raise ValueError(
                f"couplings[{i}] must be a tether_jax.physics.elevator.Coupling, got {type(cp).__name__}"
            )
        ensure_feasible(p, eq, f"climb_batch (case {i})")
        check_r_min(cp, p)
        check_climbers(p, eq, cl)
    _check_shared(params_l, climbers_l, couplings_l)
    return params_l, climbers_l, couplings_l, residual_l


def _batch_state(params_l, equilibria, climbers_l, couplings_l, settle, opts, checks):
    """The batch's (y0, args, controller, jump times, bounds): each case's set-up (host), stacked."""
    n_nodes = equilibria[0].positions.shape[0]
    y0s = [
        initial_climb_state(p, eq, cl, cp, settle=settle)
        for p, eq, cl, cp in zip(params_l, equilibria, climbers_l, couplings_l, strict=True)
    ]
    args_l = [
        climb_args(p, eq, cl, cp)
        for p, eq, cl, cp in zip(params_l, equilibria, climbers_l, couplings_l, strict=True)
    ]
    jumps_l = [jump_times(cl, cp) for cl, cp in zip(climbers_l, couplings_l, strict=True)]
    controller = opts.controller(y0s[0], n_nodes, jumps_l[0])
    batched_jumps = None
    if jumps_l[0] and opts.adaptive:
        batched_jumps = np.stack([np.sort(np.asarray(j, np.float64)) for j in jumps_l])
    y0 = _stack(y0s)
    args = _stack(args_l)
    bounds = [
        ClimbBounds.make(p, eq, cl, checks.energy_tolerance, checks.max_displacement)
        for p, eq, cl in zip(params_l, equilibria, climbers_l, strict=True)
    ]

    return y0, args, controller, batched_jumps, bounds


def _check_shared(params_l, climbers_l, couplings_l) -> None:
    """Refuse cases that cannot be one batch (their shapes or static choices differ)."""
    for name, values in (
        ("n_segments", [p.n_segments for p in params_l]),
        ("the number of climbers", [int(np.size(c.mass)) for c in climbers_l]),
        ("Coupling.parking", [c.parking for c in couplings_l]),
        (
            "the perturbations (J2, tides)",
            [jax.tree_util.tree_structure((p.earth, p.tides)) for p in params_l],
        ),
    ):
        if any(v != values[0] for v in values[1:]):
            raise ValueError(
                f"climb_batch: {name} differs between cases; one batch needs the same value for all "
                "(run one batch per value)"
            )
