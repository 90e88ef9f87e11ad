"""The resource limits of a climb (or a batch of climbs), checked before anything is compiled.

A climb is split into chunks (:mod:`tether_jax.integrate.chunks`); each finished chunk
keeps its track saves, its snapshots and its final state in memory until the
result is assembled (a second copy of the saves). :func:`check_climb_size`
refuses a run with more chunks than ``max_chunks`` or whose saved output would
take more than ``max_memory_bytes``, as :func:`tether_jax.simulate` does for
the free tether (:func:`tether_jax.integrate.setup.plan_run`), with a one-line
message that names the limit and how to stay within it.
"""

from __future__ import annotations

import math

from .._base.validate import count, positive_float
from ..integrate.setup import chunk_count

__all__ = ["DEFAULT_MAX_CHUNKS", "DEFAULT_MAX_MEMORY_BYTES", "check_climb_size", "climb_memory", "climb_size"]

#: The defaults of :func:`tether_jax.climb` (those of :func:`tether_jax.simulate`).
DEFAULT_MAX_CHUNKS = 10_000
DEFAULT_MAX_MEMORY_BYTES = 2 * 2**30

#: float64 entries of one track save per climber and per save (see climb_chunk.TRACK_FIELDS):
#: positions, velocities (3 each), integral, drive_work, contact, xi, distance,
#: relative_speed, target_speed, drive, tension, offset
_PER_CLIMBER = 16
#: ... and per save for the whole tether: the counterweight's displacement and
#: velocity (3 each), the largest deflections and their nodes, energy, the
#: damping's and the tides' work, the time and the energy balance
_PER_SAVE = 15


def climb_memory(
    n_chunks: int, saves: int, snaps: int, n_nodes: int, snap_nodes: int, n_climbers: int, cases: int = 1
) -> float:
    """Bytes the saved output of ``cases`` climbs takes (float64): every chunk's saves,
    snapshots and final state, then the assembled arrays (a second copy of saves and snapshots)."""
    per_save = 8 * (_PER_CLIMBER * n_climbers + _PER_SAVE)
    per_snap = 8 * (3 * snap_nodes + 1)
    final = 8 * (6 * n_nodes + 8 * n_climbers + 2)
    per_case = n_chunks * (2 * (saves * per_save + snaps * per_snap) + final)
    return float(cases * per_case)


def climb_size(
    t1: float,
    chunk_duration: float,
    save_interval: float,
    snapshot_interval: float,
    n_nodes: int,
    snap_nodes: int,
    n_climbers: int,
    max_chunks,
) -> tuple[int, float]:
    """(chunks, bytes of the saved output) of one climb to ``t1``; ValueError beyond ``max_chunks``."""
    n_chunks, _ = chunk_count(t1, chunk_duration, count("max_chunks", max_chunks, 1, 10**9))
    # The counts of climb_setup.ClimbSolveOptions.chunks: they follow chunk_duration (not t1).
    saves = max(1, math.ceil(chunk_duration / save_interval - 1e-9))
    snaps = max(1, math.ceil(chunk_duration / snapshot_interval - 1e-9))
    return n_chunks, climb_memory(n_chunks, saves, snaps, n_nodes, snap_nodes, n_climbers)


def check_climb_size(
    t1: float,
    chunk_duration: float,
    save_interval: float,
    snapshot_interval: float,
    n_nodes: int,
    snap_nodes: int,
    n_climbers: int,
    max_chunks,
    max_memory_bytes,
    cases: int = 1,
) -> None:
    """Raise ValueError when a climb to ``t1`` needs more than ``max_chunks`` chunks or
    ``max_memory_bytes`` of saved output (``cases`` climbs of one batch together)."""
    n_chunks, per_case = climb_size(
        t1, chunk_duration, save_interval, snapshot_interval, n_nodes, snap_nodes, n_climbers, max_chunks
    )
    limit = positive_float("max_memory_bytes", max_memory_bytes, "bytes")
    need = cases * per_case
    if need > limit:
        saves = max(1, math.ceil(chunk_duration / save_interval - 1e-9))
        snaps = max(1, math.ceil(chunk_duration / snapshot_interval - 1e-9))
        what = f"{cases} climbs x " if cases > 1 else ""
        raise ValueError(
            f"the climb's output would take about {need / 1e9:.3g} GB ({what}{n_chunks} chunks x {saves} track "
            f"saves and {snaps} snapshots of {snap_nodes} nodes, and each chunk's final state): more than "
            f"max_memory_bytes = {limit / 1e9:.3g} GB; save less often (save_interval, snapshot_interval), "
            "fewer snapshot nodes (node_stride), or raise max_memory_bytes"
        )
