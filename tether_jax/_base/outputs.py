"""What the command line writes, and how it fails: strict JSON, atomic output folders, one-line errors.

Shared by every subcommand (a later ``climb`` uses the same helpers):

* :func:`strict_json`: JSON without NaN or Infinity (non-finite numbers become null).
* :class:`OutputDir`: a results folder written to a temporary folder beside
  it and renamed into place only when complete; an existing non-empty folder
  is refused unless ``overwrite``; a failed run leaves nothing behind (its
  checkpoints, which live elsewhere, stay).
* :func:`output_dir`: the one rule for ``--out`` of every command: without it
  nothing is written (the command prints its summary and :data:`NOT_SAVED`);
  with it an :class:`OutputDir`.
* :func:`one_line_warnings`, :func:`signals_as_interrupts`: warnings as one
  line each on stderr; SIGTERM handled like Ctrl-C, so cleanup runs.
* :func:`deferred_signals`: Ctrl-C and SIGTERM held back while a block runs
  (a checkpoint's write and rename), then delivered as they would have been.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import warnings

import numpy as np

__all__ = [
    "NOT_SAVED",
    "OutputDir",
    "deferred_signals",
    "finite_or_none",
    "one_line",
    "one_line_warnings",
    "output_dir",
    "saved_path",
    "say_not_saved",
    "signals_as_interrupts",
    "strict_json",
]

PROG = "tether-jax"


def one_line(exc: BaseException | str) -> str:
    """The text of ``exc`` on one line (whitespace runs, newlines included, become one space)."""
    return " ".join(str(exc).split())


# ---------------------------------------------------------------- JSON
def finite_or_none(obj):
    """``obj`` with NumPy scalars and arrays as Python values and every non-finite float as None."""
    if isinstance(obj, dict):
        return {str(k): finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_none(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite_or_none(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def strict_json(obj, **kwargs) -> str:
    """``json.dumps`` that never writes NaN or Infinity (they become null)."""
    return json.dumps(finite_or_none(obj), allow_nan=False, **kwargs)


# ---------------------------------------------------------------- output folders
def _inside(child: str, parent: str) -> bool:
    child, parent = os.path.realpath(child), os.path.realpath(parent)
    return child == parent or child.startswith(parent.rstrip(os.sep) + os.sep)


class OutputDir:
    """A results folder written atomically.

    Files go to ``tmp`` (a hidden temporary folder beside ``path``);
    :meth:`commit` renames it to ``path``, :meth:`abort` removes it and any
    parent folders this object created. As a context manager it commits on
    success and aborts on any exception (interrupts included). A SIGKILL can
    leave a hidden ``.NAME.tmp-*`` folder beside ``path``, never a partial ``path``.

    Args:
        path: the results folder.
        overwrite: replace an existing non-empty folder (else it is refused).
        option: the option that named ``path``, for messages.
        apart: other paths (a checkpoint folder) that must not lie inside ``path``,
            since ``path`` is replaced as a whole; as ``{option: path}``.

    Raises:
        ValueError: ``path`` is a file, or a non-empty folder without
            ``overwrite``, or contains one of ``apart``.
        OSError: the folder beside ``path`` cannot be written (the path named).
    """

    def __init__(self, path, *, overwrite: bool = False, option: str = "--out", apart: dict | None = None):
        self.path = os.path.abspath(os.fspath(path))
        self.option = option
        self.overwrite = overwrite
        shown = os.fspath(path)
        if os.path.lexists(self.path) and not os.path.isdir(self.path):
            raise ValueError(f"{option} {shown!r} is an existing file, not a folder: choose another path")
        if os.path.isdir(self.path) and os.listdir(self.path) and not overwrite:
            raise ValueError(
                f"{option} {shown!r} exists and is not empty: choose another folder, or pass --overwrite "
                "to replace it"
            )
        for name, other in (apart or {}).items():
            if other is not None and (
                _inside(os.fspath(other), self.path) or _inside(self.path, os.fspath(other))
            ):
                raise ValueError(
                    f"{name} {os.fspath(other)!r} and {option} {shown!r} overlap: {option} is replaced as a "
                    f"whole when the run completes, so keep {name} beside it (for example "
                    f"{shown.rstrip(os.sep)}.ckpt)"
                )
        parent = os.path.dirname(self.path)
        self._created: list[str] = []
        probe = parent
        while not os.path.isdir(probe):
            self._created.append(probe)
            probe = os.path.dirname(probe)
        try:
            os.makedirs(parent, exist_ok=True)
            self.tmp = tempfile.mkdtemp(dir=parent, prefix=f".{os.path.basename(self.path)}.tmp-")
        except OSError as err:
            self._remove_created()
            raise OSError(err.errno, err.strerror, shown) from None
        os.chmod(self.tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; give ordinary permissions
        self.done = False

    def file(self, name: str) -> str:
        """The path of ``name`` inside the temporary folder (to write to)."""
        return os.path.join(self.tmp, name)

    def commit(self) -> None:
        """Rename the temporary folder to ``path`` (replacing an old one only with ``overwrite``)."""
        old = None
        if os.path.isdir(self.path):
            if os.listdir(self.path):
                if not self.overwrite:  # appeared while running
                    raise ValueError(f"{self.option} {self.path!r} was filled by someone else while this ran")
                old = tempfile.mkdtemp(
                    dir=os.path.dirname(self.path), prefix=f".{os.path.basename(self.path)}.old-"
                )
                os.rename(self.path, os.path.join(old, "previous"))
            else:
                os.rmdir(self.path)
        os.rename(self.tmp, self.path)
        self.done = True
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def abort(self) -> None:
        """Remove the temporary folder (and parents this object created): a failed run leaves nothing."""
        if not self.done:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self._remove_created()
            self.done = True

    def _remove_created(self) -> None:
        for d in self._created:  # innermost first
            try:
                os.rmdir(d)
            except OSError:
                break

    def __enter__(self) -> OutputDir:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            try:
                self.commit()
            except BaseException:
                self.abort()
                raise
        else:
            self.abort()


#: What a command prints (text output) when no --out was given and nothing was written.
NOT_SAVED = "(not saved: pass --out DIR to write the files)"


def output_dir(args, *, apart: dict | None = None):
    """The ``--out`` rules shared by every command that writes files.

    ``args.out`` None (no ``--out``): nothing is written, anywhere; a null
    context yielding None (the command prints its summary, then
    :func:`say_not_saved`). ``--overwrite`` without ``--out`` is refused.
    Else an :class:`OutputDir` (written atomically; an existing non-empty folder
    refused unless ``args.overwrite``; ``apart`` as there). Call it after every
    input is checked and before any work, so a refused folder costs nothing.
    """
    path = getattr(args, "out", None)
    if path is None:
        if getattr(args, "overwrite", False):
            raise ValueError("--overwrite needs --out DIR: without --out nothing is written")
        return contextlib.nullcontext(None)
    return OutputDir(path, overwrite=bool(getattr(args, "overwrite", False)), apart=apart)


def saved_path(args) -> str | None:
    """The absolute ``--out`` folder for a command's record, or None when nothing is written."""
    path = getattr(args, "out", None)
    return None if path is None else os.path.abspath(path)


