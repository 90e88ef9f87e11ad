"""Move tether_jax's flat modules into subpackages by concern and rewrite every import (issue 19).

Run from the repository root: ``python3 tools/relayout.py``. It is a pure move:

* ``git mv`` of each flat module ``tether_jax/<old>.py`` that exists into its room
  (:data:`MOVES`), and of ``tether_jax/_native/`` into ``tether_jax/native/``;
* a generated ``__init__.py`` per subpackage that re-exports the public names of
  its modules on first use (PEP 562, so that importing one submodule stays cheap);
* every import rewritten: relative imports inside the package (resolved where the
  file was, written again from where it is), ``tether_jax.<old>`` paths anywhere in
  tether_jax/, tests/, benchmarks/, notebooks/, docs/ and README.md (strings,
  docstrings, ``mock.patch`` targets, ``python -m``), ``from tether_jax import <old>``,
  ``tj.<old>`` attribute paths, ``importlib.import_module(".<old>", __package__)``,
  the lazy table of ``tether_jax/__init__.py`` and the package data of pyproject.toml.

Nothing else is edited. It is re-runnable: on a tree already moved it changes
nothing, and it moves and rewrites whatever flat modules a newer main has (a test
file added since imports ``tether_jax.<old>``: it is rewritten too). Checkpoint
format strings (``"tether_jax.climb_batch/1"``) are left alone.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "tether_jax"

#: flat module -> its place (dotted, under tether_jax); a package name means its __init__
MOVES = {
    # base layer: validation, caches, output folders (imports nothing of tether_jax)
    "_validate": "_base.validate",
    "_cache": "_base.cache",
    "_outputs": "_base.outputs",
    # physics: constants, parameters and the pure functions of MODEL.md
    "constants": "physics.constants",
    "params": "physics.params",
    "forces": "physics.forces",
    "ephemeris": "physics.ephemeris",
    "tides": "physics.tides",
    "dynamics": "physics.dynamics",
    "elevator": "physics.elevator",
    "control": "physics.control",
    "climb_dynamics": "physics.climber",
    # equilibrium: uniform stress, any taper, feasibility
    "equilibrium": "equilibrium.uniform",
    "taper": "equilibrium.taper",
    # modal analysis
    "modal": "modal.analysis",
    # integrate: solvers, chunks, checkpoints, diagnosis, state packing, batches
    "integrate": "integrate.methods",
    "solvers": "integrate.solvers",
    "chunks": "integrate.chunks",
    "checkpoints": "integrate.checkpoints",
    "diagnosis": "integrate.diagnosis",
    "state": "integrate.state",
    "sim_setup": "integrate.setup",
    "batching": "integrate.batching",
    # native: the C++ accelerator
    "native": "native.kernel",
    # simulation: free tether, climb, results, batches
    "simulation": "simulation.free",
    "climbing": "simulation.climbing",
    "climb_result": "simulation.climb_result",
    "climb_limits": "simulation.climb_limits",
    "climb_batch": "simulation.batch",
    "climb_batch_chunks": "simulation.batch_chunks",
    "climb_batch_result": "simulation.batch_result",
    "climb_objective": "simulation.objective",
    "climb_traced": "simulation.traced",
    # sweeps
    "sweeps": "sweeps",
    "sweep_cases": "sweeps.cases",
    "sweep_climbs": "sweeps.climbs",
    "sweep_dataset": "sweeps.dataset",
    "sweep_modal": "sweeps.modes",
    "sweep_runs": "sweeps.runs",
    # design (tj.design is the public module: its __init__)
    "design": "design",
    "_design": "design.optimize",
    "design_climb": "design.climb",
    "period_design": "design.period",
    "taper_design": "design.taper",
    # studies: everything that draws or writes a report
    "reproduce": "studies.reproduction",
    "study_j2": "studies.j2",
    "study_tides": "studies.tides",
    "climb_studies": "studies.climb_studies",
    "climb_report": "studies.climb_report",
    "modal_report": "studies.modal_report",
    "plots": "studies.plots",
    "climb_plots": "studies.climb_plots",
    "design_plots": "studies.design_plots",
    "modal_plots": "studies.modal_plots",
    "sweep_plots": "studies.sweep_plots",
    # the command line
    "cli": "cli.commands",
    "cli_climb": "cli.climb",
    "cli_design": "cli.design",
    "cli_sweep": "cli.sweep",
}

#: subpackage -> the first line of its generated __init__'s docstring
ROOMS = {
    "_base": "The base layer: input validation, the compilation cache, output folders and JSON.",
    "physics": "The physics of MODEL.md: constants, parameters, forces, the vector fields, climbers.",
    "equilibrium": "The static equilibrium: uniform stress, any taper, the maximum latitude, feasibility.",
    "modal": "The modal analysis: the Jacobian, its eigen-solution, mode kinds, periods.",
    "integrate": "Integration: the solvers, chunked runs, checkpoints, diagnosis, state packing, batches.",
    "native": "The native (C++) kernel that steps the same methods, and its contract.",
    "simulation": "The simulations: the free tether, the climb, their results, batches of climbs.",
    "studies": "Everything that draws or writes a report: reproduce, the J2 and tides studies, figures.",
    "cli": "The command line (``tether-jax``, ``python -m tether_jax.cli``); no physics here.",
}
#: the exports of a generated __init__ that the modules' own lists do not give
EXPLICIT_EXPORTS = {"cli": {"main": "commands", "build_parser": "commands"}}

TEXT_DIRS = ("tether_jax", "tests", "benchmarks", "notebooks", "docs", "tools")
TEXT_FILES = ("README.md",)
TEXT_SUFFIXES = {".py", ".md", ".txt", ".rst", ".ipynb"}
#: never rewritten as text: ``python -m tether_jax.cli`` and ``from tether_jax.cli import main`` stay
TEXT_KEEP = {"cli"}

SELF = Path(__file__).resolve()


def git(*args):
    subprocess.run(["git", *args], cwd=ROOT, check=True)


def module_path(dotted: str) -> Path:
    """tether_jax/<a>/<b>.py for "a.b", or <a>/__init__.py when "a" is a package."""
    parts = dotted.split(".")
    if dotted in packages():
        return PKG.joinpath(*parts, "__init__.py")
    return PKG.joinpath(*parts[:-1], parts[-1] + ".py")


def packages() -> set[str]:
    return {new.split(".")[0] for new in MOVES.values() if "." in new} | {
        new for new in MOVES.values() if "." not in new
    }


# ---------------------------------------------------------------- moving
def move_files() -> dict[Path, str]:
    """git mv every flat module that exists; {new path: its old dotted name (relative to tether_jax)}."""
    moved = {}
    for old, new in MOVES.items():
        src = PKG / f"{old}.py"
        if not src.exists():
            continue
        dst = module_path(new)
        dst.parent.mkdir(parents=True, exist_ok=True)
        git("mv", str(src.relative_to(ROOT)), str(dst.relative_to(ROOT)))
        moved[dst] = old
    native_src = PKG / "_native"
    if native_src.is_dir():
        (PKG / "native").mkdir(exist_ok=True)
        git("mv", str(native_src.relative_to(ROOT)), str((PKG / "native" / "_native").relative_to(ROOT)))
    return moved


def public_names(path: Path) -> list[str]:
    """A module's ``__all__``, else its public top-level classes and functions."""
    tree = ast.parse(path.read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
        ):
            return list(ast.literal_eval(node.value))
    return [
        n.name
        for n in tree.body
        if isinstance(n, ast.FunctionDef | ast.ClassDef) and not n.name.startswith("_")
    ]


