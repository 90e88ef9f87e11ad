"""The native kernel's physics contract: which inputs the C++ step carries, field by field.

Every field of the vector fields' inputs (:class:`TetherSystem` and its
:class:`Earth` and :class:`Tides`, the :class:`Reference`, and for a climb the
:class:`ClimbGeometry`, the stacked :class:`Climber` with its speed profile and
gains, and the :class:`Coupling`) has one rule in :data:`FREE` or :data:`CLIMB`:

- :data:`CARRIED`: the kernel packs it (:func:`tether_jax.native.kernel`'s
  inputs, keyed by these field paths) and uses it;
- :data:`OUTSIDE`: read around the step only, by the pure-JAX code that runs
  there in either case (the initial state, the saved track), never by the step;
- ``Only(v)``: carried only at the value ``v`` (the climb kernel has no tides,
  and finds the contact spring from the state);
- ``OneOf(values)``: carried at those values only;
- a :class:`Table`: a module, field by field; ``ByType``: a module whose type
  must be one of those listed (the climb kernel has only the half-sine
  :class:`SpeedProfile` built in, not the shaped profile).

:func:`supports` walks the given inputs against the table and returns
``(ok, reason)``; a refusal names the first field the kernel does not carry
(``"climbers.profile = ShapedSpeedProfile: the C++ kernel does not carry it"``),
and the simulators then run the pure-JAX step and record the reason in
``stats["native_reason"]``. ``tests/test_native_contract.py`` fails when one
of these types gains a field the table does not list.
"""

from __future__ import annotations

import dataclasses

from ..physics.anchor import AnchorMotion, AnchorPose
from ..physics.anchor_feedback import AnchorFeedback
from ..physics.climber import Climber, ClimbGeometry
from ..physics.constants import Earth
from ..physics.control import PIGains, ShapedSpeedProfile, SpeedProfile
from ..physics.dampers import Dampers
from ..physics.dynamics import Reference, TetherSystem
from ..physics.elevator import Coupling
from ..physics.params import TetherParams
from ..physics.profiles import ReversingSpeedProfile
from ..physics.tides import Tides

__all__ = ["CARRIED", "CLIMB", "FREE", "OUTSIDE", "PARAMS", "ByType", "OneOf", "Only", "Table", "supports"]

#: the kernel packs the field and uses it
CARRIED = "carried"
#: read only around the step (initial state, saved track), by pure JAX either way
OUTSIDE = "outside the step"


@dataclasses.dataclass(frozen=True)
class Only:
    """Carried only at ``value`` (None: only when absent)."""

    value: object


@dataclasses.dataclass(frozen=True)
class OneOf:
    """Carried at these values only."""

    values: tuple


@dataclasses.dataclass(frozen=True)
class Table:
    """The rules of a module's fields (every field of ``cls``); None values pass (an absent option)."""

    cls: type
    rules: dict


@dataclasses.dataclass(frozen=True)
class ByType:
    """A module of one of the listed types (each with its table); another type is
    refused (``refused``: the types known and refused, listed for the contract's test)."""

    tables: tuple
    refused: tuple = ()


EARTH = Table(Earth, {"mu": CARRIED, "omega": CARRIED, "radius": CARRIED, "j2": CARRIED})  # j2 None = 0
# The tides' bodies are computed in JAX once per step for all stage times
# (kernel._bodies) and the kernel adds their tidal acceleration and power per node.
TIDES = Table(
    Tides,
    {
        "epoch_tt_days": CARRIED,
        "tt_minus_ut1": CARRIED,
        "longitude": CARRIED,
        "mu_moon": CARRIED,
        "mu_sun": CARRIED,
        "moon": CARRIED,
        "sun": CARRIED,
        "epoch_utc": OUTSIDE,  # a label; the epoch is epoch_tt_days
    },
)


def _system(tides) -> Table:
    return Table(
        TetherSystem,
        {
            "anchor": CARRIED,
            "masses": CARRIED,
            "stiffness": CARRIED,
            "rest_lengths": CARRIED,
            "damping": CARRIED,
            "earth": EARTH,
            "tides": tides,
            "dampers": ByType((), refused=(Dampers,)),  # the harvesting dampers (MODEL.md 10): pure JAX only
            # the moving anchor, open-loop or feedback (and the feedback's pose at one instant,
            # which the climb field puts there; MODEL.md 10): pure JAX only
            "anchor_motion": ByType((), refused=(AnchorMotion, AnchorFeedback, AnchorPose)),
        },
    )


