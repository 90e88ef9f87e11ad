"""The chunks of a batch of climbs on the Rosenbrock-W engine (``climb_batch`` with ``solver="ros2w"``).

The same engine as ``tj.climb(..., solve=tj.SolveOptions(solver="ros2w"))``: each case
keeps its own step plan (:func:`tether_jax.simulation.climb_rosw.plan_steps`, from its own
climber and equilibrium: its node crossings, ramps and arrival), and chunk k of every case
is one compiled, vmapped and sharded call of :func:`tether_jax.simulation.climb_rosw.rosw_chunk`
(the single run's chunk solve) through :func:`tether_jax.integrate.batching.run_batched`. The
cases' steps of a chunk are padded to one length with steps of length 0 (the identity); a step
is skipped where every case pads (``advance``'s ``padded``), so the padding costs what the
cases' longest plan costs. A case's numbers are those of its single run (tested).

Everything else (records, failures, restarts, checkpoints) is :class:`BatchChunks`'.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..integrate.batching import run_batched
from ..integrate.rosenbrock import GAMMA
from .batch_chunks import BatchChunks
from .climb_chunk import TRACK_FIELDS, track_values
from .climb_rosw import chunk_inputs, plan_steps, rosw_chunk
from .free import chunk_times

__all__ = ["RosWBatchChunks"]

#: the vmap axis of the cases (advance's collectives: skip a step where every case pads)
_AXIS = "climb_batch_cases"


def _rosw_case(case, shared):
    """One case's ros2w chunk (vmapped and sharded by run_batched): its track, first row, snapshots,
    final state and finiteness."""
    y, args, steps, saves, snaps = case
    snap_nodes, g, t0 = shared
    track, snapshots, y_end, ok = rosw_chunk(y, steps, saves, snaps, snap_nodes, args, g, batch_axis=_AXIS)
    first = track_values(args, t0, y)
    return {k: track[k] for k in TRACK_FIELDS}, {k: first[k] for k in TRACK_FIELDS}, snapshots, y_end, ok


class RosWBatchChunks(BatchChunks):
    """:class:`BatchChunks` whose chunk solve is the ros2w engine's, each case on its own plan.

    ``climbers``: the cases' climbers (stacked, K each); ``max_dt``: the largest step (s)."""

    def __init__(self, y0, args, climbers, opts, bounds, times, snap_nodes, records, devices, max_dt):
        super().__init__(y0, args, None, None, opts, bounds, times, snap_nodes, records, devices)
        arcs = np.asarray(args.geometry.arc)
        self.max_dt = float(max_dt)
        r_min = float(np.max(np.asarray(args.coupling.r_min)))
        self.plans = [
            plan_steps(cl, arc, self.t_run, self.n_chunks, self.chunk_len, self.max_dt, r_min)
            for cl, arc in zip(climbers, arcs, strict=True)
        ]
        self.per_chunk = max(plan.per_chunk for plan in self.plans)

    def _solve(self, k, y):
        ta, tb, ts = chunk_times(k, self.n_chunks, self.chunk_len, self.t_run, self.saves)
        _, _, snap_ts = chunk_times(k, self.n_chunks, self.chunk_len, self.t_run, self.snaps)
        steps, saves, snaps, counts = [], [], [], []
        for plan in self.plans:
            count, st, sv, sn = chunk_inputs(plan, k, tb, ts, snap_ts, self.per_chunk)
            steps.append(st)
            saves.append(sv)
            snaps.append(sn)
            counts.append(count)
        batched = (y, self.args, _stack_tuples(steps), _stack_tuples(saves), _stack_tuples(snaps))
        shared = (self.nodes, jnp.asarray(GAMMA * max(float(np.max(plan.lengths)) for plan in self.plans)), jnp.asarray(ta))
        track, first, snap, y_end, ok = run_batched(
            _rosw_case, batched, shared, devices=self.devices, axis_name=_AXIS
        )
        counts = np.asarray(counts)
        stats = {"num_steps": counts, "num_accepted_steps": counts, "num_rejected_steps": np.zeros_like(counts)}
        t_end = np.full(self.size, float(tb))
        out = (track, first, snap, t_end, y_end, ok, np.zeros(self.size, bool), stats)
        return (ta, tb, ts, snap_ts), out


def _stack_tuples(rows):
    return tuple(np.stack(col) for col in zip(*rows, strict=True))
