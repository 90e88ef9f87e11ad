"""The chunked solve loop shared by the simulators: progress, checkpoints, resume.

A long solve is split into chunks; each is one compiled solve (a callable
``solve_chunk(k, y) -> (record, y_end, failure)``), a progress tick and, with
a checkpoint store, one file. The loop knows nothing about the physics.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

__all__ = ["run_chunks"]


def run_chunks(
    solve_chunk: Callable,
    y,
    records: list[dict],
    n_chunks: int,
    *,
    store=None,
    progress: bool | None = None,
    desc: str = "",
    on_chunk: Callable[[int, dict], None] | None = None,
):
    """Solve chunks ``len(records) .. n_chunks - 1`` from state ``y``.

    Args:
        solve_chunk: ``(k, y) -> (record, y_end, failure)``; ``failure`` is None
            or the exception that describes why chunk k failed (it is not stored).
        y: the state at the start of the first chunk to solve.
        records: the chunks already finished (from a checkpoint); appended to.
        n_chunks: chunks in the whole run.
        store: a :class:`tether_jax.checkpoints.Checkpoints` (or None).
        progress: a tqdm bar over chunks; None shows it on a terminal when there
            is more than one chunk.
        desc: the bar's label.
        on_chunk: called as ``on_chunk(index, record)`` after each finished chunk.

    Returns:
        (records, failure): every finished record and the failure that stopped
        the loop (None when all chunks finished).
    """
    from tqdm.auto import tqdm

    if progress is None:
        progress = n_chunks > 1 and sys.stderr.isatty()
    bar = tqdm(total=n_chunks, initial=len(records), disable=not progress, unit="chunk", desc=desc)
    failure = None
    try:
        for k in range(len(records), n_chunks):
            record, y_end, failure = solve_chunk(k, y)
            if failure is not None:
                break
            if store is not None:
                store.write(record)
            records.append(record)
            bar.update(1)
            bar.set_postfix(steps=sum(r["steps"] for r in records), t_h=f"{record['t_end'] / 3600:.3g}")
            if on_chunk is not None:
                on_chunk(k, record)
            y = y_end
    finally:
        bar.close()
    return records, failure
