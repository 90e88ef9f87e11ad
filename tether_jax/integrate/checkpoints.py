"""Checkpoint directories of chunked solves: one file per finished chunk, written atomically.

A directory holds ``manifest.json`` and one ``chunk_NNNNN.npz`` per finished
chunk. The manifest and every chunk carry a fingerprint of the run's inputs
(:func:`fingerprint`), so a call with other inputs is refused instead of
resumed. Every file is written to a temporary name and renamed into place, so
a kill leaves either the whole file or none.

The manifest also holds each chunk's SHA-256. On load every chunk is checked
(present, same digest, readable, same fingerprint, finite arrays); at the
first bad one the run is truncated back to the last good chunk, with a
:class:`CheckpointWarning` naming the file, and resumes from there (the
chunks are deterministic, so the result is the same). A manifest that cannot
be read is refused with a :class:`CheckpointError` that names it and the
command that clears the directory.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shlex
import tempfile
import warnings
from collections.abc import Callable, Sequence

import jax
import numpy as np

from .._base.outputs import deferred_signals

__all__ = ["CheckpointError", "CheckpointWarning", "Checkpoints", "atomic_write", "fingerprint"]


class CheckpointError(ValueError):
    """A checkpoint directory does not belong to these inputs, or its manifest is unreadable."""


class CheckpointWarning(UserWarning):
    """A bad checkpoint chunk was dropped: the run resumes from the last good chunk."""


def fingerprint(fmt: str, static: Sequence, arrays, *scalars) -> str:
    """SHA-256 of the format, the library versions, ``static`` values, every array leaf and ``scalars``."""
    import diffrax

    from .._base.version import __version__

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


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class Checkpoints:
    """A directory with ``manifest.json`` and one ``chunk_NNNNN.npz`` per finished chunk.

    Args:
        directory: the checkpoint directory (created if missing).
        fingerprint: the run's input fingerprint.
        n_chunks: chunks in the whole run.
        fmt: the format name written to the manifest.
        array_keys, scalar_keys: the record entries stored per chunk.
        units: the units of the array entries, for the manifest's reader.
        finite_keys: the array entries that must be finite in a good chunk
            (default: every float array); a batch of cases keeps a failed
            case's rows as NaN, so it names only the ones that never are.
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
        finite_keys: Sequence[str] | None = None,
    ):
        self.dir = os.fspath(directory)
        self.fingerprint = fingerprint
        self.n_chunks = n_chunks
        self.fmt = fmt
        self.array_keys = tuple(array_keys)
        self.scalar_keys = tuple(scalar_keys)
        self.units = dict(units)
        self.finite_keys = self.array_keys if finite_keys is None else tuple(finite_keys)
        os.makedirs(self.dir, exist_ok=True)
        self.manifest = os.path.join(self.dir, "manifest.json")
        self._digests: list[str] = []

    def _chunk_path(self, k):
        return os.path.join(self.dir, f"chunk_{k:05d}.npz")

    @property
    def completed(self) -> int:
        """Chunks the manifest on disk counts as finished (what a resume will find)."""
        try:
            with open(self.manifest) as f:
                return int(json.load(f)["completed"])
        except (OSError, ValueError, KeyError, TypeError):
            return 0

    @property
    def clear_command(self) -> str:
        """The shell command that deletes this checkpoint directory (to start over)."""
        return f"rm -r {shlex.quote(self.dir)}"

    def _corrupt(self, why: str) -> CheckpointError:
        return CheckpointError(
            f"checkpoint manifest {self.manifest!r} is {why}: delete the checkpoint directory to start "
            f"over ({self.clear_command})"
        )

    def _read_manifest(self) -> dict:
        try:
            with open(self.manifest) as f:
                man = json.load(f)
        except (OSError, UnicodeDecodeError) as err:
            raise self._corrupt(f"unreadable ({type(err).__name__}: {err})") from None
        except ValueError as err:
            raise self._corrupt(f"not valid JSON ({err})") from None
        if not isinstance(man, dict):
            raise self._corrupt(f"not a tether_jax manifest (a JSON {type(man).__name__}, not an object)")
        if man.get("format") != self.fmt or man.get("fingerprint") != self.fingerprint:
            raise CheckpointError(
                f"checkpoint directory {self.dir!r} holds a run with different inputs (format "
                f"{man.get('format')!r}, fingerprint {str(man.get('fingerprint'))[:12]}...; these inputs give "
                f"{self.fmt!r}, {self.fingerprint[:12]}...): use another directory, or delete it to start "
                f"over ({self.clear_command})"
            )
        done, digests = man.get("completed"), man.get("sha256")
        if (
            not isinstance(done, int)
            or isinstance(done, bool)
            or not 0 <= done <= self.n_chunks
            or not isinstance(digests, list)
            or len(digests) < done
            or not all(isinstance(d, str) for d in digests[:done])
        ):
            raise self._corrupt(
                f"inconsistent (completed = {done!r} of {self.n_chunks} chunks, "
                f"{len(digests) if isinstance(digests, list) else 'no'} SHA-256 entries)"
            )
        return man

    def _check_chunk(self, k: int, digest: str):
        """(record, None) for a good chunk file, else (None, what is wrong with it)."""
        path = self._chunk_path(k)
        try:
            with open(path, "rb") as f:
                data = f.read()
        except FileNotFoundError:
            return None, "missing"
        except OSError as err:
            return None, f"unreadable ({err})"
        if sha256_bytes(data) != digest:
            return None, f"corrupt (its SHA-256 differs from the manifest's; {len(data)} bytes)"
        try:
            with np.load(io.BytesIO(data)) as z:
                if str(z["fingerprint"]) != self.fingerprint:
                    return None, "from another run (fingerprint)"
                rec = {key: np.array(z[key]) for key in self.array_keys}
                rec.update({key: z[key].item() for key in self.scalar_keys})
        except Exception as err:  # noqa: BLE001 - any unreadable npz is a bad chunk
            return None, f"unreadable ({type(err).__name__}: {err})"
        for key in self.finite_keys:
            a = rec[key]
            if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
                return None, f"not finite ({key!r} holds NaN or inf)"
        if rec.get("index", k) != k:
            return None, f"misnumbered (it holds chunk {rec['index']})"
        return rec, None

    def load(self) -> list[dict]:
        """The finished chunks' records, in order (none for a new directory).

        Each chunk is verified; at the first bad one the run is truncated back
        to the last good chunk with a :class:`CheckpointWarning`.
        """
        if not os.path.exists(self.manifest):
            self._digests = []
            self._write_manifest(0)
            return []
        man = self._read_manifest()
        digests = list(man["sha256"][: man["completed"]])
        records = []
        for k, digest in enumerate(digests):
            rec, problem = self._check_chunk(k, digest)
            if problem is not None:
                warnings.warn(
                    CheckpointWarning(
                        f"checkpoint {self._chunk_path(k)!r} is {problem}: resuming from chunk {k} "
                        f"({'no chunks' if k == 0 else f'chunks 0-{k - 1}'} verified); chunks {k}-"
                        f"{len(digests) - 1} are recomputed"
                    ),
                    stacklevel=2,
                )
                self._truncate(digests, k)
                return records
            records.append(rec)
        self._digests = digests
        return records

    def _truncate(self, digests: list[str], k: int) -> None:
        """Keep chunks 0..k-1: rewrite the manifest, then delete the dropped chunk files."""
        self._digests = list(digests[:k])
        self._write_manifest(k)
        for j in range(k, len(digests)):
            try:
                os.remove(self._chunk_path(j))
            except FileNotFoundError:
                pass

    def write(self, record: dict) -> None:
        """Write one finished chunk's record, then advance the manifest (with its SHA-256)."""
        k = record["index"]
        if k != len(self._digests):
            raise ValueError(f"chunk {k} written after {len(self._digests)} chunks: call load() first")
        # The chunk and the manifest that names it are one step: an interrupt waits until both are on disk.
        with deferred_signals():
            self._write_chunk(k, record)

    def _write_chunk(self, k: int, record: dict) -> None:
        payload = {key: record[key] for key in self.array_keys}
        payload.update({key: np.asarray(record[key]) for key in self.scalar_keys})
        payload["fingerprint"] = np.asarray(self.fingerprint)
        buf = io.BytesIO()
        np.savez(buf, **payload)
        data = buf.getvalue()

        def write_npz(tmp):
            with open(tmp, "wb") as f:
                f.write(data)

        atomic_write(self._chunk_path(k), write_npz)
        self._digests.append(sha256_bytes(data))
        self._write_manifest(k + 1)

    def _write_manifest(self, completed):
        man = {
            "format": self.fmt,
            "fingerprint": self.fingerprint,
            "n_chunks": self.n_chunks,
            "completed": completed,
            "sha256": self._digests[:completed],
            "units": self.units,
        }

        def write_json(tmp):
            with open(tmp, "w") as f:
                json.dump(man, f, indent=1)

        atomic_write(self.manifest, write_json)
