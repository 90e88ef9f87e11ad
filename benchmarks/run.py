"""Run every benchmark and write benchmarks/RESULTS.md.

Usage: ``python benchmarks/run.py [name ...]`` (names: the ``bench_<name>.py``
files here). Each benchmark module has ``main() -> str`` returning a markdown
section (and printing as it goes); its section is kept in
``benchmarks/results/<name>.md``, and RESULTS.md is those sections joined, so a
benchmark rerun alone updates its own section only.
"""

from __future__ import annotations

import importlib.util
import os
import pathlib
import platform
import sys

HERE = pathlib.Path(__file__).resolve().parent


def machine() -> str:
    import jax

    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"jax {jax.__version__} on {jax.default_backend()}; 1-min load average {os.getloadavg()[0]:.1f} "
        "when the section was written (other work on the machine slows wall times)"
    )


def main(names: list[str]) -> None:
    (HERE / "results").mkdir(exist_ok=True)
    available = sorted(p.stem[len("bench_") :] for p in HERE.glob("bench_*.py"))
    for name in names or available:
        if name not in available:
            sys.exit(f"unknown benchmark {name!r}; available: {', '.join(available)}")
        spec = importlib.util.spec_from_file_location(f"bench_{name}", HERE / f"bench_{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        print(f"=== {name}", flush=True)
        section = mod.main()
        (HERE / "results" / f"{name}.md").write_text(f"{section.rstrip()}\n\nMachine: {machine()}\n")
    parts = [
        "# Benchmark results\n",
        "Written by `python benchmarks/run.py`; each section names its machine.\n",
    ]
    for p in sorted((HERE / "results").glob("*.md")):
        parts.append(p.read_text())
    (HERE / "RESULTS.md").write_text("\n".join(parts))
    print(f"wrote {HERE / 'RESULTS.md'}")


if __name__ == "__main__":
    sys.path.insert(0, str(HERE.parent))
    main(sys.argv[1:])
