"""Checkpoint directories of chunked solves: one file per finished chunk, written atomically.

A directory holds ``manifest.json`` and one ``chunk_NNNNN.npz`` per finished
chunk. The manifest and every chunk carry a fingerprint of the run's inputs
(:func:`fingerprint`), so a call with other inputs is refused instead of
resumed. Every file is written to a temporary name and renamed into place, so
a kill leaves either the whole file or none.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable, Sequence

import jax
import numpy as np

__all__ = ["CheckpointError", "Checkpoints", "atomic_write", "fingerprint"]


class CheckpointError(ValueError):
    """A checkpoint directory does not belong to these inputs (or is corrupt)."""


def fingerprint(fmt: str, static: Sequence, arrays, *scalars) -> str:
    """SHA-256 of the format, the library versions, ``static`` values, every array leaf and ``scalars``."""
    import diffrax

    from . import __version__

    h = hashlib.sha256()
    versions = f"tether_jax {__version__} diffrax {diffrax.__version__} jax {jax.__version__}"
    h.update(f"{fmt} {versions}".encode())
    for s in static:
        h.update(repr(s).encode())
    for leaf in jax.tree_util.tree_leaves(arrays):
        a = np.ascontiguousarray(np.asarray(leaf, dtype=np.float64))
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    for s in scalars:
        h.update(repr(np.asarray(s).tolist() if isinstance(s, np.ndarray) else s).encode())
    return h.hexdigest()


def atomic_write(path: str, write: Callable[[str], None]) -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it to ``path``."""
    directory = os.path.dirname(path) or "."
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=os.path.splitext(path)[1])
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file ordinary permissions
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


class Checkpoints:
    """A directory with ``manifest.json`` and one ``chunk_NNNNN.npz`` per finished chunk.

    Args:
        directory: the checkpoint directory (created if missing).
        fingerprint: the run's input fingerprint.
        n_chunks: chunks in the whole run.
        fmt: the format name written to the manifest.
        array_keys, scalar_keys: the record entries stored per chunk.
        units: the units of the array entries, for the manifest's reader.
    """

    def __init__(
        self,
        directory,
        fingerprint: str,
        n_chunks: int,
        *,
        fmt: str,
        array_keys: Sequence[str],
        scalar_keys: Sequence[str],
        units: dict,
    ):
        self.dir = os.fspath(directory)
        self.fingerprint = fingerprint
        self.n_chunks = n_chunks
        self.fmt = fmt
        self.array_keys = tuple(array_keys)
        self.scalar_keys = tuple(scalar_keys)
        self.units = dict(units)
        os.makedirs(self.dir, exist_ok=True)
        self.manifest = os.path.join(self.dir, "manifest.json")

    def _chunk_path(self, k):
        return os.path.join(self.dir, f"chunk_{k:05d}.npz")

    def load(self) -> list[dict]:
        """The finished chunks' records, in order (none for a new directory)."""
        if not os.path.exists(self.manifest):
            self._write_manifest(0)
            return []
        with open(self.manifest) as f:
            man = json.load(f)
        if man.get("format") != self.fmt or man.get("fingerprint") != self.fingerprint:
            raise CheckpointError(
                f"checkpoint directory {self.dir!r} holds a run with different inputs (fingerprint "
                f"{str(man.get('fingerprint'))[:12]}..., these inputs give {self.fingerprint[:12]}...): "
                "use another directory, or delete it to start over"
            )
        records = []
        for k in range(int(man["completed"])):
            with np.load(self._chunk_path(k)) as z:
                if str(z["fingerprint"]) != self.fingerprint:
                    raise CheckpointError(f"{self._chunk_path(k)!r} belongs to another run")
                rec = {key: np.array(z[key]) for key in self.array_keys}
                rec.update({key: z[key].item() for key in self.scalar_keys})
            records.append(rec)
        return records

    def write(self, record: dict) -> None:
        """Write one finished chunk's record, then advance the manifest."""
        k = record["index"]
        payload = {key: record[key] for key in self.array_keys}
        payload.update({key: np.asarray(record[key]) for key in self.scalar_keys})
        payload["fingerprint"] = np.asarray(self.fingerprint)

        def write_npz(tmp):
            with open(tmp, "wb") as f:
                np.savez(f, **payload)

        atomic_write(self._chunk_path(k), write_npz)
        self._write_manifest(k + 1)

    def _write_manifest(self, completed):
        man = {
            "format": self.fmt,
            "fingerprint": self.fingerprint,
            "n_chunks": self.n_chunks,
            "completed": completed,
            "units": self.units,
        }

        def write_json(tmp):
            with open(tmp, "w") as f:
                json.dump(man, f, indent=1)

        atomic_write(self.manifest, write_json)