REFERENCE = Table(Reference, {"positions": CARRIED, "differences": CARRIED})

#: the free tether's kernel (TetherRkStep)
FREE = Table(dict, {"system": _system(TIDES), "reference": REFERENCE})

PROFILE = Table(
    SpeedProfile,
    {
        "distance": CARRIED,  # through accel_time, cruise_time (derived in JAX)
        "cruise_speed": CARRIED,
        "accel_distance": CARRIED,  # through accel_time
        "decel_time": CARRIED,
        "start_time": CARRIED,
    },
)
CLIMBER = Table(
    Climber,
    {
        "profile": ByType((PROFILE,), refused=(ShapedSpeedProfile, ReversingSpeedProfile)),
        "mass": CARRIED,
        "start_distance": OUTSIDE,  # the initial state only
        "direction": CARRIED,
        "gains": Table(PIGains, {"kp": CARRIED, "ki": CARRIED}),
    },
)
COUPLING = Table(
    Coupling,
    {
        "r_min": CARRIED,
        "reaction": CARRIED,
        "parking": OneOf(("controller", "friction")),  # the kernel's `friction` attribute
        "feed_forward": CARRIED,
    },
)
GEOMETRY = Table(
    ClimbGeometry,
    {
        "tangents": CARRIED,
        "arc": OUTSIDE,  # the track's distance
        "vertical": OUTSIDE,  # the track's vertical amplitude
        "contact": Only(None),  # the kernel finds the contact spring from the state
    },
)

#: the climb's kernel (TetherClimbStep): no tides
CLIMB = Table(
    dict,
    {
        "system": _system(Only(None)),
        "reference": REFERENCE,
        "geometry": GEOMETRY,
        "climbers": CLIMBER,
        "coupling": COUPLING,
    },
)

#: how each TetherParams field reaches the kernel: through the system built from it
PARAMS = Table(
    TetherParams,
    {
        "design_stress": "system.stiffness, system.masses",
        "youngs_modulus": "system.stiffness",
        "density": "system.masses",
        "anchor_area": "system.stiffness, system.masses",
        "length": "system.rest_lengths",
        "n_segments": "the arrays' length",
        "damping_time": "system.damping",
        "earth": "system.earth",
        "tides": "system.tides",
    },
)


def _shown(value) -> str:
    if value is None or isinstance(value, (str, bool, int, float)):
        return repr(value)
    return type(value).__name__


def _walk(rule, value, path: str) -> str | None:
    """The reason ``value`` at ``path`` breaks ``rule``, or None."""
    refused = f"{path} = {_shown(value)}: the C++ kernel does not carry it"
    if isinstance(rule, str):  # CARRIED, OUTSIDE, or a PARAMS note
        return None
    if isinstance(rule, Only):
        ok = value is rule.value if rule.value is None else value == rule.value
        return None if ok else refused
    if isinstance(rule, OneOf):
        return None if value in rule.values else refused
    if value is None:
        return None
    if isinstance(rule, ByType):
        for table in rule.tables:
            if type(value) is table.cls:
                return _walk(table, value, path)
        return refused
    if rule.cls is not dict and not isinstance(value, rule.cls):
        return refused
    names = list(value) if isinstance(value, dict) else [f.name for f in dataclasses.fields(value)]
    for name in names:
        sub = f"{path}.{name}" if path else name
        if name not in rule.rules:
            return f"{sub}: the C++ kernel's contract does not list this field"
        why = _walk(rule.rules[name], value[name] if isinstance(value, dict) else getattr(value, name), sub)
        if why is not None:
            return why
    return None


def supports(system, climbers=None, coupling=None, *, geometry=None) -> tuple[bool, str | None]:
    """(ok, reason): whether the kernel carries these inputs (the free tether's, or with
    ``climbers`` and ``coupling`` the climb's); ``reason`` names the first field it does not."""
    if climbers is None:
        why = _walk(FREE, {"system": system}, "")
    else:
        inputs = {"system": system, "climbers": climbers, "coupling": coupling}
        if geometry is not None:
            inputs["geometry"] = geometry
        why = _walk(CLIMB, inputs, "")
    return why is None, why