INIT_TEMPLATE = '''"""{doc}

Generated by tools/relayout.py: each public name is imported from its module on
first use (PEP 562), so that importing one submodule loads only what it needs.
"""

{lazy_import}

#: public name -> the submodule that defines it
_EXPORTS = {{
{rows}}}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
'''


def write_inits() -> None:
    for room, doc in ROOMS.items():
        folder = PKG / room
        if not folder.is_dir():
            continue
        exports = dict(EXPLICIT_EXPORTS.get(room, {}))
        if room not in EXPLICIT_EXPORTS:
            stems = {p.stem for p in folder.glob("*.py")}
            for path in sorted(folder.glob("*.py")):
                if path.name.startswith("_"):
                    continue
                for name in public_names(path):
                    if name in stems:
                        continue  # a name equal to a module would be shadowed by that module
                    exports.setdefault(name, path.stem)
        rows = "".join(f'    "{k}": "{v}",\n' for k, v in sorted(exports.items()))
        init = folder / "__init__.py"
        lazy = "from .lazy import lazy_exports" if room == "_base" else "from .._base.lazy import lazy_exports"
        text = INIT_TEMPLATE.format(doc=doc, rows=rows, lazy_import=lazy)
        if not init.exists() or init.read_text() != text:
            init.write_text(text)
            git("add", str(init.relative_to(ROOT)))
    main = PKG / "cli" / "__main__.py"
    if (PKG / "cli").is_dir() and not main.exists():
        main.write_text(
            '"""``python -m tether_jax.cli``: the command line."""\n\n'
            "import sys\n\nfrom .commands import main\n\nsys.exit(main())\n"
        )
        git("add", str(main.relative_to(ROOT)))


