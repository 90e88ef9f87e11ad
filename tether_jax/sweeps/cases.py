"""The cases of a sweep: grids (outer products) or lists of latitude, speed and any parameter.

A sweep's cases are named by the parameters in :data:`PARAMETERS`: the
anchor latitude, every physical field of :class:`tether_jax.TetherParams`,
the climber's speed, mass, start, profile and gains, and the coupling's
leaves. :class:`Grid` is the outer product of its axes (the result's
dimensions, in the given order); :class:`CaseList` is a list of cases (one
``case`` dimension, each parameter a coordinate along it). Parameters not
named keep the base values given to the sweep.

Each case becomes ordinary, validated objects (``TetherParams``, the
climber's keyword arguments, ``Coupling``) before anything is compiled; the
sweeps stack them into one batch (:mod:`tether_jax.sweeps.runs`).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["PARAMETERS", "CaseList", "Grid", "Parameter", "as_cases", "check_size"]

#: The defaults of every sweep's limits (``max_cases``, ``max_memory_bytes``).
DEFAULT_MAX_CASES = 100_000
DEFAULT_MAX_MEMORY_BYTES = 2 * 2**30


@dataclasses.dataclass(frozen=True)
class Parameter:
    """A sweepable parameter: which object it sets, its field there, its unit and what it is."""

    group: str  # "case", "tether", "climber", "gains", "coupling"
    field: str
    units: str
    long_name: str
    valid: str = "positive"  # the valid range: a key of RANGES, or "switch" (0 or 1)


#: The valid ranges, checked before anything is compiled: (low, high, low included, text).
RANGES = {
    "latitude": (-90.0, 90.0, True, "[-90, 90]"),
    "positive": (0.0, np.inf, False, "(0, inf)"),
    "nonnegative": (0.0, np.inf, True, "[0, inf)"),
    "unit": (0.0, 1.0, True, "[0, 1]"),
}
#: Parameters that are switches (a bool of the model): each value must be exactly 0 (off) or 1 (on).
SWITCHES = ("switch",)


#: Every parameter a sweep can vary (SI units; the latitude in degrees).
PARAMETERS: dict[str, Parameter] = {
    "latitude_deg": Parameter("case", "latitude_deg", "deg", "anchor latitude", "latitude"),
    "design_stress": Parameter("tether", "design_stress", "Pa", "design stress sigma0"),
    "youngs_modulus": Parameter("tether", "youngs_modulus", "Pa", "Young's modulus E"),
    "density": Parameter("tether", "density", "kg/m^3", "tether density"),
    "anchor_area": Parameter("tether", "anchor_area", "m^2", "anchor cross-section A_1"),
    "length": Parameter("tether", "length", "m", "unstrained tether length L"),
    "damping_time": Parameter(
        "tether", "damping_time", "s", "Kelvin-Voigt retardation time eta", "nonnegative"
    ),
    "speed": Parameter("climber", "speed", "m/s", "climber cruise speed v_c"),
    "mass": Parameter("climber", "mass", "kg", "climber mass m_e"),
    "start_distance": Parameter("climber", "start_distance", "m", "climber start, along the tether"),
    "accel_distance": Parameter("climber", "accel_distance", "m", "distance covered accelerating H_a"),
    "decel_time": Parameter("climber", "decel_time", "s", "duration of the ramp down T_d"),
    "kp": Parameter("gains", "kp", "N s/m", "PI proportional gain K_P", "nonnegative"),
    "ki": Parameter("gains", "ki", "N/m", "PI integral gain K_I", "nonnegative"),
    "r_min": Parameter("coupling", "r_min", "m", "proximity tolerance R_min"),
    "reaction": Parameter(
        "coupling", "reaction", "1", "drive reaction on the tether (1 on, 0 off)", "switch"
    ),
    "feed_forward": Parameter("coupling", "feed_forward", "1", "drive feed-forward (1 on, 0 off)", "switch"),
    "residual_time": Parameter("climb", "residual_time", "s", "time parked after arrival", "nonnegative"),
}

ALIASES = {"latitude": "latitude_deg", "speeds": "speed", "latitudes": "latitude_deg"}

#: The groups each kind of sweep uses (a parameter of another group has no effect there: refused).
USES = {
    "equilibrium": {"case", "tether"},
    "modal": {"case", "tether"},
    "climb": {"case", "tether", "climber", "gains", "coupling", "climb"},
}


def _name(name: str) -> str:
    name = ALIASES.get(name, name)
    if name not in PARAMETERS:
        raise ValueError(
            f"sweep parameter {name!r} is unknown: valid names are {', '.join(PARAMETERS)} "
            f"(aliases: {', '.join(ALIASES)})"
        )
    return name


def _values(name: str, values) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.asarray(values, dtype=np.float64))
    except (TypeError, ValueError):
        raise ValueError(
            f"sweep parameter {name} = {values!r} is invalid: give a non-empty list of numbers"
        ) from None
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"sweep parameter {name} = {values!r} is invalid: give a non-empty list of numbers")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"sweep parameter {name} = {arr.tolist()} is invalid: every value must be finite")
    p = PARAMETERS[name]
    if p.valid in SWITCHES:
        bad = arr[(arr != 0.0) & (arr != 1.0)]
        if bad.size:
            raise ValueError(
                f"{name} = {arr.tolist()} is invalid: it is a switch, valid values are 0 (off) and 1 (on) "
                f"({bad.tolist()} are neither)"
            )
        return arr
    low, high, closed, text = RANGES[p.valid]
    ok = (arr >= low if closed else arr > low) & (arr <= high)
    if not np.all(ok):
        raise ValueError(
            f"{name} = {arr.tolist()} is invalid: valid range is {text} {p.units} ({arr[~ok].tolist()} outside)"
        )
    return arr


class Grid:
    """The outer product of parameter axes: ``Grid(latitude_deg=[0, 10, 20, 30], speed=[50, 80, 100])``.

    The result has one dimension per axis, in this order, with the values as
    its coordinate; the cases run in C order (the last axis fastest).
    """

    def __init__(self, **axes):
        if not axes:
            raise ValueError("Grid needs at least one axis, e.g. Grid(latitude_deg=[0, 30])")
        self.axes: dict[str, np.ndarray] = {}
        for name, values in axes.items():
            key = _name(name)
            if key in self.axes:
                raise ValueError(f"Grid: parameter {key!r} is given twice")
            self.axes[key] = _values(key, values)

    @property
    def dims(self) -> tuple[str, ...]:
        return tuple(self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(v.size for v in self.axes.values())

    @property
    def coords(self) -> dict[str, tuple]:
        """xarray coordinates: each axis along its own dimension."""
        return {name: ((name,), values) for name, values in self.axes.items()}

    def cases(self) -> list[dict[str, float]]:
        return [dict(zip(self.axes, combo, strict=True)) for combo in itertools.product(*self.axes.values())]

    def names(self) -> tuple[str, ...]:
        return self.dims

    def to_json(self) -> dict:
        return {"grid": {k: v.tolist() for k, v in self.axes.items()}}


class CaseList:
    """A list of cases, each a mapping of parameters: one ``case`` dimension, each parameter a coordinate.

    Every case names the same parameters.
    """

    def __init__(self, cases: Sequence[Mapping[str, float]]):
        cases = list(cases)
        for i, case in enumerate(cases):
            if not isinstance(case, Mapping):
                raise ValueError(
                    f"CaseList: case {i} is a {type(case).__name__} ({case!r}): each case must be a mapping of "
                    "parameter names to numbers, e.g. {'latitude_deg': 10.0}"
                )
        cases = [dict(c) for c in cases]
        if not cases:
            raise ValueError("CaseList needs at least one case")
        names = [_name(k) for k in cases[0]]
        rows = []
        for i, case in enumerate(cases):
            keys = [_name(k) for k in case]
            if sorted(keys) != sorted(names):
                raise ValueError(
                    f"CaseList: case {i} names {sorted(keys)}, case 0 names {sorted(names)}: every case "
                    "must name the same parameters"
                )
            rows.append({_name(k): v for k, v in case.items()})
        self.columns = {n: _values(n, [r[n] for r in rows]) for n in names}

    @property
    def dims(self) -> tuple[str, ...]:
        return ("case",)

    @property
    def shape(self) -> tuple[int, ...]:
        return (next(iter(self.columns.values())).size,)

    @property
    def coords(self) -> dict[str, tuple]:
        coords = {"case": (("case",), np.arange(self.shape[0]))}
        coords.update({name: (("case",), values) for name, values in self.columns.items()})
        return coords

    def cases(self) -> list[dict[str, float]]:
        return [
            {name: float(values[i]) for name, values in self.columns.items()} for i in range(self.shape[0])
        ]

    def names(self) -> tuple[str, ...]:
        return tuple(self.columns)

    def to_json(self) -> dict:
        return {"cases": {k: v.tolist() for k, v in self.columns.items()}}


def as_cases(spec) -> Grid | CaseList:
    """A :class:`Grid` or :class:`CaseList` from one, a mapping (a grid) or a list of mappings (cases)."""
    if isinstance(spec, (Grid, CaseList)):
        return spec
    if isinstance(spec, Mapping):
        return Grid(**spec)
    if isinstance(spec, Sequence) and not isinstance(spec, (str, bytes)):
        return CaseList(spec)
    raise ValueError(
        f"sweep cases must be a Grid, a CaseList, a mapping of parameter lists or a list of cases, "
        f"got {type(spec).__name__}"
    )


def check_uses(what: str, spec: Grid | CaseList) -> None:
    """Refuse parameters that a ``what`` sweep does not use (they would change nothing)."""
    allowed = USES[what]
    unused = [n for n in spec.names() if PARAMETERS[n].group not in allowed]
    if unused:
        raise ValueError(
            f"sweep --what {what}: parameter(s) {', '.join(unused)} have no effect on a {what} sweep "
            "(they set the climber, its coupling or its run): sweep them with what='climb'"
        )


def split(case: Mapping[str, float]) -> dict[str, dict]:
    """A case's values by group: {"case": {...}, "tether": {...}, "climber": {...}, ...}."""
    groups: dict[str, dict] = {g: {} for g in ("case", "tether", "climber", "gains", "coupling", "climb")}
    for name, value in case.items():
        p = PARAMETERS[name]
        groups[p.group][p.field] = float(value)
    return groups


