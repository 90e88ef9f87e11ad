"""The chunks of a batch of climbs: one compiled, vmapped and sharded solve per chunk (issue 11).

:class:`BatchChunks` is :func:`tether_jax.integrate.chunks.run_chunks`' ``solve_chunk``
for :func:`tether_jax.simulation.batch.climb_batch`: it solves chunk k of every case
(:func:`_chunk_case` through :func:`tether_jax.integrate.batching.run_batched`), builds
the chunk's record (the case first in every array), and gives each case that
failed in this chunk its code, message and time; a failed case's rows are NaN
from then on and it restarts from its initial state so that the batch stays
finite.
"""

from __future__ import annotations

import os
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..integrate.batching import run_batched
from ..integrate.checkpoints import Checkpoints
from ..integrate.state import pack
from .climb_chunk import (
    FINAL_FIELDS,
    SCALAR_FIELDS,
    TRACK_FIELDS,
    climb_chunk,
    final_arrays,
    state_from_record,
    track_fn,
)
from .climb_setup import FIELD_UNITS, climb_failure, energy_balance
from .free import chunk_times
from .outcome import result_code

__all__ = ["CLIMB_BATCH_FORMAT", "BatchChunks", "open_store"]

CLIMB_BATCH_FORMAT = "tether_jax.climb_batch/1"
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
    states, snaps, t_end, y_end, ok, hit_max, stats = climb_chunk(
        y, t0, t1, ts, snap_ts, dt0, args, snap_nodes, solver, controller, max_steps, track=False
    )
    y_flat, unpack = pack(y)
    fn = track_fn(unpack, args)
    track = jax.vmap(lambda t, s: fn(t, s, None))(ts, states)
    first = fn(t0, y_flat, None)
    return track, first, snaps, t_end, y_end, ok, hit_max, stats