# ---------------------------------------------------------------- rewriting text
def current_modules() -> set[str]:
    """Dotted names (under tether_jax, '' for the package) of every module and package now there."""
    out = set()
    for p in PKG.rglob("*.py"):
        rel = p.relative_to(PKG).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        out.add(".".join(parts))
    return out


def _subs(new: str, mods: set[str]) -> list[str]:
    """The names directly under ``new`` (a package): what an already rewritten path continues with."""
    return sorted({m[len(new) + 1 :].split(".")[0] for m in mods if m.startswith(new + ".")})


def text_patterns(mods: set[str]):
    """(regex, replacement) pairs for dotted ``tether_jax.<old>`` paths and ``tj.<old>`` attributes."""
    pats = []
    for old, new in sorted(MOVES.items(), key=lambda kv: -len(kv[0])):
        if old == new or old in TEXT_KEEP:
            continue
        subs = _subs(old, mods)  # old is also a package now (equilibrium, modal, native, ...)
        guard = ""
        if subs:
            alt = "|".join(map(re.escape, subs))
            guard = rf"(?!\.(?:{alt})\b)(?!\s+import\s+\(?\s*(?:{alt})\b)"
        # not followed by a name character, '/' (checkpoint formats "tether_jax.climb/1") or guard
        pats.append((re.compile(rf"\btether_jax\.{re.escape(old)}(?![\w/]){guard}"), f"tether_jax.{new}"))
        pats.append((re.compile(rf"\btether_jax/{re.escape(old)}\.py\b"), f"tether_jax/{module_path(new).relative_to(PKG).as_posix()}"))
        pats.append((re.compile(rf"(?<![\w.])tj\.{re.escape(old)}\b(?![\w/]){guard}"), f"tj.{new}"))
    return pats


_IMPORT_MODULE = re.compile(r"import_module\(\s*\"\.(\w+)\"\s*,\s*__package__\s*\)")
_PACKAGE_NAME = re.compile(r"f\"\{__package__\}\.(\w+)\"")
_EXPORT_ROW = re.compile(r"^(\s*\"\w+\": )\"(\w+)\",$", re.M)


def rewrite_text(text: str, path: Path, pats) -> str:
    for rx, repl in pats:
        text = rx.sub(repl, text)
    text = _IMPORT_MODULE.sub(
        lambda m: f'import_module("tether_jax.{MOVES[m[1]]}")' if m[1] in MOVES else m[0], text
    )
    text = _PACKAGE_NAME.sub(lambda m: f'"tether_jax.{MOVES[m[1]]}"' if m[1] in MOVES else m[0], text)
    if path == PKG / "__init__.py":
        text = _EXPORT_ROW.sub(lambda m: f'{m[1]}"{MOVES.get(m[2], m[2])}",', text)
    return text


# ---------------------------------------------------------------- rewriting imports
def _dotted(path: Path) -> tuple[str, bool]:
    """(dotted name under tether_jax, whether a package) of a file inside tether_jax/."""
    rel = path.relative_to(PKG).with_suffix("")
    if rel.name == "__init__":
        return ".".join(rel.parts[:-1]), True
    return ".".join(rel.parts), False


def _absolute(node: ast.ImportFrom, where: str, is_pkg: bool) -> str | None:
    """The imported module's dotted name under tether_jax ('' for tether_jax), None if outside."""
    if node.level == 0:
        mod = node.module or ""
        if mod == "tether_jax":
            return ""
        return mod[len("tether_jax.") :] if mod.startswith("tether_jax.") else None
    base = where.split(".") if where else []
    if not is_pkg:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
    return ".".join(base + ([node.module] if node.module else []))


def _relative(target: str, where: str, is_pkg: bool) -> str:
    """``target`` (under tether_jax) as a relative module path written in module ``where``."""
    here = where.split(".") if where else []
    if not is_pkg:
        here = here[:-1]
    tgt = target.split(".") if target else []
    common = 0
    while common < len(here) and common < len(tgt) and here[common] == tgt[common]:
        common += 1
    dots = "." * (len(here) - common + 1)
    return dots + ".".join(tgt[common:])


