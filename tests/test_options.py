"""The option objects of tj.simulate / tj.climb / climb_batch and the shim of the old keywords (issue 19).

The rule tested: every old keyword ``k=v`` resolves to the same option objects
as ``Group(k=v)`` (the field set to v, every other field at the entry point's
default of before), and bad values are refused with a one-line error naming
the parameter, before anything is compiled. No simulation is run.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import warnings
from pathlib import Path

import pytest

import tether_jax as tj
from tether_jax.integrate.options import AUTO_ROSW_MIN_SEGMENTS, OLD_KEYWORDS, auto_solver, resolve_options
from tether_jax.simulation.batch import climb_batch
from tether_jax.simulation.climbing import climb, paper_climber_shim


def _on_chunk(index, record):
    del index, record


#: a valid value other than the default for every old keyword
VALUES = {
    "solver": "tsit5",
    "rtol": 1e-7,
    "atol": 1e-3,
    "velocity_atol": 1e-5,
    "dt0": 0.1,
    "fixed_dt": 0.1,
    "max_steps": 1000,
    "native": False,
    "chunk_duration": 1800.0,
    "saves_per_chunk": 7,
    "save_interval": 60.0,
    "snapshot_interval": 600.0,
    "node_stride": 2,
    "checkpoint_dir": "no/such/folder",  # only named, never written
    "progress": False,
    "on_chunk": _on_chunk,
    "throw": False,
    "max_chunks": 5,
    "max_memory_bytes": 1e6,
    "physics_checks": False,
    "energy_check": "conserved",
    "energy_tolerance": 1e-2,
    "energy_floor": 2.0,
    "max_displacement": 1e5,
}
CLASSES = {"solve": tj.SolveOptions, "save": tj.SaveOptions, "run": tj.RunOptions, "checks": tj.Checks}
NOT_IN = {
    "simulate": {"save_interval", "snapshot_interval"},
    "climb": {"saves_per_chunk", "physics_checks", "energy_check", "energy_floor"},
    "climb_batch": {"saves_per_chunk", "physics_checks", "energy_check", "energy_floor", "throw"},
}
#: the defaults of the keyword signatures of before (tj.simulate, tj.climb, climb_batch)
OLD_DEFAULTS = {
    "simulate": dict(atol=1e-6, rtol=1e-8, solver="dopri8", fixed_dt=0.05, chunk_duration=3600.0,
                     saves_per_chunk=60, max_chunks=10_000, max_memory_bytes=2 * 2**30, throw=True,
                     physics_checks=True, energy_check="auto", energy_tolerance=1e-3, energy_floor=1.0),
    "climb": dict(atol=1.0, rtol=1e-8, solver="dopri8", fixed_dt=0.05, chunk_duration=4 * 3600.0,
                  save_interval=120.0, snapshot_interval=3600.0, max_chunks=10_000,
                  max_memory_bytes=2 * 2**30, throw=True, energy_tolerance=1e-3),
}  # fmt: skip
OLD_DEFAULTS["climb_batch"] = {k: v for k, v in OLD_DEFAULTS["climb"].items() if k != "throw"}
CASES = [(e, k) for e in ("simulate", "climb", "climb_batch") for k in VALUES if k not in NOT_IN[e]]


def test_every_field_has_a_test_value():
    assert set(VALUES) == set(OLD_KEYWORDS)


@pytest.mark.parametrize("entry", ["simulate", "climb", "climb_batch"])
def test_defaults_are_the_old_signatures(entry):
    resolved = resolve_options(entry)
    if entry != "simulate":  # "auto" stays for the climb to pick; below 500 segments it is the old dopri8
        assert resolved[0].solver == "auto"
        resolved = (auto_solver(resolved[0], AUTO_ROSW_MIN_SEGMENTS - 1), *resolved[1:])
    fields = {f: getattr(obj, f) for obj in resolved for f in (x.name for x in dataclasses.fields(obj))}
    for name, value in OLD_DEFAULTS[entry].items():
        assert fields[name] == value, name
    # the ones None meant something by before stay None
    for name in ("velocity_atol", "dt0", "max_steps", "native", "node_stride", "checkpoint_dir",
                 "progress", "on_chunk", "max_displacement"):  # fmt: skip
        assert fields[name] is None, name


@pytest.mark.parametrize(("entry", "key"), CASES)
def test_old_keyword_maps_onto_its_object(entry, key):
    value = VALUES[key]
    group = OLD_KEYWORDS[key]
    with pytest.warns(DeprecationWarning, match=rf"{group}=tj\.{CLASSES[group].__name__}\({key}=\.\.\.\)"):
        old = resolve_options(entry, old={key: value})
    new = resolve_options(entry, **{group: CLASSES[group](**{key: value})})
    assert old == new
    assert getattr(new[list(CLASSES).index(group)], key) == value
    # everything else is the default
    assert [o for g, o in zip(CLASSES, new, strict=True) if g != group] == [
        o for g, o in zip(CLASSES, resolve_options(entry), strict=True) if g != group
    ]


def test_many_old_keywords_warn_once():
    old = {"rtol": 1e-7, "chunk_duration": 60.0, "progress": False, "energy_check": None}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        solve, save, run, checks = resolve_options("simulate", old=old)
    assert len(caught) == 1 and caught[0].category is DeprecationWarning
    assert (solve.rtol, save.chunk_duration, run.progress, checks.energy_check) == (1e-7, 60.0, False, None)


def test_climb_energy_tolerance_none_means_no_check():
    with pytest.warns(DeprecationWarning):
        checks = resolve_options("climb", old={"energy_tolerance": None})[3]
    assert checks.energy_tolerance is None


def test_an_object_and_a_conflicting_keyword_is_an_error():
    with pytest.raises(ValueError, match=r"rtol = 1e-07 conflicts with solve=SolveOptions\(rtol=1e-06\)"):
        resolve_options("simulate", solve=tj.SolveOptions(rtol=1e-6), old={"rtol": 1e-7})
    # the same value twice is no conflict (still deprecated)
    with pytest.warns(DeprecationWarning):
        resolve_options("climb", solve=tj.SolveOptions(rtol=1e-6), old={"rtol": 1e-6})


@pytest.mark.parametrize(("entry", "key"), [(e, k) for e in NOT_IN for k in sorted(NOT_IN[e])])
def test_a_field_the_entry_point_lacks_is_refused(entry, key):
    group = OLD_KEYWORDS[key]
    with pytest.raises(ValueError, match=rf"{CLASSES[group].__name__}\.{key} = .* is invalid for {entry}"):
        resolve_options(entry, **{group: CLASSES[group](**{key: VALUES[key]})})


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError, match="unexpected keyword argument 'rtoll'"):
        resolve_options("simulate", old={"rtoll": 1e-7})
    with pytest.raises(ValueError, match="solve = .* is invalid: give a tether_jax.SolveOptions"):
        resolve_options("simulate", solve=tj.SaveOptions())


BAD = [
    (tj.SolveOptions, "solver", "euler"),
    (tj.SolveOptions, "rtol", -1e-8),
    (tj.SolveOptions, "atol", 0.0),
    (tj.SolveOptions, "velocity_atol", float("nan")),
    (tj.SolveOptions, "dt0", -1.0),
    (tj.SolveOptions, "fixed_dt", 0.0),
    (tj.SolveOptions, "max_steps", 0),
    (tj.SolveOptions, "max_steps", 2.5),
    (tj.SolveOptions, "native", "yes"),
    (tj.SaveOptions, "chunk_duration", -3600.0),
    (tj.SaveOptions, "saves_per_chunk", 0),
    (tj.SaveOptions, "save_interval", float("inf")),
    (tj.SaveOptions, "snapshot_interval", 0.0),
    (tj.SaveOptions, "node_stride", 0),
    (tj.RunOptions, "checkpoint_dir", 3),
    (tj.RunOptions, "progress", "no"),
    (tj.RunOptions, "on_chunk", 1),
    (tj.RunOptions, "throw", 0.5),
    (tj.RunOptions, "max_chunks", 0),
    (tj.RunOptions, "max_memory_bytes", -1.0),
    (tj.Checks, "physics_checks", None),
    (tj.Checks, "energy_check", "strict"),
    (tj.Checks, "energy_tolerance", 0.0),
    (tj.Checks, "energy_floor", -1.0),
    (tj.Checks, "max_displacement", -5.0),
]


@pytest.mark.parametrize(("cls", "key", "value"), BAD, ids=[f"{c.__name__}.{k}" for c, k, _ in BAD])
def test_bad_values_are_refused_on_construction(cls, key, value):
    with pytest.raises(ValueError, match=rf"^{key} = .* (is invalid|is not a number)") as info:
        cls(**{key: value})
    assert "\n" not in str(info.value)


@pytest.fixture(scope="module")
def tether():
    p = tj.TetherParams(n_segments=10)
    return p, tj.solve_equilibrium(p, 20.0)


def test_bad_old_keyword_refused_before_compiling(tether, monkeypatch):
    from tether_jax.simulation import batch, climbing, free

    def never(*a, **k):
        raise AssertionError("compiled")

    monkeypatch.setattr(free, "_chunk_solver", never)
    monkeypatch.setattr(climbing, "_chunk_solver", never)
    monkeypatch.setattr(batch, "BatchChunks", never)
    p, eq = tether
    with pytest.raises(ValueError, match="rtol = -1"):
        tj.simulate(p, eq, 3600.0, rtol=-1.0)
    with pytest.raises(ValueError, match="save_interval = 0"):
        tj.climb(p, eq, save=tj.SaveOptions(save_interval=0.0))
    with pytest.raises(ValueError, match="SaveOptions.saves_per_chunk = 5 is invalid for climb_batch"):
        climb_batch(p, [eq], [None], save=tj.SaveOptions(saves_per_chunk=5))


def test_speed_and_mass_make_the_paper_climber(tether):
    p, eq = tether
    old = {"speed": 30.0, "mass": 500.0}
    with pytest.warns(DeprecationWarning, match=r"climbers=tj\.paper_climber\(equilibrium, params, speed="):
        made = paper_climber_shim(p, eq, None, old)
    assert old == {}  # popped: not passed on to the option objects
    assert made == tj.paper_climber(eq, p, speed=30.0, mass=500.0)
    with pytest.raises(ValueError, match="speed conflicts with climbers"):
        paper_climber_shim(p, eq, made, {"speed": 30.0})


def test_options_are_immutable_and_hashable():
    opts = tj.SolveOptions(rtol=1e-7)
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.rtol = 1e-6  # type: ignore[misc]
    assert hash(opts) == hash(tj.SolveOptions(rtol=1e-7))
    assert len({tj.SaveOptions(), tj.RunOptions(), tj.Checks(), opts}) == 4


@pytest.mark.parametrize("fn", [tj.simulate, climb, climb_batch], ids=lambda f: f.__name__)
def test_entry_points_take_at_most_12_parameters(fn):
    named = [p for p in inspect.signature(fn).parameters.values() if p.kind is not p.VAR_KEYWORD]
    assert len(named) <= 12, [p.name for p in named]


# ---- our own code on the new spelling -------------------------------------------------------------

REPO = Path(tj.__file__).parent.parent
#: where our own callers live (tests/ is exempt: it keeps the old spelling to exercise the shim)
OWN_CODE = ("tether_jax", "benchmarks", "notebooks", "docs")
ENTRY_NAMES = {"simulate", "climb", "climb_batch"}
#: tj.climb's speed=/mass= of before (now tj.paper_climber(..., speed=, mass=))
CLIMB_ONLY = {"speed", "mass"}


def _called(func: ast.expr) -> str | None:
    if isinstance(func, ast.Name):
        return func.id
    return func.attr if isinstance(func, ast.Attribute) else None


def _dict_keys(node: ast.expr, dicts: dict[str, set[str]]) -> set[str]:
    """The string keys of a dict display, a ``dict(...)`` call or a name bound to one in the module,
    following ``**`` merges inside them."""
    if isinstance(node, ast.Name):
        return dicts.get(node.id, set())
    if isinstance(node, ast.Dict):
        keys = set()
        for k, v in zip(node.keys, node.values, strict=True):
            if k is None:
                keys |= _dict_keys(v, dicts)
            elif isinstance(k, ast.Constant) and isinstance(k.value, str):
                keys.add(k.value)
        return keys
    if isinstance(node, ast.Call) and _called(node.func) == "dict":
        keys = {k.arg for k in node.keywords if k.arg is not None}
        for k in node.keywords:
            if k.arg is None:
                keys |= _dict_keys(k.value, dicts)
        return keys
    return set()


def old_keyword_calls(source: str) -> list[tuple[int, str, list[str]]]:
    """(line, callee, old keywords) of each call named simulate/climb/climb_batch in ``source``
    that passes a deprecated keyword, directly or in a ``**`` dict built in the same module."""
    tree = ast.parse(source)
    dicts: dict[str, set[str]] = {}
    for node in ast.walk(tree):
        if isinstance(node, (ast.Assign, ast.AnnAssign)) and node.value is not None:
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for t in targets:
                if isinstance(t, ast.Name):
                    dicts[t.id] = dicts.get(t.id, set()) | _dict_keys(node.value, {})
    found = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and _called(node.func) in ENTRY_NAMES):
            continue
        name = _called(node.func)
        old = set(OLD_KEYWORDS) | (CLIMB_ONLY if name == "climb" else set())
        keys = set()
        for k in node.keywords:
            keys |= {k.arg} if k.arg is not None else _dict_keys(k.value, dicts)
        bad = sorted(keys & old)
        if bad:
            found.append((node.lineno, name, bad))
    return found


def test_the_old_keyword_finder_finds_them():
    src = (
        "kw = dict(progress=False, t1=1.0)\n"
        "tj.simulate(p, eq, 1.0, rtol=1e-6)\n"
        "climb(p, eq, **kw)\n"
        "tj.climb(p, eq, **{**kw, 'chunk_duration': 1.0}, speed=3.0)\n"
        "tj.simulate(p, eq, 1.0, solve=tj.SolveOptions(rtol=1e-6), speed=1)\n"
        "other(rtol=1e-6)\n"
    )
    assert old_keyword_calls(src) == [
        (2, "simulate", ["rtol"]),
        (3, "climb", ["progress"]),
        (4, "climb", ["chunk_duration", "progress", "speed"]),
    ]


def test_our_code_uses_the_option_objects():
    """No call of simulate/climb/climb_batch in the package, the benchmarks or the notebooks passes a
    deprecated keyword (they would warn on every run, and show a newcomer the old API)."""
    offenders = []
    for root in OWN_CODE:
        for path in sorted((REPO / root).rglob("*.py")):
            for line, name, bad in old_keyword_calls(path.read_text()):
                offenders.append(f"{path.relative_to(REPO)}:{line}: {name}({', '.join(bad)}=...)")
    assert not offenders, "old keywords in our own calls:\n" + "\n".join(offenders)


@pytest.mark.parametrize(
    ("n", "k", "native", "expected"),
    [
        (AUTO_ROSW_MIN_SEGMENTS, 1, None, "ros2w"),
        (AUTO_ROSW_MIN_SEGMENTS, 1, False, "ros2w"),
        (1000, 1, True, "dopri8"),  # the native kernel required: the explicit solver it steps
        (1000, 2, None, "ros2w"),  # ros2w carries K climbers (since 2026-12-25)
        (AUTO_ROSW_MIN_SEGMENTS - 1, 1, None, "dopri8"),  # the node waves are slow and physical there
    ],
)
def test_auto_picks_the_climb_engine(n, k, native, expected):
    solve = auto_solver(tj.SolveOptions(native=native), n)
    assert solve.solver == expected
    # nothing else moves: the run below the threshold is the run of before, fingerprints included
    assert dataclasses.replace(solve, solver="auto") == tj.SolveOptions(native=native)
    # a solver given is kept
    assert auto_solver(tj.SolveOptions(solver="tsit5"), n).solver == "tsit5"


def test_auto_is_dopri8_for_simulate_and_picked_by_the_climbs():
    assert resolve_options("simulate")[0].solver == "dopri8"
    with pytest.raises(ValueError, match="solver = 'ros2w' is invalid for simulate"):
        resolve_options("simulate", tj.SolveOptions(solver="ros2w"))
    for entry in ("climb", "climb_batch"):  # tj.climb and climb_batch pick with auto_solver, at their call
        assert resolve_options(entry)[0].solver == "auto"
        assert resolve_options(entry, tj.SolveOptions(solver="ros2w"))[0].solver == "ros2w"


def test_max_dt_needs_ros2w():
    with pytest.raises(ValueError, match=r"max_dt = 50\.0 is invalid for solver = 'auto'.*solver='ros2w'"):
        tj.SolveOptions(max_dt=50.0)
    assert tj.SolveOptions(solver="ros2w", max_dt=50.0).max_dt == 50.0
