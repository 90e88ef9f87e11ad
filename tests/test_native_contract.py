"""The native kernel's physics contract (tether_jax.native.contract): every input field has a rule.

The field-walking tests need no kernel; the fallback test runs the pure-JAX
step either way (the refused input never reaches the kernel).
"""

from __future__ import annotations

import dataclasses
import types
import typing

import equinox as eqx
import numpy as np
import pytest

import tether_jax as tj
from tether_jax.native import contract, kernel
from tether_jax.native.dispatch import native_choice
from tether_jax.physics.climber import Climber, ClimbGeometry, climb_geometry, stack_climbers
from tether_jax.physics.control import ShapedSpeedProfile, SpeedProfile
from tether_jax.physics.dynamics import Reference, TetherSystem
from tether_jax.physics.elevator import Coupling
from tether_jax.physics.params import TetherParams
from tether_jax.physics.tides import Tides

ROOTS = (TetherSystem, Reference, ClimbGeometry, Climber, Coupling, TetherParams)


def _tables(rule, found):
    """Every Table under ``rule`` (ByType's tables included) and the types ByType refuses."""
    if isinstance(rule, contract.Table):
        found.setdefault("tables", []).append(rule)
        for sub in rule.rules.values():
            _tables(sub, found)
    elif isinstance(rule, contract.ByType):
        found.setdefault("refused", set()).update(rule.refused)
        for table in rule.tables:
            _tables(table, found)
    return found


def _all_tables():
    found = {}
    for root in (contract.FREE, contract.CLIMB, contract.PARAMS):
        _tables(root, found)
    return found


def _module_types(cls, seen):
    """``cls`` and every eqx.Module type its fields' annotations name, recursively."""
    if cls in seen:
        return seen
    seen.add(cls)
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        stack = [hints[f.name]]
        while stack:
            t = stack.pop()
            if isinstance(t, type) and issubclass(t, eqx.Module):
                _module_types(t, seen)
            elif isinstance(t, types.UnionType) or typing.get_origin(t) is typing.Union:
                stack.extend(typing.get_args(t))
    return seen


def test_every_field_of_every_input_type_has_a_rule():
    """Fails when TetherSystem, Climber, Coupling, ... (or a nested option type) gains a field the table lacks."""
    found = _all_tables()
    by_cls = {}
    for table in found["tables"]:
        if table.cls is not dict:
            by_cls.setdefault(table.cls, []).append(table)
    reachable = set()
    for root in ROOTS:
        _module_types(root, reachable)
    for cls in reachable:
        if cls in found["refused"]:
            continue  # refused as a whole (the shaped profile)
        assert cls in by_cls, f"{cls.__name__} is an input type the native contract has no table for"
    for cls, tables in by_cls.items():
        names = {f.name for f in dataclasses.fields(cls)}
        for table in tables:
            assert set(table.rules) == names, (
                f"{cls.__name__}: fields {sorted(names - set(table.rules))} missing from the native contract, "
                f"{sorted(set(table.rules) - names)} listed but gone"
            )


def test_the_walk_finds_a_new_field():
    """The check above is not vacuous: a table that misses a field is caught by supports' walk too."""
    short = contract.Table(Coupling, {k: v for k, v in contract.COUPLING.rules.items() if k != "r_min"})
    why = contract._walk(short, Coupling(), "coupling")
    assert why == "coupling.r_min: the C++ kernel's contract does not list this field"


def test_packed_inputs_are_carried_fields():
    """Every input the kernel is packed with names a field the table marks carried (or a derived one)."""
    derived = {"climbers.profile.accel_time", "climbers.profile.cruise_time", "friction_time"}
    names = (*kernel.TETHER_INPUTS, *kernel.CLIMBER_ROWS, *kernel.COUPLING_ROWS)
    assert len(set(names)) == len(names)
    for name in names:
        if name in derived:
            continue
        rule = contract.CLIMB
        for part in name.split("."):
            rule = rule.tables[0] if isinstance(rule, contract.ByType) else rule
            rule = rule.rules[part]
        assert rule == contract.CARRIED, name


@pytest.fixture(scope="module")
def tether():
    p = tj.TetherParams(n_segments=10)
    return p, tj.solve_equilibrium(p, 0.0)


def test_supports_refuses_what_the_climb_kernel_lacks(tether):
    p, eq = tether
    system = eq.system(p)
    climbers = stack_climbers(Climber(SpeedProfile(distance=1e6)))
    coupling = Coupling()
    assert contract.supports(system) == (True, None)
    assert contract.supports(system, climbers, coupling) == (True, None)
    tides = Tides.at("2026-03-20T00:00")
    tidal = eqx.tree_at(lambda s: s.tides, system, tides, is_leaf=lambda x: x is None)
    assert contract.supports(tidal) == (True, None)  # the free kernel carries the tides
    assert contract.supports(tidal, climbers, coupling) == (
        False,
        "system.tides = Tides: the C++ kernel does not carry it",
    )
    shaped = Climber(ShapedSpeedProfile(SpeedProfile(distance=1e6), [0.1], [0.0]))
    ok, why_geometry = contract.supports(system, climbers, coupling, geometry=climb_geometry(eq))
    assert ok and why_geometry is None
    fixed = eqx.tree_at(lambda g: g.contact, climb_geometry(eq), np.array([3]), is_leaf=lambda x: x is None)
    ok, why = contract.supports(system, climbers, coupling, geometry=fixed)
    assert not ok and why.startswith("geometry.contact = ")
    ok, why = contract.supports(system, stack_climbers(shaped), coupling)
    assert not ok and why == "climbers.profile = ShapedSpeedProfile: the C++ kernel does not carry it"
    # native=True with a refused input: a one-line ValueError naming the field, before any solve.
    with pytest.raises(ValueError, match="native = True is invalid here: climbers.profile = ShapedSpeedProfile"):
        native_choice(True, system, stack_climbers(shaped), coupling)
    assert native_choice(None, system, stack_climbers(shaped), coupling) == (False, why)


def test_a_refused_climb_runs_pure_jax_says_why_and_matches_native_false(tether):
    """A shaped speed profile: the climb kernel lacks it, so native=None runs the pure-JAX step,
    records the reason in stats, and gives native=False's answer (the same solver, so to round-off)."""
    p, eq = tether
    base = SpeedProfile(distance=2e5, cruise_speed=200.0, accel_distance=2e4, decel_time=200.0)
    climber = Climber(ShapedSpeedProfile(base, [0.05], [0.02]), start_distance=1e5)
    kw = dict(t1=1800.0, progress=False, solver="tsit5")
    auto = tj.climb(p, eq, climber, native=None, **kw)
    off = tj.climb(p, eq, climber, native=False, **kw)
    assert auto.stats["native"] is False
    assert auto.stats["native_reason"] == "climbers.profile = ShapedSpeedProfile: the C++ kernel does not carry it"
    assert off.stats["native_reason"] == "native = False"
    for key in ("positions", "tension", "max_lateral"):
        a, b = np.asarray(auto.track[key]), np.asarray(off.track[key])
        assert np.allclose(a, b, rtol=1e-9, atol=1e-9 * np.max(np.abs(b))), key