def _mapped(mod: str) -> str:
    return MOVES.get(mod, mod)


def rewrite_imports(text: str, path: Path, old_where: str | None, mods: set[str]) -> str:
    """Rewrite the ``from ... import`` statements of one file (see the module docstring)."""
    inside = path.is_relative_to(PKG)
    if inside:
        now, is_pkg = _dotted(path)
        # relative imports mean what they meant where the file was written
        was, was_pkg = (old_where, False) if old_where is not None else (now, is_pkg)
    try:
        tree = ast.parse(text)
    except SyntaxError:
        return text
    lines = text.splitlines(keepends=True)
    edits = []  # (first line, last line, replacement)
    for node in ast.walk(tree):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level and not inside:
            continue
        mod = _absolute(node, was, was_pkg) if inside else _absolute(node, "", True)
        if mod is None or (not inside and mod in TEXT_KEEP):
            continue
        groups: dict[str, list[str]] = {}
        has_modules = False
        for a in node.names:
            full = f"{mod}.{a.name}" if mod else a.name
            if a.name != "*" and (full in MOVES or full in mods):
                has_modules = True
                target = _mapped(full)
                parent, _, leaf = target.rpartition(".")
                alias = a.asname or a.name
                groups.setdefault(parent, []).append(leaf if alias == leaf else f"{leaf} as {alias}")
            else:
                target = _mapped(mod)
                groups.setdefault(target, []).append(a.name if not a.asname else f"{a.name} as {a.asname}")

        def spell(target):
            if inside:
                return _relative(target, now, is_pkg)
            return "tether_jax" + (f".{target}" if target else "")

        old_spell = ("." * node.level + (node.module or "")) if node.level else node.module
        if not has_modules:  # one source module: respell it, keep the statement's layout
            (target,) = groups
            new_spell = spell(target)
            if new_spell != old_spell:
                first = lines[node.lineno - 1]
                col = node.col_offset
                head = re.compile(rf"from\s+{re.escape(old_spell)}\s+import")
                new_first = first[:col] + head.sub(f"from {new_spell} import", first[col:], count=1)
                edits.append((node.lineno - 1, node.lineno - 1, new_first))
            continue
        indent = " " * node.col_offset
        end_line = lines[node.end_lineno - 1]
        tail = end_line[node.end_col_offset :]
        body = f"\n{indent}".join(f"from {spell(t)} import {', '.join(n)}" for t, n in groups.items())
        if indent + body + tail == "".join(lines[node.lineno - 1 : node.end_lineno]):
            continue
        edits.append((node.lineno - 1, node.end_lineno - 1, indent + body + tail))
    for first, last, new in sorted(edits, reverse=True):
        lines[first : last + 1] = [new]
    return "".join(lines)


def text_files():
    for d in TEXT_DIRS:
        for p in sorted((ROOT / d).rglob("*")):
            if p.is_file() and p.suffix in TEXT_SUFFIXES and p.resolve() != SELF and "/." not in str(p):
                yield p
    for f in TEXT_FILES:
        if (ROOT / f).exists():
            yield ROOT / f


def rewrite_pyproject() -> None:
    path = ROOT / "pyproject.toml"
    text = path.read_text()
    new = re.sub(r'^tether_jax = \["_native/\*\.cc"\]$', '"tether_jax.native" = ["_native/*.cc"]', text, flags=re.M)
    new = new.replace("(tether_jax/native.py)", "(tether_jax/native/kernel.py)")
    if new != text:
        path.write_text(new)


def main() -> int:
    moved = move_files()
    write_inits()
    mods = current_modules()
    pats = text_patterns(mods)
    for p in text_files():
        text = p.read_text()
        new = rewrite_text(text, p, pats)
        if p.suffix == ".py":
            new = rewrite_imports(new, p, moved.get(p), mods)
        if new != text:
            p.write_text(new)
    rewrite_pyproject()
    # the rewritten imports sorted as ruff's isort wants them (only rule I, only the changed files)
    changed = subprocess.run(
        ["git", "diff", "--name-only", "--diff-filter=AMR", "HEAD", "--", "*.py"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()
    if changed:
        subprocess.run(
            [sys.executable, "-m", "ruff", "check", "--quiet", "--select", "I", "--fix", *changed],
            cwd=ROOT, check=False,
        )
    print(f"moved {len(moved)} modules", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