def describe(spec: Grid | CaseList) -> str:
    """The cases as JSON (for the result's attributes)."""
    return json.dumps(spec.to_json())


def n_cases(spec: Grid | CaseList) -> int:
    """The number of cases (without building them)."""
    return int(np.prod(spec.shape, dtype=np.int64))


def check_size(what: str, spec: Grid | CaseList, per_case_bytes: float, max_cases, max_memory_bytes) -> None:
    """Refuse a sweep of more than ``max_cases`` cases, or whose output (``per_case_bytes`` per
    case, an estimate) would take more than ``max_memory_bytes``: before anything is built or compiled."""
    # imported here for import cost: _base.validate loads jax, the command line's --help reads this module
    from .._base.validate import count, positive_float

    max_cases = count("max_cases", max_cases, 1, 10**12)
    limit = positive_float("max_memory_bytes", max_memory_bytes, "bytes")
    size = n_cases(spec)
    shape = " x ".join(str(k) for k in spec.shape)
    if size > max_cases:
        raise ValueError(
            f"the {what} sweep has {size} cases ({shape}), more than max_cases = {max_cases}: sweep fewer "
            "values, or raise max_cases"
        )
    need = size * float(per_case_bytes)
    if need > limit:
        raise ValueError(
            f"the {what} sweep's output would take about {need / 1e9:.3g} GB ({size} cases x "
            f"{per_case_bytes / 1e6:.3g} MB): more than max_memory_bytes = {limit / 1e9:.3g} GB; sweep fewer "
            "cases or fewer segments, or raise max_memory_bytes"
        )
