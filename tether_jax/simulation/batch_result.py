"""The result of a batch of climbs: :class:`ClimbBatch` (jax arrays, the case first; issue 11)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .climb_chunk import TRACK_FIELDS
from .climb_result import Climb
from .outcome import RESULT_NAMES, RunResult, Stats, result_item, result_name

__all__ = ["CASE_CODES", "ClimbBatch", "assemble"]

#: The result code of each case of a batch, by index: the names of :class:`RunResult`
#: (the batch checkpoints store the index).
CASE_CODES = RESULT_NAMES


def _arrays(x):
    return jnp.asarray(x)


def _track(track):
    return {k: jnp.asarray(v) for k, v in track.items()}


class ClimbBatch(eqx.Module):
    """The climbs of a batch (jax arrays, the case first; SI units; a pytree).

    Attributes:
        ts: (T,) the shared track save times, t = 0 first (s).
        track: each (B, T, ...): the series of :class:`tether_jax.simulation.climb_result.Climb`'s track.
        snapshot_ts: (S,) snapshot times (s).
        snapshot_nodes: (M,) the snapshot nodes (counterweight last).
        snapshot_reference: (B, M, 3) their equilibrium positions (m).
        snapshots: (B, S, M, 3) their displacements from equilibrium (m).
        anchors, verticals: (B, 3).
        start_times, arrival_times: (B, K) (s).
        end_times: (B,) where each case's own run ends (s): arrival plus its
            residual time, or ``t1``.
        latitudes_deg: (B,).
        result: (B,) a :class:`~tether_jax.simulation.outcome.RunResult` item, one value per case
            (``batch.result == RunResult.successful`` is a (B,) mask); :attr:`status` its names.
        messages: (B,) the failures' messages ("" when successful; static strings).
        failed_at: (B,) the start of the chunk where a case failed (its data
            end there; NaN when successful) (s).
        steps, rejected_steps: (B,) per case.
        stats: a :class:`~tether_jax.simulation.outcome.Stats` (a mapping): chunks, wall/solve time (s),
            solver, tolerances, native, devices.
    """

    ts: Array = eqx.field(converter=_arrays)
    track: dict[str, Array] = eqx.field(converter=_track)
    snapshot_ts: Array = eqx.field(converter=_arrays)
    snapshot_nodes: Array = eqx.field(converter=_arrays)
    snapshot_reference: Array = eqx.field(converter=_arrays)
    snapshots: Array = eqx.field(converter=_arrays)
    anchors: Array = eqx.field(converter=_arrays)
    verticals: Array = eqx.field(converter=_arrays)
    start_times: Array = eqx.field(converter=_arrays)
    arrival_times: Array = eqx.field(converter=_arrays)
    end_times: Array = eqx.field(converter=_arrays)
    latitudes_deg: Array = eqx.field(converter=_arrays)
    result: RunResult = eqx.field(converter=result_item)
    failed_at: Array = eqx.field(converter=_arrays)
    steps: Array = eqx.field(converter=_arrays)
    rejected_steps: Array = eqx.field(converter=_arrays)
    stats: Stats = eqx.field(converter=Stats.of)
    messages: tuple[str, ...] = eqx.field(static=True, converter=lambda m: tuple(str(x) for x in m))

    @property
    def size(self) -> int:
        return int(self.end_times.shape[0])

    @property
    def status(self) -> np.ndarray:
        """(B,) the cases' result names (:data:`CASE_CODES`), a NumPy object array of str."""
        return np.asarray(result_name(self.result), dtype=object).reshape(self.size)

    @property
    def successful(self) -> np.ndarray:
        return np.asarray(self.result == RunResult.successful).reshape(self.size)

    def case(self, i: int) -> Climb:
        """Case ``i`` as a :class:`Climb`, cut at its own end time (and at its failure, if it failed)."""
        end = float(self.end_times[i])
        if np.isfinite(float(self.failed_at[i])):
            end = min(end, float(self.failed_at[i]))
        keep = np.asarray(self.ts) <= end * (1 + 1e-12)
        keep_snap = np.asarray(self.snapshot_ts) <= end * (1 + 1e-12)
        stats = {
            "steps": int(self.steps[i]),
            "rejected_steps": int(self.rejected_steps[i]),
            "wall_time_s": float(self.stats["wall_time_s"]) / max(self.size, 1),
            "batch_wall_time_s": float(self.stats["wall_time_s"]),
            **{k: self.stats[k] for k in ("solver", "rtol", "atol", "native", "max_dt") if k in self.stats},
        }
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
            result=result_item(np.asarray(self.result._value)[i]),
            message=self.messages[i],
        )


def assemble(records, first, y0, args, snap_nodes, equilibria, climbers_l, ends, cases, stats) -> ClimbBatch:
    """The batch's result from its chunks' records (``first``: the track at t = 0)."""
    size = len(equilibria)
    track = {}
    for key in TRACK_FIELDS:
        parts = [np.asarray(first[key], np.float64)[:, None]] + [r[key] for r in records]
        track[key] = np.concatenate(parts, axis=1)
    ts = np.concatenate([[0.0]] + [r["ts"] for r in records])
    dx0 = np.asarray(y0.tether.displacements)[:, snap_nodes][:, None]
    snapshot_ts = np.concatenate([[0.0]] + [r["snapshot_ts"] for r in records])
    snapshots = np.concatenate([dx0] + [r["snapshots"] for r in records], axis=1)
    steps = np.sum([r["case_steps"] for r in records], axis=0) if records else np.zeros(size, int)
    rejected = np.sum([r["case_rejected"] for r in records], axis=0) if records else np.zeros(size, int)
    return ClimbBatch(
        ts=ts,
        track=track,
        snapshot_ts=snapshot_ts,
        snapshot_nodes=np.asarray(snap_nodes),
        snapshot_reference=np.stack([np.asarray(eq.positions)[snap_nodes] for eq in equilibria]),
        snapshots=snapshots,
        anchors=np.stack([np.asarray(eq.anchor) for eq in equilibria]),
        verticals=np.asarray(args.geometry.vertical),
        start_times=np.stack([np.atleast_1d(np.asarray(c.profile.start_time, float)) for c in climbers_l]),
        arrival_times=np.stack([np.atleast_1d(np.asarray(c.profile.end_time, float)) for c in climbers_l]),
        end_times=np.asarray(ends, float),
        latitudes_deg=np.array([float(eq.latitude_deg) for eq in equilibria]),
        result=np.asarray(cases["status"], np.int32),
        messages=[str(m) for m in cases["message"]],
        failed_at=np.asarray(cases["failed_at"], float),
        steps=np.asarray(steps, int),
        rejected_steps=np.asarray(rejected, int),
        stats=stats,
    )
