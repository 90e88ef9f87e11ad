"""The house's structure (issue 19, docs/architecture.md), read from the source with ``ast``.

Imports run one way through the layers; no import cycle, counting imports inside
functions; no private name crosses a module; modules at most 600 lines and
functions at most 100 code lines; the public API imports from ``tether_jax``.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import tether_jax as tj

PKG = Path(tj.__file__).parent

#: the layers, lowest first: a module imports only from its own layer or below;
#: two rooms of one rank (sweeps, design) do not import each other
LAYERS = {
    "_base": 0,
    "physics": 1,
    "equilibrium": 2,
    "modal": 3,
    "integrate": 4,
    "native": 5,
    "simulation": 6,
    "sweeps": 7,
    "design": 7,
    "studies": 8,
    "cli": 9,
}
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 100
#: what issue 19 has still to split (each entry fails the test once it is split: then remove it)
LONG_MODULES_LEFT: set[str] = set()
LONG_FUNCTIONS_LEFT: set[str] = set()

#: the 61 public names of tether_jax before the move into subpackages (issue 19)
PUBLIC_NAMES = """
CaseList CheckpointError Climb ClimbBatch ClimbOutputs ClimbProblem Climber Coupling Earth
EnergyDriftError Equilibrium EquilibriumError EquilibriumStatus Grid Interrupted J2_EARTH
LatitudeError MaxStepsError ModalError ModalResult ModalWarning NoEquilibriumError NonFiniteError
PIGains PhysicsError ShapedSpeedProfile SimState Simulation SimulationError SpeedProfile
StateBoundError TaperEquilibrium TetherDeviation TetherParams TetherState TetherSystem Tides
accelerations climb climb_jvp climb_outputs climb_value_and_grad closure_residual equilibrium_sweep
initial_state jacobi_integral load_sweep max_latitude modal_analysis modal_table mode_periods
paper_climber potential_energy save_sweep simulate solve_equilibrium solve_taper static_residual
sweep tether_forces vector_field
""".split()


def _modules() -> dict[str, Path]:
    """Dotted name (under tether_jax, '' for the package) -> file."""
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and (
        (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING")
        or (isinstance(node.test, ast.Attribute) and node.test.attr == "TYPE_CHECKING")
    )


def _imports(name: str, path: Path):
    """(target module, imported name or None, inside a function, line) of every runtime import."""
    is_pkg = path.name == "__init__.py"
    here = name.split(".") if name else []
    base = here if is_pkg else here[:-1]
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            if _type_checking(child):
                continue  # annotations only: not an import at run time
            inner = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.ImportFrom):
                if child.level:
                    up = base[: len(base) - (child.level - 1)] if child.level > 1 else base
                    mod = ".".join(up + ([child.module] if child.module else []))
                elif child.module == "tether_jax" or (child.module or "").startswith("tether_jax."):
                    mod = child.module[len("tether_jax.") :] if "." in child.module else ""
                else:
                    mod = None
                if mod is not None:
                    for alias in child.names:
                        sub = f"{mod}.{alias.name}" if mod else alias.name
                        if sub in MODULES:
                            found.append((sub, None, inner, child.lineno))
                        else:
                            found.append((mod, alias.name, inner, child.lineno))
            elif isinstance(child, ast.Import):
                for alias in child.names:
                    if alias.name == "tether_jax" or alias.name.startswith("tether_jax."):
                        found.append((alias.name[len("tether_jax.") :], None, inner, child.lineno))
            visit(child, inner)

    visit(ast.parse(path.read_text()), False)
    return found


IMPORTS = {name: _imports(name, path) for name, path in MODULES.items()}


def _graph(function_level: bool) -> dict[str, set[str]]:
    return {
        name: {t for t, _, inner, _ in found if (function_level or not inner) and t in MODULES and t != name}
        for name, found in IMPORTS.items()
    }


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def strong(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def _room(name: str) -> str:
    return name.split(".")[0]


def test_every_module_is_in_a_room():
    rooms = {_room(n) for n in MODULES if n}
    assert rooms <= set(LAYERS), f"modules outside the layers of docs/architecture.md: {rooms - set(LAYERS)}"
    flat = [n for n in MODULES if n and "." not in n and not MODULES[n].name == "__init__.py"]
    assert not flat, f"flat modules beside the rooms: {flat}"


@pytest.mark.parametrize("function_level", [False, True], ids=["module-level", "with-function-level"])
def test_no_import_cycles(function_level):
    assert _cycles(_graph(function_level)) == []


def test_imports_follow_the_layers():
    bad = []
    for name, found in IMPORTS.items():
        if not name:
            continue  # tether_jax/__init__.py re-exports every room
        for target, _, _, line in found:
            if not target:
                bad.append(f"{name}:{line} imports the package tether_jax (import its module instead)")
                continue
            a, b = _room(name), _room(target)
            if a == b:
                if target == a and MODULES[target].name == "__init__.py" and name != a:
                    bad.append(f"{name}:{line} imports its own package's __init__")
                continue
            if LAYERS[b] > LAYERS[a] or (LAYERS[b] == LAYERS[a]):
                bad.append(f"{name}:{line} ({a}, layer {LAYERS[a]}) imports {target} ({b}, layer {LAYERS[b]})")
    assert bad == []


def test_no_private_name_crosses_a_module():
    bad = [
        f"{name}:{line} takes {imported} from {target}"
        for name, found in IMPORTS.items()
        for target, imported, _, line in found
        if imported and imported.startswith("_") and not imported.startswith("__")
    ]
    assert bad == []


def test_module_length():
    long = {n or "__init__": len(p.read_text().splitlines()) for n, p in MODULES.items()}
    assert {n for n, k in long.items() if k > MAX_MODULE_LINES} == LONG_MODULES_LEFT


def _code_lines(fn: ast.FunctionDef | ast.AsyncFunctionDef, source: list[str]) -> int:
    """Lines of a function that hold code: not blank, not only a comment, not its docstring."""
    skip = set()
    body = fn.body
    if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant):
        if isinstance(body[0].value.value, str):
            skip = set(range(body[0].lineno, body[0].end_lineno + 1))
    first = min([fn.lineno] + [d.lineno for d in fn.decorator_list])
    count = 0
    for i in range(first, fn.end_lineno + 1):
        text = source[i - 1].strip()
        if i not in skip and text and not text.startswith("#"):
            count += 1
    return count


def test_function_length():
    long = {}
    for name, path in MODULES.items():
        source = path.read_text().splitlines()
        for node in ast.walk(ast.parse("\n".join(source))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = _code_lines(node, source)
                if n > MAX_FUNCTION_LINES:
                    long[f"{name}.{node.name}"] = n
    assert set(long) == LONG_FUNCTIONS_LEFT, long


def test_code_lines_counts_code_only():
    src = 'def f(x):\n    """Doc\n\n    more."""\n    # why\n\n    y = x\n    return y\n'
    (fn,) = ast.parse(src).body
    assert _code_lines(fn, src.splitlines()) == 3


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_public_names_import_from_tether_jax():
    assert sorted(PUBLIC_NAMES) == sorted(set(PUBLIC_NAMES)) and len(PUBLIC_NAMES) == 61
    assert set(PUBLIC_NAMES) <= set(tj.__all__)
    for name in PUBLIC_NAMES:
        assert getattr(tj, name) is not None, name
    ns: dict = {}
    exec(f"from tether_jax import {', '.join(PUBLIC_NAMES)}", ns)  # the spelling users write
    assert tj.design.design_taper is importlib.import_module("tether_jax.design").design_taper


def test_type_checking_block_lists_every_public_name():
    tree = ast.parse((PKG / "__init__.py").read_text())
    names = set()
    for node in tree.body:
        if _type_checking(node):
            for imp in ast.walk(node):
                if isinstance(imp, ast.ImportFrom):
                    names |= {a.asname or a.name for a in imp.names}
    assert set(tj.__all__) <= names


def _picture_rooms() -> dict[str, str]:
    """docs/architecture.md's picture of the layers: room -> its text (the lines from its
    ``N  room/`` line to the next room's)."""
    import re

    text = (PKG.parent / "docs" / "architecture.md").read_text()
    picture = text.split("```\n", 2)[1]
    rooms: dict[str, str] = {}
    current: list[str] = []
    for line in picture.splitlines():
        heads = re.findall(r"(?:^\s*\d+\s+|\|\s+)(\w+)/", line)
        if heads:
            current = heads
        for room in current:
            rooms[room] = rooms.get(room, "") + line + "\n"
    return rooms


def test_architecture_picture_names_every_module():
    """Every module of every subpackage is named in its room of docs/architecture.md's picture."""
    import re

    rooms = _picture_rooms()
    assert set(rooms) == set(LAYERS), sorted(set(rooms) ^ set(LAYERS))
    missing = []
    for path in sorted(PKG.glob("*/*.py")):
        if path.stem in ("__init__", "__main__"):
            continue
        if not re.search(rf"\b{path.stem}\b", rooms[path.parent.name]):
            missing.append(f"{path.parent.name}/{path.stem}")
    assert not missing, f"not in docs/architecture.md's picture: {missing}"