class BatchChunks:
    """Solves chunk ``k`` of every case of a batch (``run_chunks``' ``solve_chunk``); keeps the cases' status.

    Args:
        y0: the batched initial state; args: the batched vector-field args;
        jumps: the batched jump times (or None); controller, opts: the
        shared step-size controller and solver options; bounds: one
        :class:`tether_jax.simulation.climbing.ClimbBounds` per case; times: (n_chunks,
        chunk length, t_run, saves, snapshots per chunk); snap_nodes: the
        snapshot nodes; records: the finished chunks' records (a resumed run).
    """

    def __init__(self, y0, args, jumps, controller, opts, bounds, times, snap_nodes, records, devices):
        self.size = len(bounds)
        self.args, self.jumps, self.controller, self.opts, self.bounds = args, jumps, controller, opts, bounds
        self.n_chunks, self.chunk_len, self.t_run, self.saves, self.snaps = times
        self.nodes = jnp.asarray(snap_nodes)
        self.devices = devices
        self.y0_host = jax.tree_util.tree_map(np.asarray, y0)
        self.tides = y0.tidal_work is not None
        # The track at t = 0 (the result's first row; its energy is E(0) of the balance):
        # from chunk 0's call, carried by every record so that a resumed run has it.
        self.first = {key: records[-1][_FIRST + key] for key in TRACK_FIELDS} if records else None
        self.cases = {
            "status": np.zeros(self.size, int),
            "message": np.full(self.size, "", dtype="<U1024"),
            "failed_at": np.full(self.size, np.nan),
        }
        if records:
            last = records[-1]
            self.cases = {
                "status": np.asarray(last["case_status"]).astype(int),
                "message": np.asarray(last["case_message"]),
                "failed_at": np.asarray(last["case_failed_at"], float),
            }

    def start(self, records):
        """The state the run starts from: the initial one, or the last finished chunk's end."""
        if not records:
            return self.y0_host
        return jax.tree_util.tree_map(np.asarray, state_from_record(records[-1], self.tides))

    def _finals(self, y) -> dict:
        out = final_arrays(y)  # without tides its work is a scalar 0: give every case its own
        out["final_tidal_work"] = np.broadcast_to(
            np.asarray(out["final_tidal_work"], np.float64), (self.size,)
        ).copy()
        return out

    def _solve(self, k, y):
        ta, tb, ts = chunk_times(k, self.n_chunks, self.chunk_len, self.t_run, self.saves)
        _, _, snap_ts = chunk_times(k, self.n_chunks, self.chunk_len, self.t_run, self.snaps)
        opts = self.opts
        shared = (
            jnp.asarray(ta),
            jnp.asarray(tb),
            jnp.asarray(ts),
            jnp.asarray(snap_ts),
            opts.dt0,
            self.nodes,
            opts.solver_obj,
            self.controller,
            opts.max_steps,
        )
        out = run_batched(_chunk_case, (y, self.args, self.jumps), shared, devices=self.devices)
        return (ta, tb, ts, snap_ts), out

    def __call__(self, k, y):
        c0 = time.perf_counter()
        (ta, tb, ts, snap_ts), out = self._solve(k, y)
        track, first, snap, t_end, y_end, ok, hit_max, stats = out
        if k == 0:
            self.first = {key: np.asarray(first[key], np.float64) for key in TRACK_FIELDS}
        record = {
            "index": k,
            "t_start": ta,
            "t_end": tb,
            "ts": ts,
            "snapshot_ts": snap_ts,
            "snapshots": np.asarray(snap),
        }
        record.update({key: np.asarray(track[key]) for key in TRACK_FIELDS})
        record.update({_FIRST + key: v for key, v in self.first.items()})
        record.update(self._finals(y_end))
        record["energy_balance"] = energy_balance(record, self.first["energy"])
        record["case_steps"] = np.asarray(stats["num_steps"])
        record["case_accepted"] = np.asarray(stats["num_accepted_steps"])
        record["case_rejected"] = np.asarray(stats["num_rejected_steps"])
        record["case_t_end"] = np.asarray(t_end, float)
        cases = self.cases
        dead_before = cases["status"] != 0
        for key in ("case_steps", "case_accepted", "case_rejected"):
            record[key] = np.where(dead_before, 0, record[key])  # restarted cases do no counted work
        _mark_failures(record, cases, self.bounds, np.asarray(ok), np.asarray(hit_max), self.opts, tb)
        dead = cases["status"] != 0
        for key in TRACK_FIELDS + ("energy_balance", "snapshots"):
            a = record[key].astype(np.float64)
            a[dead] = np.nan
            record[key] = a
        y_next = jax.tree_util.tree_map(
            lambda end, init: np.where(dead.reshape((-1,) + (1,) * (end.ndim - 1)), init, end),
            state_from_record(record, self.tides),
            self.y0_host,
        )
        record.update(self._finals(y_next))
        record["case_status"] = cases["status"].copy()
        record["case_message"] = cases["message"].copy()
        record["case_failed_at"] = cases["failed_at"].copy()
        for key, case_key in (
            ("steps", "case_steps"),
            ("accepted_steps", "case_accepted"),
            ("rejected_steps", "case_rejected"),
        ):
            record[key] = int(np.sum(record[case_key]))
        record["wall_time_s"] = time.perf_counter() - c0
        return record, y_next, None


def open_store(checkpoint_dir, fp, n_chunks):
    """(store or None, the finished chunks' records): process 0 writes; every process reads."""
    if checkpoint_dir is None:
        return None, []
    keys = ("ts", "snapshot_ts", "snapshots") + TRACK_FIELDS + FINAL_FIELDS + ("energy_balance",) + _CASE_ARRAYS
    keys += tuple(_FIRST + key for key in TRACK_FIELDS)

    def open_():
        return Checkpoints(
            checkpoint_dir,
            fp,
            n_chunks,
            fmt=CLIMB_BATCH_FORMAT,
            array_keys=keys,
            scalar_keys=SCALAR_FIELDS,
            units=FIELD_UNITS,
            finite_keys=("ts", "snapshot_ts") + FINAL_FIELDS,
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
        one = {key: record[key][c] for key in TRACK_FIELDS + FINAL_FIELDS + ("energy_balance",)}
        one.update(
            scalar,
            ts=record["ts"],
            t_end=float(record["case_t_end"][c]),
            steps=int(record["case_steps"][c]),
            rejected_steps=int(record["case_rejected"][c]),
        )
        failure = None
        if not (bool(ok[c]) and all(np.all(np.isfinite(one[key])) for key in TRACK_FIELDS + FINAL_FIELDS)):
            failure = climb_failure(one, bool(hit_max[c]), opts.max_steps, opts.solver, t_goal)
        else:
            failure = bounds[c].check(one)
        if failure is not None:
            cases["status"][c] = result_code(failure)
            cases["message"][c] = str(failure)[:1024]
            cases["failed_at"][c] = record["t_start"]