def say_not_saved(args, stream=None) -> None:
    """Print :data:`NOT_SAVED` after a text summary when no ``--out`` was given (JSON has ``out: null``)."""
    if getattr(args, "out", None) is None and not getattr(args, "json", False):
        print(NOT_SAVED, file=stream or sys.stdout)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def one_line_warnings(stream=None):
    """Show every warning as one line, ``tether-jax: warning: ...``, on stderr."""
    previous = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{PROG}: warning: {one_line(message)}", file=stream or sys.stderr)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = previous


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that cleanup (output folders) runs."""


@contextlib.contextmanager
def signals_as_interrupts():
    """Turn SIGTERM into :class:`Terminated` (a KeyboardInterrupt) while the block runs."""

    def handler(signum, frame):
        raise Terminated("terminated (SIGTERM)")

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def deferred_signals(signums=(signal.SIGINT, signal.SIGTERM)):
    """Hold SIGINT and SIGTERM while the block runs, then deliver them to their handlers.

    A Ctrl-C that lands inside a file write (``np.savez`` into a zip, a rename)
    would otherwise raise in the middle of it and leave a half-closed archive,
    reported as that error instead of as the interrupt. Inside the block a
    signal is only recorded; on exit the handlers that were in place get every
    recorded signal, in order (so Ctrl-C still raises KeyboardInterrupt, after
    the write). Blocks nest. Outside the main thread it does nothing.
    """
    received = []

    def hold(signum, frame):
        received.append((signum, frame))

    previous = {}
    try:
        for s in signums:
            previous[s] = signal.signal(s, hold)
    except ValueError:  # not the main thread: signals cannot be handled here
        for s, h in previous.items():
            signal.signal(s, h)
        yield
        return
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        for signum, frame in received:
            handler = previous[signum]
            if callable(handler):
                handler(signum, frame)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)  # the default action, now that the block is done
