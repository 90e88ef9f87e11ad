"""The chunked solve loop shared by the simulators: progress, checks, checkpoints, resume.

A long solve is split into chunks; each is one compiled solve (a callable
``solve_chunk(k, y) -> (record, y_end, failure)``), a physics check of its
output (``check(record)``, the caller's: see :mod:`tether_jax.integrate.diagnosis`), a
progress tick and, with a checkpoint store, one file. A chunk that fails its
solve or its check is never stored. The loop knows nothing about the physics.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

__all__ = ["Interrupted", "run_chunks"]


class Interrupted(KeyboardInterrupt):
    """A chunked run was interrupted (Ctrl-C, SIGTERM); the message says where and how to resume.

    Attributes:
        chunk: the chunk that was running.
        n_chunks: chunks in the whole run.
        finished: chunks finished (and stored, with a checkpoint store).
        checkpoint_dir: the checkpoint directory, or None.
    """

    def __init__(self, chunk: int, n_chunks: int, finished: int, checkpoint_dir=None):
        self.chunk, self.n_chunks, self.finished, self.checkpoint_dir = (
            chunk,
            n_chunks,
            finished,
            checkpoint_dir,
        )
        if checkpoint_dir is not None:
            how = f"{finished} finished and checkpointed in {str(checkpoint_dir)!r}: resume with the same command"
        else:
            how = f"{finished} finished, none saved: give a checkpoint directory to make the run resumable"
        super().__init__(f"interrupted in chunk {chunk} of {n_chunks} ({how})")


def run_chunks(
    solve_chunk: Callable,
    y,
    records: list[dict],
    n_chunks: int,
    *,
    store=None,
    check: Callable[[dict], Exception | None] | None = None,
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
        store: a :class:`tether_jax.integrate.checkpoints.Checkpoints` (or None).
        check: ``check(record) -> None or an exception``: the physics check of a
            solved chunk (energy drift, state bounds), run before it is stored;
            an exception stops the loop like a failed solve.
        progress: a tqdm bar over chunks; None shows it on a terminal when there
            is more than one chunk.
        desc: the bar's label.
        on_chunk: called as ``on_chunk(index, record)`` after each finished chunk.

    Returns:
        (records, failure): every finished record and the failure that stopped
        the loop (None when all chunks finished).

    Raises:
        Interrupted: on KeyboardInterrupt (or a signal turned into one), naming
            the chunk and whether the run can resume.
    """
    from tqdm.auto import tqdm

    if progress is None:
        progress = n_chunks > 1 and sys.stderr.isatty()
    bar = tqdm(total=n_chunks, initial=len(records), disable=not progress, unit="chunk", desc=desc)
    failure = None
    k = len(records)
    try:
        for k in range(len(records), n_chunks):
            record, y_end, failure = solve_chunk(k, y)
            if failure is None and check is not None:
                failure = check(record)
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
    except KeyboardInterrupt as err:
        if isinstance(err, Interrupted):
            raise
        # The store's count: a chunk may be written but not yet appended when the signal lands.
        finished = len(records) if store is None else store.completed
        raise Interrupted(k, n_chunks, finished, None if store is None else store.dir) from err
    finally:
        bar.close()
    return records, failure
