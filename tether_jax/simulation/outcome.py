"""What a run produced besides its arrays: :class:`RunResult` (its outcome) and :class:`Stats`.

The outcome of :func:`tether_jax.simulate`, :func:`tether_jax.climb` and each
case of :func:`tether_jax.simulation.batch.climb_batch` is a :class:`RunResult`
item (an :class:`equinox.Enumeration`, as diffrax's ``RESULTS`` and
:class:`tether_jax.EquilibriumStatus`): a value, so a result stays a pytree of
arrays. The failure's own message (when, where, why) is the result's
``message``. :func:`result_of` maps each failure the runner produces (the
exceptions of :mod:`tether_jax.integrate.diagnosis` and
:class:`tether_jax.integrate.chunks.Interrupted`) to its item.

For the users of before, an item compares equal to its name
(``sim.result == "successful"``) and :func:`result_name` gives the name; the
JSON and the saved files hold the same strings as before.

:class:`Stats` is the run's statistics, a typed module whose counts and times
are array leaves (not static: two runs that differ only in their wall time
have the same tree structure) and whose labels (solver, native) are static;
it reads as a mapping of Python numbers (``sim.stats["steps"]``, ``dict(stats)``).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..integrate.chunks import Interrupted
from ..integrate.diagnosis import (
    EnergyDriftError,
    MaxStepsError,
    NonFiniteError,
    PhysicsError,
    SimulationError,
    StateBoundError,
)

__all__ = ["RunResult", "Stats", "result_name", "result_of"]


class RunResult(eqx.Enumeration):
    """The outcome of a run (a value under ``jit``/``vmap``; ``result.message`` holds the details).

    The order is the batch checkpoints' case code (``tether_jax.climb_batch/1``): do not reorder.
    """

    successful = ""
    max_steps_reached = "the step limit (max_steps) was reached before the end of a chunk"
    non_finite = "the state or its derivative became non-finite (NaN/inf)"
    energy_drift = "the Jacobi integral drifted (undamped) or rose (damped) beyond the stated bound"
    state_bound = "a node ran away from its equilibrium beyond the stated bound, or went inside the Earth"
    solver_failed = "the solve failed for another reason (diffrax result not successful)"
    interrupted = "the run was interrupted (KeyboardInterrupt or a signal) before its end"


EnumerationItem = type(RunResult._name_to_item["successful"])  # equinox's item class (not exported by equinox)


class _Item(EnumerationItem):
    """A :class:`RunResult` item that also compares equal to its name (a string), as the results of before."""

    def __eq__(self, other):
        if isinstance(other, str):
            return _names(self) == other
        return super().__eq__(other)

    def __ne__(self, other):
        if isinstance(other, str):
            return _names(self) != other
        return super().__ne__(other)

    __hash__ = None

    def __repr__(self):
        try:
            names = _names(self)
        except Exception:  # a traced item has no concrete name
            return super().__repr__()
        return f"RunResult.{names}" if isinstance(names, str) else f"RunResult{names.tolist()}"

    __str__ = __repr__


# Make the class's items _Item (same value, same enumeration): isinstance, where and promote are unchanged.
for _name, _item in list(RunResult._name_to_item.items()):
    RunResult._name_to_item[_name] = _Item(_item._value, RunResult)
del _name, _item

#: The item names, by code.
RESULT_NAMES = tuple(RunResult._name_to_item)


def _names(item):
    """The name of a concrete item (an array of names for a batched one)."""
    value = np.asarray(item._value)
    if value.ndim == 0:
        return RESULT_NAMES[int(value)]
    return np.array([RESULT_NAMES[int(v)] for v in value.ravel()], dtype=object).reshape(value.shape)


def result_name(item) -> str:
    """The name of a concrete :class:`RunResult` item ("successful", "max_steps_reached", ...)."""
    if isinstance(item, str):
        return item
    return _names(item)


def result_item(code) -> RunResult:
    """The item (an :class:`_Item`) of a code, a name, or an array of codes (a batch's)."""
    if isinstance(code, EnumerationItem):
        return code
    if isinstance(code, str):
        if code not in RunResult._name_to_item:
            raise ValueError(f"result = {code!r} is invalid: valid names are {', '.join(RESULT_NAMES)}")
        return _array_item(RunResult._name_to_item[code])
    return _Item(jnp.asarray(np.asarray(code, np.int32)), RunResult)


def _array_item(item) -> RunResult:
    # A result's item holds a jax array (the class's items hold NumPy scalars, as equinox's).
    return _Item(jnp.asarray(item._value), RunResult)


def result_of(failure: BaseException | None) -> RunResult:
    """The item of a run that stopped with ``failure`` (None: successful); its value is a jax array."""
    return _array_item(_result_of(failure))


def _result_of(failure):
    st = RunResult
    if failure is None:
        return st.successful
    if isinstance(failure, Interrupted):
        return st.interrupted
    # climb_failure reports an unexplained solver failure as a MaxStepsError without the limit's name.
    if isinstance(failure, MaxStepsError) and "max_steps" in str(failure):
        return st.max_steps_reached
    if isinstance(failure, NonFiniteError):
        return st.non_finite
    if isinstance(failure, EnergyDriftError):
        return st.energy_drift
    if isinstance(failure, StateBoundError):
        return st.state_bound
    if isinstance(failure, (SimulationError, PhysicsError)):
        return st.solver_failed
    raise TypeError(f"failure = {failure!r} is not a run failure (a SimulationError or Interrupted)")


def result_code(failure: BaseException | None) -> int:
    """The integer code of :func:`result_of` (a batch's per-case status)."""
    return int(np.asarray(_result_of(failure)._value))


# ---------------------------------------------------------------- statistics
def _leaf(x):
    return None if x is None else jnp.asarray(x)


def _int(x):
    return None if x is None else jnp.asarray(x, jnp.int64)


def _float(x):
    return None if x is None else jnp.asarray(x, jnp.float64)


class Stats(eqx.Module, Mapping):
    """A run's statistics: a mapping of the fields that are set (not None), in this order.

    Counts and times are array leaves; ``solver`` and ``native`` (labels, part of
    the run's choice) are static. Read as a mapping, values are Python numbers
    (``int``, ``float``, ``bool``, ``str``), as the dicts of before.

    Attributes:
        steps, accepted_steps, rejected_steps: solver steps (all chunks of this call's result).
        rhs_evaluations: vector-field evaluations (the free tether).
        chunks, chunks_done: chunks of the run; chunks finished.
        wall_time_s: this call's wall time (s); batch_wall_time_s: the batch's (one case of a batch).
        compile_time_s, solve_time_s, first_chunk_s: compile, solve and first chunk time (s).
        solver: the solver's name; rtol, atol: its tolerances.
        native: whether the native kernel stepped; native_reason: why not (absent when it did).
        devices, processes: the devices and processes of a batch.
        max_dt, node_crossings: "ros2w" only: its largest planned step (s) and the node
            crossings its step grid ends steps at.
    """

    steps: jax.Array | None = eqx.field(default=None, converter=_int)
    accepted_steps: jax.Array | None = eqx.field(default=None, converter=_int)
    rejected_steps: jax.Array | None = eqx.field(default=None, converter=_int)
    rhs_evaluations: jax.Array | None = eqx.field(default=None, converter=_int)
    chunks: jax.Array | None = eqx.field(default=None, converter=_int)
    chunks_done: jax.Array | None = eqx.field(default=None, converter=_int)
    wall_time_s: jax.Array | None = eqx.field(default=None, converter=_float)
    batch_wall_time_s: jax.Array | None = eqx.field(default=None, converter=_float)
    compile_time_s: jax.Array | None = eqx.field(default=None, converter=_float)
    solve_time_s: jax.Array | None = eqx.field(default=None, converter=_float)
    first_chunk_s: jax.Array | None = eqx.field(default=None, converter=_float)
    solver: str | None = eqx.field(default=None, static=True)
    rtol: jax.Array | None = eqx.field(default=None, converter=_float)
    atol: jax.Array | None = eqx.field(default=None, converter=_float)
    native: bool | None = eqx.field(default=None, static=True)
    native_reason: str | None = eqx.field(default=None, static=True)
    devices: jax.Array | None = eqx.field(default=None, converter=_int)
    processes: jax.Array | None = eqx.field(default=None, converter=_int)
    max_dt: jax.Array | None = eqx.field(default=None, converter=_float)
    node_crossings: jax.Array | None = eqx.field(default=None, converter=_int)

    @classmethod
    def of(cls, mapping) -> Stats:
        """A :class:`Stats` from a mapping of its field names (a Stats is returned as it is)."""
        if isinstance(mapping, Stats):
            return mapping
        mapping = dict(mapping)
        unknown = sorted(set(mapping) - set(_STATS_FIELDS))
        if unknown:
            raise ValueError(f"stats = {unknown} are invalid keys: valid keys are {', '.join(_STATS_FIELDS)}")
        if mapping.get("native") is not None:
            mapping["native"] = bool(mapping["native"])
        return cls(**mapping)

    def __getitem__(self, key):
        if key not in _STATS_FIELDS:
            raise KeyError(key)
        value = getattr(self, key)
        if value is None:
            raise KeyError(key)
        if isinstance(value, (str, bool)) or isinstance(value, jax.core.Tracer):
            return value
        return np.asarray(value).item()

    def __iter__(self) -> Iterator[str]:
        return (k for k in _STATS_FIELDS if getattr(self, k) is not None)

    def __len__(self) -> int:
        return sum(1 for _ in self)

    __eq__ = eqx.Module.__eq__
    __hash__ = eqx.Module.__hash__


_STATS_FIELDS = tuple(f for f in Stats.__dataclass_fields__)
