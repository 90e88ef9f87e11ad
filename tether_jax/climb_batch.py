"""Many climbs as one computation: :func:`climb_batch`, the batched :func:`tether_jax.climb` (issue 11).

Each chunk of the run is one jit-compiled ``vmap`` of the climb's chunk solve
(:func:`tether_jax.climbing._solve_chunk`) over the cases, the batch sharded over
every device (and process) by :func:`tether_jax.batching.run_batched`. Every case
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

import os
import time
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .batching import run_batched
from .checkpoints import Checkpoints, fingerprint
from .chunks import run_chunks
from .climb_dynamics import Climber, stack_climbers
from .climb_result import Climb
from .climbing import (
    _FINAL,
    _SCALARS,
    _TRACK,
    _UNITS,
    PAPER_RESIDUAL_TIME,
    ClimbBounds,
    _check_climbers,
    _chunk,
    _climb_solvers,
    _failure,
    _final_arrays,
    _residual_time,
    _SolveOptions,
    _state_from_record,
    _track_fn,
    climb_args,
    energy_balance,
    initial_climb_state,
    jump_times,
    snapshot_nodes,
)
from .diagnosis import EnergyDriftError, MaxStepsError, NonFiniteError, StateBoundError
from .elevator import Coupling
from .equilibrium import Equilibrium, ensure_feasible
from .params import TetherParams
from .simulation import chunk_times
from .state import pack

__all__ = ["CASE_CODES", "CLIMB_BATCH_FORMAT", "ClimbBatch", "climb_batch"]

CLIMB_BATCH_FORMAT = "tether_jax.climb_batch/1"

#: The result code of each case of a batch, by index.
CASE_CODES = ("successful", "max_steps_reached", "non_finite", "energy_drift", "state_bound", "solver_failed")

_FIRST = "first_"  # prefix of the track at t = 0 in every record
_CASE_ARRAYS = (
    "case_steps",
    "case_accepted",
    "case_rejected",
    "case_t_end",
    "case_status",
    "case_message",
    "case_failed_at",
)


def _code(err) -> int:
    if isinstance(err, MaxStepsError) and "max_steps" in str(err):
        return CASE_CODES.index("max_steps_reached")
    if isinstance(err, NonFiniteError):
        return CASE_CODES.index("non_finite")
    if isinstance(err, EnergyDriftError):
        return CASE_CODES.index("energy_drift")
    if isinstance(err, StateBoundError):
        return CASE_CODES.index("state_bound")
    return CASE_CODES.index("solver_failed")


# ---------------------------------------------------------------- the compiled pieces
def _chunk_case(case, shared):
    """One case's chunk (vmapped and sharded by run_batched): the solve, then its track.

    The track quantities are evaluated on the saved states after the solve
    (not in its save loop as :func:`climb` does: under ``vmap`` that compiled
    about 5x slower); the same states, the same functions. ``first`` is the
    track at the chunk's start (the first row of the result, from chunk 0).
    """
    y, args, jumps = case
    t0, t1, ts, snap_ts, dt0, snap_nodes, solver, controller, max_steps = shared
    if jumps is not None:
        controller = eqx.tree_at(lambda c: c.jump_ts, controller, jumps)
    states, snaps, t_end, y_end, ok, hit_max, stats = _chunk(
        y, t0, t1, ts, snap_ts, dt0, args, snap_nodes, solver, controller, max_steps, track=False
    )
    y_flat, unpack = pack(y)
    fn = _track_fn(unpack, args)
    track = jax.vmap(lambda t, s: fn(t, s, None))(ts, states)
    first = fn(t0, y_flat, None)
    return track, first, snaps, t_end, y_end, ok, hit_max, stats


def _batch_final_arrays(y, size: int) -> dict:
    """:func:`_final_arrays` of a batched state, every entry with the case first (no tides: zero work)."""
    out = _final_arrays(y)
    out["final_tidal_work"] = np.broadcast_to(np.asarray(out["final_tidal_work"], np.float64), (size,)).copy()
    return out


def _stack(trees):
    return jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(v) for v in x]), *trees)


def _per_case(name, value, size, kind):
    if isinstance(value, kind) or value is None:
        return [value] * size
    value = list(value)
    if len(value) != size:
        raise ValueError(f"{name} has {len(value)} entries for {size} cases: give one, or one per case")
    return value


# ---------------------------------------------------------------- the result
class ClimbBatch(eqx.Module):
    """The climbs of a batch (NumPy arrays, the case first; SI units).

    Attributes:
        ts: (T,) the shared track save times, t = 0 first (s).
        track: each (B, T, ...): the series of :class:`tether_jax.climb_result.Climb`'s track.
        snapshot_ts: (S,) snapshot times (s).
        snapshot_nodes: (M,) the snapshot nodes (counterweight last).
        snapshot_reference: (B, M, 3) their equilibrium positions (m).
        snapshots: (B, S, M, 3) their displacements from equilibrium (m).
        anchors, verticals: (B, 3).
        start_times, arrival_times: (B, K) (s).
        end_times: (B,) where each case's own run ends (s): arrival plus its
            residual time, or ``t1``.
        latitudes_deg: (B,).
        status: (B,) the result codes (:data:`CASE_CODES`); messages: (B,)
            the failure's message ("" when successful).
        failed_at: (B,) the start of the chunk where a case failed (its data
            end there; NaN when successful) (s).
        steps, rejected_steps: (B,) per case.
        stats: chunks, wall/solve time (s), solver, tolerances, native, devices.
    """

    ts: np.ndarray
    track: dict
    snapshot_ts: np.ndarray
    snapshot_nodes: np.ndarray
    snapshot_reference: np.ndarray
    snapshots: np.ndarray
    anchors: np.ndarray
    verticals: np.ndarray
    start_times: np.ndarray
    arrival_times: np.ndarray
    end_times: np.ndarray
    latitudes_deg: np.ndarray
    status: np.ndarray
    messages: np.ndarray
    failed_at: np.ndarray
    steps: np.ndarray
    rejected_steps: np.ndarray
    stats: dict = eqx.field(static=True)

    @property
    def size(self) -> int:
        return int(self.end_times.shape[0])

    @property
    def successful(self) -> np.ndarray:
        return self.status == "successful"

    def case(self, i: int) -> Climb:
        """Case ``i`` as a :class:`Climb`, cut at its own end time (and at its failure, if it failed)."""
        end = float(self.end_times[i])
        if np.isfinite(self.failed_at[i]):
            end = min(end, float(self.failed_at[i]))
        keep = self.ts <= end * (1 + 1e-12)
        keep_snap = self.snapshot_ts <= end * (1 + 1e-12)
        stats = {
            "steps": int(self.steps[i]),
            "rejected_steps": int(self.rejected_steps[i]),
            "wall_time_s": float(self.stats["wall_time_s"]) / max(self.size, 1),
            "batch_wall_time_s": float(self.stats["wall_time_s"]),
            **{k: self.stats[k] for k in ("solver", "rtol", "atol", "native")},
        }
        result = "successful" if self.status[i] == "successful" else str(self.messages[i])
        return Climb(
            ts=self.ts[keep],
            track={k: v[i][keep] for k, v in self.track.items()},
            snapshot_ts=self.snapshot_ts[keep_snap],
            snapshot_nodes=self.snapshot_nodes,
            snapshot_reference=self.snapshot_reference[i],
            snapshots=self.snapshots[i][keep_snap],
            anchor=self.anchors[i],
            vertical=self.verticals[i],
            start_times=self.start_times[i],
            arrival_times=self.arrival_times[i],
            latitude_deg=float(self.latitudes_deg[i]),
            final_state=None,
            stats=stats,
            result=result,
        )


# ---------------------------------------------------------------- the batched climb
def climb_batch(
    params: TetherParams | Sequence[TetherParams],
    equilibria: Sequence[Equilibrium],
    climbers: Sequence[Climber | Sequence[Climber]],
    couplings: Coupling | Sequence[Coupling] | None = None,
    *,
    settle: bool = True,
    residual_time: float | Sequence[float] = PAPER_RESIDUAL_TIME,
    t1: float | None = None,
    solver: str = "dopri8",
    rtol: float = 1e-8,
    atol: float = 1.0,
    velocity_atol: float | None = None,
    dt0: float | None = None,
    fixed_dt: float = 0.05,
    chunk_duration: float = 4 * 3600.0,
    save_interval: float = 120.0,
    snapshot_interval: float = 3600.0,
    node_stride: int | None = None,
    max_steps: int | None = None,
    checkpoint_dir: str | os.PathLike | None = None,
    progress: bool | None = None,
    on_chunk: Callable[[int, dict], None] | None = None,
    native: bool | None = None,
    energy_tolerance: float | None = 1e-3,
    max_displacement: float | None = None,
    devices=None,
) -> ClimbBatch:
    """Simulate B climbs at once, one compiled computation per chunk, sharded over devices.

    Args:
        params: the tether, one for all cases or one per case (equal ``n_segments``).
        equilibria: one feasible equilibrium per case (``solve_equilibrium(params_i, latitude_i)``).
        climbers: per case, a :class:`Climber` or a list of K (equal K for all cases).
        couplings: one :class:`Coupling` for all, or one per case (equal ``parking``).
        residual_time: time parked after each case's last arrival (s), one or one per case.
        t1: the end time of every case (s); default: each case's arrival plus its residual time.
        devices: the mesh's devices (default: all, of every process).
        others: as :func:`tether_jax.climbing.climb`.

    Returns:
        A :class:`ClimbBatch`; ``status``/``messages`` say per case whether it finished.

    Raises:
        ValueError: bad inputs (before anything is compiled), an infeasible
            equilibrium, or cases that cannot share one batch (n, K, parking).
    """
    equilibria = list(equilibria)
    size = len(equilibria)
    if size == 0:
        raise ValueError("climb_batch: no cases (equilibria is empty)")
    params_l = _per_case("params", params, size, TetherParams)
    couplings_l = [Coupling() if c is None else c for c in _per_case("couplings", couplings, size, Coupling)]
    residual_l = [_residual_time(r) for r in _per_case("residual_time", residual_time, size, (int, float))]
    climbers = list(climbers)
    if len(climbers) != size:
        raise ValueError(f"climbers has {len(climbers)} entries for {size} cases: give one per case")
    climbers_l = [stack_climbers(c) for c in climbers]
    for i, (p, eq, cl, cp) in enumerate(zip(params_l, equilibria, climbers_l, couplings_l, strict=True)):
        if not isinstance(cp, Coupling):
            raise ValueError(
                f"couplings[{i}] must be a tether_jax.elevator.Coupling, got {type(cp).__name__}"
            )
        ensure_feasible(p, eq, f"climb_batch (case {i})")
        _check_climbers(p, eq, cl)
    _check_shared(params_l, climbers_l, couplings_l)
    solvers, native = _climb_solvers(native, params_l[0])
    arrivals = [float(np.max(np.asarray(cl.profile.end_time))) for cl in climbers_l]
    ends = np.array([a + r if t1 is None else float(t1) for a, r in zip(arrivals, residual_l, strict=True)])
    from ._validate import positive_float

    t_run = positive_float("t1", float(np.max(ends)), "s")
    opts = _SolveOptions.make(
        params_l[0],
        solvers,
        solver=solver,
        rtol=rtol,
        atol=atol,
        velocity_atol=velocity_atol,
        dt0=dt0,
        fixed_dt=fixed_dt,
        chunk_duration=chunk_duration,
        save_interval=save_interval,
        snapshot_interval=snapshot_interval,
        max_steps=max_steps,
    )
    n_chunks, chunk_len, saves, snaps = opts.chunks(t_run)
    n_nodes = equilibria[0].positions.shape[0]
    snap_nodes = snapshot_nodes(n_nodes, node_stride)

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
        ClimbBounds.make(p, eq, cl, energy_tolerance, max_displacement)
        for p, eq, cl in zip(params_l, equilibria, climbers_l, strict=True)
    ]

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
    store, records = _open_store(checkpoint_dir, fp, n_chunks)
    start = time.perf_counter()
    # The track at t = 0 (the result's first row; its energy is E(0) of the balance):
    # from chunk 0's call, carried by every record so that a resumed run has it.
    saved = {"first": {key: records[-1][_FIRST + key] for key in _TRACK}} if records else {}
    nodes_j = jnp.asarray(snap_nodes)
    cases = {
        "status": np.zeros(size, int),
        "message": np.full(size, "", dtype="<U1024"),
        "failed_at": np.full(size, np.nan),
    }
    if records:
        last = records[-1]
        cases = {
            "status": np.asarray(last["case_status"]).astype(int),
            "message": np.asarray(last["case_message"]),
            "failed_at": np.asarray(last["case_failed_at"], float),
        }
    y0_host = jax.tree_util.tree_map(np.asarray, y0)
    tides = y0.tidal_work is not None

    def finals(y):
        return _batch_final_arrays(y, size)

    def solve_chunk(k, y):
        ta, tb, ts = chunk_times(k, n_chunks, chunk_len, t_run, saves)
        _, _, snap_ts = chunk_times(k, n_chunks, chunk_len, t_run, snaps)
        shared = (
            jnp.asarray(ta),
            jnp.asarray(tb),
            jnp.asarray(ts),
            jnp.asarray(snap_ts),
            opts.dt0,
            nodes_j,
            opts.solver_obj,
            controller,
            opts.max_steps,
        )
        c0 = time.perf_counter()
        track, first, snap, t_end, y_end, ok, hit_max, stats = run_batched(
            _chunk_case, (y, args, batched_jumps), shared, devices=devices
        )
        if k == 0:
            saved["first"] = {key: np.asarray(first[key], np.float64) for key in _TRACK}
        energy0 = saved["first"]["energy"]
        record_first = {_FIRST + key: v for key, v in saved["first"].items()}
        record = {
            "index": k,
            "t_start": ta,
            "t_end": tb,
            "ts": ts,
            "snapshot_ts": snap_ts,
            "snapshots": np.asarray(snap),
        }
        record.update({key: np.asarray(track[key]) for key in _TRACK})
        record.update(record_first)
        record.update(finals(y_end))
        record["energy_balance"] = energy_balance(record, energy0)
        record["case_steps"] = np.asarray(stats["num_steps"])
        record["case_accepted"] = np.asarray(stats["num_accepted_steps"])
        record["case_rejected"] = np.asarray(stats["num_rejected_steps"])
        record["case_t_end"] = np.asarray(t_end, float)
        dead_before = cases["status"] != 0
        for key in ("case_steps", "case_accepted", "case_rejected"):
            record[key] = np.where(dead_before, 0, record[key])  # restarted cases do no counted work
        _mark_failures(record, cases, bounds, np.asarray(ok), np.asarray(hit_max), opts, tb)
        dead = cases["status"] != 0
        for key in _TRACK + ("energy_balance", "snapshots"):
            a = record[key].astype(np.float64)
            a[dead] = np.nan
            record[key] = a
        y_next = jax.tree_util.tree_map(
            lambda end, init: np.where(dead.reshape((-1,) + (1,) * (end.ndim - 1)), init, end),
            _state_from_record(record, tides),
            y0_host,
        )
        record.update(finals(y_next))
        record["case_status"] = cases["status"].copy()
        record["case_message"] = cases["message"].copy()
        record["case_failed_at"] = cases["failed_at"].copy()
        record["steps"] = int(np.sum(record["case_steps"]))
        record["accepted_steps"] = int(np.sum(record["case_accepted"]))
        record["rejected_steps"] = int(np.sum(record["case_rejected"]))
        record["wall_time_s"] = time.perf_counter() - c0
        return record, y_next, None

    y_start = y0_host
    if records:
        y_start = jax.tree_util.tree_map(np.asarray, _state_from_record(records[-1], tides))
    records, _ = run_chunks(
        solve_chunk,
        y_start,
        records,
        n_chunks,
        store=store,
        progress=progress,
        desc=f"{size} climbs {t_run / 3600:.4g} h",
        on_chunk=on_chunk,
    )
    stats = {
        "chunks": n_chunks,
        "chunks_done": len(records),
        "wall_time_s": time.perf_counter() - start,
        "solve_time_s": sum(r["wall_time_s"] for r in records),
        "first_chunk_s": records[0]["wall_time_s"] if records else 0.0,
        "solver": solver,
        "rtol": opts.rtol,
        "atol": opts.atol,
        "native": native,
        "devices": len(jax.devices()) if devices is None else len(list(devices)),
        "processes": jax.process_count(),
    }
    return _assemble(
        records, saved.get("first"), y0, args, snap_nodes, equilibria, climbers_l, ends, cases, stats
    )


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


def _open_store(checkpoint_dir, fp, n_chunks):
    """(store or None, the finished chunks' records): process 0 writes; every process reads."""
    if checkpoint_dir is None:
        return None, []
    keys = ("ts", "snapshot_ts", "snapshots") + _TRACK + _FINAL + ("energy_balance",) + _CASE_ARRAYS
    keys += tuple(_FIRST + key for key in _TRACK)

    def open_():
        return Checkpoints(
            checkpoint_dir,
            fp,
            n_chunks,
            fmt=CLIMB_BATCH_FORMAT,
            array_keys=keys,
            scalar_keys=_SCALARS,
            units=_UNITS,
            finite_keys=("ts", "snapshot_ts") + _FINAL,
        )

    if jax.process_count() == 1:
        store = open_()
        return store, store.load()
    from jax.experimental import multihost_utils

    store = open_() if jax.process_index() == 0 else None
    records = store.load() if store is not None else []
    multihost_utils.sync_global_devices("tether_jax climb_batch checkpoints")
    if store is None:
        records = open_().load()
    counts = np.asarray(multihost_utils.process_allgather(np.asarray(len(records))))
    if np.any(counts != counts.flat[0]):
        raise ValueError(
            f"checkpoint_dir = {os.fspath(checkpoint_dir)!r}: the processes found {counts.tolist()} finished "
            "chunks; a multi-process batch needs its checkpoint directory on a filesystem every process shares"
        )
    return store, records


def _mark_failures(record, cases, bounds, ok, hit_max, opts, t_goal) -> None:
    """Give each case that failed in this chunk its code, message and time (its data end at the chunk's start)."""
    scalar = {"index": record["index"], "t_start": record["t_start"]}
    for c in np.nonzero(cases["status"] == 0)[0]:
        one = {key: record[key][c] for key in _TRACK + _FINAL + ("energy_balance",)}
        one.update(
            scalar,
            ts=record["ts"],
            t_end=float(record["case_t_end"][c]),
            steps=int(record["case_steps"][c]),
            rejected_steps=int(record["case_rejected"][c]),
        )
        failure = None
        if not (bool(ok[c]) and all(np.all(np.isfinite(one[key])) for key in _TRACK + _FINAL)):
            failure = _failure(one, bool(hit_max[c]), opts.max_steps, opts.solver, t_goal)
        else:
            failure = bounds[c].check(one)
        if failure is not None:
            cases["status"][c] = _code(failure)
            cases["message"][c] = str(failure)[:1024]
            cases["failed_at"][c] = record["t_start"]


def _assemble(records, first, y0, args, snap_nodes, equilibria, climbers_l, ends, cases, stats) -> ClimbBatch:
    size = len(equilibria)
    track = {}
    for key in _TRACK:
        parts = [np.asarray(first[key], np.float64)[:, None]] + [r[key] for r in records]
        track[key] = np.concatenate(parts, axis=1)
    ts = np.concatenate([[0.0]] + [r["ts"] for r in records])
    dx0 = np.asarray(y0.tether.displacements)[:, snap_nodes][:, None]
    snapshot_ts = np.concatenate([[0.0]] + [r["snapshot_ts"] for r in records])
    snapshots = np.concatenate([dx0] + [r["snapshots"] for r in records], axis=1)
    steps = np.sum([r["case_steps"] for r in records], axis=0) if records else np.zeros(size, int)
    rejected = np.sum([r["case_rejected"] for r in records], axis=0) if records else np.zeros(size, int)
    status = np.array([CASE_CODES[s] for s in cases["status"]], dtype=object)
    return ClimbBatch(
        ts=ts,
        track=track,
        snapshot_ts=snapshot_ts,
        snapshot_nodes=np.asarray(snap_nodes),
        snapshot_reference=np.stack([np.asarray(eq.positions)[snap_nodes] for eq in equilibria]),
        snapshots=snapshots,
        anchors=np.stack([np.asarray(eq.anchor) for eq in equilibria]),
        verticals=np.asarray(args[2].vertical),
        start_times=np.stack([np.atleast_1d(np.asarray(c.profile.start_time, float)) for c in climbers_l]),
        arrival_times=np.stack([np.atleast_1d(np.asarray(c.profile.end_time, float)) for c in climbers_l]),
        end_times=np.asarray(ends, float),
        latitudes_deg=np.array([float(eq.latitude_deg) for eq in equilibria]),
        status=status,
        messages=np.asarray(cases["message"], dtype=object),
        failed_at=np.asarray(cases["failed_at"], float),
        steps=np.asarray(steps, int),
        rejected_steps=np.asarray(rejected, int),
        stats=stats,
    )
