"""The option objects of :func:`tether_jax.simulate`, :func:`tether_jax.climb` and ``climb_batch``.

As diffrax's ``SaveAt`` and ``PIDController``, each is a small immutable
(frozen, hashable) value checked when it is made, so a bad value is refused
with the one-line error (the parameter, its value, the valid range) before
anything is compiled:

- :class:`SolveOptions`: the solver, its tolerances, first and fixed step, step
  limit, and the native kernel;
- :class:`SaveOptions`: the chunks and what each saves;
- :class:`RunOptions`: checkpoints, progress, the per-chunk callback, whether a
  failure raises, and the size limits checked up front;
- :class:`Checks`: the physical bounds every chunk must keep.

A field left at None takes the entry point's own default (the climb's atol
is 1 m and its chunk 4 h, the free tether's 1e-6 and 1 h):
:func:`resolve_options` fills them in, refuses a field the entry point does
not have, and maps the old keyword spellings (``rtol=...``,
``chunk_duration=...``) onto the objects with one DeprecationWarning naming
the new spelling. Units: SI (s, m, m/s, J, bytes).
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass

from .._base.validate import count, positive_float
from .methods import SOLVERS

__all__ = [
    "ENTRY_POINTS",
    "OLD_KEYWORDS",
    "AUTO",
    "AUTO_ROSW_MIN_SEGMENTS",
    "ROSW",
    "SOLVER_NAMES",
    "Checks",
    "RunOptions",
    "SaveOptions",
    "SolveOptions",
    "as_options",
    "auto_solver",
    "resolve_options",
]

#: the Rosenbrock-W climb engine's name (tether_jax.simulation.climb_rosw)
ROSW = "ros2w"
#: the default: the entry point picks (see :func:`auto_solver`)
AUTO = "auto"
#: "auto" climbs on ros2w from this many segments (native not required): there its
#: 100 s steps are within 1e-3 of Dopri8 and 3x faster than Dopri8 with the native kernel (n = 1000,
#: benchmarks/RESULTS.md); below it the node-scale waves are slow (2 c / l is 0.06 rad/s at n = 100)
#: and physical, ros2w would have to resolve them, and Dopri8 is the cheaper of the two
AUTO_ROSW_MIN_SEGMENTS = 500
#: every solver name: "auto", the explicit Runge-Kutta methods, then the climbs' Rosenbrock-W engine
SOLVER_NAMES = (AUTO, *SOLVERS, ROSW)
#: the entry points that take the option objects
ENTRY_POINTS = ("simulate", "climb", "climb_batch")
#: the most steps one compiled chunk can count (diffrax's int32 step counter)
_STEP_LIMIT = 2**31 - 1


def _optional(name: str, value, unit: str = ""):
    return None if value is None else positive_float(name, value, unit)


def _choice(name: str, value, choices) -> None:
    if value not in choices:
        raise ValueError(f"{name} = {value!r} is invalid: valid values are {', '.join(map(repr, choices))}")


@dataclass(frozen=True)
class SolveOptions:
    """How the state is advanced: the solver, its tolerances and step limits.

    Attributes:
        solver: "auto" (default: "ros2w" for a ``climb`` at
            ``n_segments`` >= :data:`AUTO_ROSW_MIN_SEGMENTS` unless ``native`` is
            True, else "dopri8"; :func:`auto_solver`; ``stats["solver"]`` names the
            one that ran), "dopri8", "tsit5", "dopri5" (adaptive, PID step
            control), "rk4_fixed" (classical RK4 at the constant ``fixed_dt``)
            or, climbs only, "ros2w" (the Rosenbrock-W engine: ROS2 with a
            frozen structured W on a planned grid of steps of at most
            ``max_dt``, :mod:`tether_jax.simulation.climb_rosw`; any number of
            climbers in ``climb`` and ``climb_batch``, one in the traced climb outputs).
        rtol: relative tolerance of the adaptive solvers.
        atol: absolute tolerance of the displacements (m); None: the entry
            point's default (1e-6 for ``simulate``, 1 m for ``climb``).
        velocity_atol: the velocities' absolute tolerance (m/s); None: ``atol * omega_E``.
        dt0: first step (s); None lets diffrax choose.
        fixed_dt: the constant step of "rk4_fixed" (s); the paper's 0.05 s.
        max_steps: step limit per chunk; None allows a mean step of 1 ms.
        max_dt: "ros2w" only: its largest step (s); None: 100 s. Steps also
            end at every node crossing, the start and arrival and the chunk
            ends, and are at most 2.5 s in the speed's ramps (max_dt / 40
            within 2.5-20 s: climb_rosw.ramp_dt).
        native: the native CPU kernel (None: when available; True: require it;
            False: the pure-JAX solvers).

    The values are checked as given and kept as given (not converted), so a
    checkpoint's fingerprint is the one the keywords of before gave.
    """

    solver: str = AUTO
    rtol: float = 1e-8
    atol: float | None = None
    velocity_atol: float | None = None
    dt0: float | None = None
    fixed_dt: float = 0.05
    max_steps: int | None = None
    native: bool | None = None
    max_dt: float | None = None

    def __post_init__(self):
        _choice("solver", self.solver, SOLVER_NAMES)
        positive_float("rtol", self.rtol, "")
        _optional("atol", self.atol, "m")
        _optional("velocity_atol", self.velocity_atol, "m/s")
        _optional("dt0", self.dt0, "s")
        positive_float("fixed_dt", self.fixed_dt, "s")
        if self.max_steps is not None:
            count("max_steps", self.max_steps, 1, _STEP_LIMIT)
        _choice("native", self.native, (None, True, False))
        _optional("max_dt", self.max_dt, "s")
        if self.max_dt is not None and self.solver != ROSW:
            raise ValueError(
                f"max_dt = {self.max_dt!r} is invalid for solver = {self.solver!r}: it is ros2w's step "
                "(give solver='ros2w' with it)"
            )


@dataclass(frozen=True)
class SaveOptions:
    """How the run is chunked and what each chunk saves.

    One class for both entry points (the union of their fields), so that one
    object describes "how often" wherever it is passed; a field the entry
    point does not have must stay None (it is refused, not ignored), and
    None elsewhere means the entry point's default.

    Attributes:
        chunk_duration: one compiled solve, progress tick and checkpoint per
            chunk (s); None: 1 h for ``simulate``, 4 h for the climbs.
        saves_per_chunk: ``simulate`` only: equally spaced saves per chunk (default 60).
        save_interval: climbs only: spacing of the track saves (s; default 120).
        snapshot_interval: climbs only: spacing of the tether-shape snapshots (s; default 3600).
        node_stride: save (simulate) or snapshot (climbs) every k-th node and
            the counterweight; None: about 100 (simulate; all when N <= 101)
            or 200 (climbs) nodes.
    """

    chunk_duration: float | None = None
    saves_per_chunk: int | None = None
    save_interval: float | None = None
    snapshot_interval: float | None = None
    node_stride: int | None = None

    def __post_init__(self):
        _optional("chunk_duration", self.chunk_duration, "s")
        if self.saves_per_chunk is not None:
            count("saves_per_chunk", self.saves_per_chunk, 1, 10_000_000)
        _optional("save_interval", self.save_interval, "s")
        _optional("snapshot_interval", self.snapshot_interval, "s")
        if self.node_stride is not None:
            count("node_stride", self.node_stride, 1, _STEP_LIMIT)


@dataclass(frozen=True)
class RunOptions:
    """How the run is driven: checkpoints, progress, failures, and its size limits.

    Attributes:
        checkpoint_dir: write each chunk there and resume from it.
        progress: a tqdm bar over chunks; None shows it on a terminal when
            there is more than one chunk.
        on_chunk: called as ``on_chunk(index, record)`` after each finished chunk.
        throw: raise a ``SimulationError`` on failure; else return what was
            finished with its message. None: True (``climb_batch`` never raises:
            its cases carry their failures, so it refuses a value here).
        max_chunks: the most chunks a run may have (t1 / chunk_duration).
        max_memory_bytes: the most memory the saved output may take (default 2 GiB).
    """

    checkpoint_dir: str | os.PathLike | None = None
    progress: bool | None = None
    on_chunk: Callable[[int, dict], None] | None = None
    throw: bool | None = None
    max_chunks: int = 10_000
    max_memory_bytes: float = 2 * 2**30

    def __post_init__(self):
        if self.checkpoint_dir is not None and not isinstance(self.checkpoint_dir, (str, os.PathLike)):
            raise ValueError(f"checkpoint_dir = {self.checkpoint_dir!r} is invalid: give a folder path or None")
        _choice("progress", self.progress, (None, True, False))
        if self.on_chunk is not None and not callable(self.on_chunk):
            raise ValueError(f"on_chunk = {self.on_chunk!r} is invalid: give a function (index, record) or None")
        _choice("throw", self.throw, (None, True, False))
        count("max_chunks", self.max_chunks, 1, 10**9)
        m = self.max_memory_bytes
        if isinstance(m, bool) or not (isinstance(m, (int, float)) and m > 0):
            raise ValueError(f"max_memory_bytes = {m!r} is invalid: valid range is (0, inf)")


@dataclass(frozen=True)
class Checks:
    """The physical bounds every solved chunk must keep before it is stored.

    Attributes:
        physics_checks: ``simulate`` only: False skips every check (to study a failure).
        energy_check: ``simulate`` only: "auto", "conserved", "dissipative" or None.
        energy_tolerance: the energy bound as a fraction (``simulate``: of the
            perturbation energy; climbs: of the drives' work); climbs: None
            checks no energy balance.
        energy_floor: ``simulate`` only: plus this many joules (default 1 J).
        max_displacement: no node farther than this from its equilibrium (m); None: 0.1 L.
    """

    physics_checks: bool = True
    energy_check: str | None = "auto"
    energy_tolerance: float | None = 1e-3
    energy_floor: float = 1.0
    max_displacement: float | None = None

    def __post_init__(self):
        _choice("physics_checks", self.physics_checks, (True, False))
        _choice("energy_check", self.energy_check, ("auto", "conserved", "dissipative", None))
        _optional("energy_tolerance", self.energy_tolerance, "")
        f = self.energy_floor
        if isinstance(f, bool) or not (isinstance(f, (int, float)) and math.isfinite(f) and f >= 0):
            raise ValueError(f"energy_floor = {f!r} is invalid: valid range is [0, inf) (J)")
        _optional("max_displacement", self.max_displacement, "m")


_CLASSES = {"solve": SolveOptions, "save": SaveOptions, "run": RunOptions, "checks": Checks}
_FIELDS = {group: [f.name for f in dataclasses.fields(cls)] for group, cls in _CLASSES.items()}
#: the fields added after the keyword signatures (never keywords: the option objects only)
_NEW_FIELDS = ("max_dt",)
#: old keyword -> the option object (argument name) that now holds it
OLD_KEYWORDS = {name: group for group, names in _FIELDS.items() for name in names if name not in _NEW_FIELDS}
#: the fields an entry point does not have (they must stay at their class default)
_NOT_IN = {
    "simulate": {"save": ("save_interval", "snapshot_interval")},
    "climb": {
        "save": ("saves_per_chunk",),
        "checks": ("physics_checks", "energy_check", "energy_floor"),
    },
}
_NOT_IN["climb_batch"] = {**_NOT_IN["climb"], "run": ("throw",)}
#: the entry points' own defaults of the fields left at None
_DEFAULTS = {
    "simulate": {"solve": {"atol": 1e-6}, "save": {"chunk_duration": 3600.0, "saves_per_chunk": 60}},
    "climb": {
        "solve": {"atol": 1.0},
        "save": {"chunk_duration": 4 * 3600.0, "save_interval": 120.0, "snapshot_interval": 3600.0},
        "run": {"throw": True},
    },
}
_DEFAULTS["simulate"]["run"] = {"throw": True}
_DEFAULTS["climb_batch"] = {k: v for k, v in _DEFAULTS["climb"].items() if k != "run"}
#: the entry points whose "auto" solver is picked at their call (auto_solver) and that take ros2w
_CLIMBS = ("climb", "climb_batch")
_CLASS_NAMES = {"solve": "SolveOptions", "save": "SaveOptions", "run": "RunOptions", "checks": "Checks"}


def resolve_options(entry: str, solve=None, save=None, run=None, checks=None, old: dict | None = None):
    """(SolveOptions, SaveOptions, RunOptions, Checks) of one call of ``entry``, every default filled in.

    ``old``: the deprecated keywords given (``rtol=...``); each is mapped onto
    its object with one DeprecationWarning naming the new spelling. A keyword
    that conflicts with the object also given (a different value) is a
    ValueError; a field ``entry`` does not have, set to other than its
    default, is a ValueError too.
    """
    given = {"solve": solve, "save": save, "run": run, "checks": checks}
    for group, obj in given.items():
        if obj is not None and not isinstance(obj, _CLASSES[group]):
            raise ValueError(
                f"{group} = {obj!r} is invalid: give a tether_jax.{_CLASS_NAMES[group]} or None"
            )
    old = dict(old or {})
    unknown = sorted(k for k in old if k not in OLD_KEYWORDS)
    if unknown:
        raise TypeError(f"{entry}() got an unexpected keyword argument {unknown[0]!r}")
    out = []
    for group, cls in _CLASSES.items():
        obj = given[group] if given[group] is not None else cls()
        mine = {k: v for k, v in old.items() if OLD_KEYWORDS[k] == group}
        if given[group] is not None:
            for k, v in mine.items():
                if getattr(obj, k) != v:
                    raise ValueError(
                        f"{k} = {v!r} conflicts with {group}={_CLASS_NAMES[group]}({k}={getattr(obj, k)!r}): "
                        f"give it once, in {_CLASS_NAMES[group]}"
                    )
        obj = dataclasses.replace(obj, **mine) if mine else obj
        for k in _NOT_IN[entry].get(group, ()):
            default = next(f.default for f in dataclasses.fields(cls) if f.name == k)
            if getattr(obj, k) != default:
                raise ValueError(
                    f"{_CLASS_NAMES[group]}.{k} = {getattr(obj, k)!r} is invalid for {entry}: it has no {k} "
                    f"(leave it at {default!r})"
                )
        if group == "solve" and obj.solver == ROSW and entry not in _CLIMBS:
            raise ValueError(f"solver = 'ros2w' is invalid for {entry}: it is the climbs' engine")
        if group == "solve" and obj.solver == AUTO and entry not in _CLIMBS:
            obj = dataclasses.replace(obj, solver="dopri8")  # the climb picks at its own call (auto_solver)
        fill = {k: v for k, v in _DEFAULTS[entry].get(group, {}).items() if getattr(obj, k) is None}
        out.append(dataclasses.replace(obj, **fill) if fill else obj)
    if old:
        _warn_old(entry, old)
    return tuple(out)


def auto_solver(solve: SolveOptions, n_segments: int) -> SolveOptions:
    """``solve`` with "auto" made the climb's solver: "ros2w" at ``n_segments`` >=
    :data:`AUTO_ROSW_MIN_SEGMENTS` (any number of climbers) unless the native kernel is required
    (``native=True``), else "dopri8" (so that a run below the threshold is the run of before,
    checkpoints included)."""
    if solve.solver != AUTO:
        return solve
    rosw = n_segments >= AUTO_ROSW_MIN_SEGMENTS and solve.native is not True
    return dataclasses.replace(solve, solver=ROSW if rosw else "dopri8")


def _warn_old(entry: str, old: dict) -> None:
    groups: dict[str, list[str]] = {}
    for k in old:
        groups.setdefault(OLD_KEYWORDS[k], []).append(f"{k}=...")
    new = ", ".join(f"{g}=tj.{_CLASS_NAMES[g]}({', '.join(ks)})" for g, ks in groups.items())
    warnings.warn(
        f"tether_jax.{entry}({', '.join(f'{k}=...' for k in old)}) is deprecated: pass {new}",
        DeprecationWarning,
        stacklevel=4,
    )


def as_options(kw: dict) -> dict:
    """The keywords ``kw`` with the old option spellings (``rtol=``, ``chunk_duration=`` ...)
    gathered into their objects (merged into a ``solve=``/``save=``/... object already there), the
    other keywords as they are; no warning. For the package's own pass-throughs whose APIs take
    a climb's keywords as a dict (the climb sweep's ``climb_options``, ``design_climb``'s
    ``climb_kwargs``); the value check is the objects' own.
    """
    out = {k: v for k, v in kw.items() if k not in OLD_KEYWORDS}
    for group, cls in _CLASSES.items():
        mine = {k: v for k, v in kw.items() if OLD_KEYWORDS.get(k) == group}
        if mine:
            base = out.get(group)
            out[group] = cls(**mine) if base is None else dataclasses.replace(base, **mine)
    return out
