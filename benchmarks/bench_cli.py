"""Benchmark of the command line's start-up: a first and a repeated call of each subcommand.

Each command runs twice in a fresh process with an empty cache folder
(``TETHER_JAX_CACHE``): the first call imports, compiles (and builds the native
kernel) and runs; the repeated one finds the compiled programs in JAX's
persistent compilation cache. Then once more with ``--no-compile-cache``, as
the command line was before. Wall and CPU time (user + system) of the child
process; on this shared 2-core machine the CPU time is the steadier number.

Run: ``PYTHONPATH=$PWD python3 benchmarks/run.py cli``.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time

COMMANDS = {
    "equilibrium": ["equilibrium", "--latitude", "30"],
    "max-latitude": ["max-latitude"],
    "modal": ["modal", "--latitude", "30", "--modes", "7"],
    "simulate": [
        "simulate",
        "--latitude",
        "30",
        "--hours",
        "1",
        "--segments",
        "100",
        "--counterweight-offset",
        "100",
    ],
    "climb": [
        "climb",
        "--latitude",
        "30",
        "--segments",
        "100",
        "--distance-km",
        "2000",
        "--residual-hours",
        "2",
    ],
}


def _run(args, env, out):
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    extra = ["--out", out, "--overwrite"] if args[0] in ("simulate", "climb") else []
    done = subprocess.run(
        [sys.executable, "-m", "tether_jax.cli", *args, *extra, "--json"],
        env=env,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"{args}: {done.stderr.strip()[-300:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> str:
    rows = []
    for name, args in COMMANDS.items():
        with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as work:
            env = {**os.environ, "TETHER_JAX_CACHE": cache}
            out = os.path.join(work, "out")
            first = _run(args, env, out)
            again = _run(args, env, out)
            plain = _run([*args, "--no-compile-cache"], env, out)
        rows.append(
            f"| {name} | {first[0]:.1f} ({first[1]:.1f}) | {again[0]:.1f} ({again[1]:.1f}) | "
            f"{plain[0]:.1f} ({plain[1]:.1f}) |"
        )
        print(rows[-1], flush=True)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import tether_jax"], check=True)
    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import jax"], check=True)
    t_jax = time.perf_counter() - t0
    return "\n".join(
        [
            "## Command-line start-up (`benchmarks/bench_cli.py`)",
            "",
            "Seconds of wall time (CPU time in brackets), each in a fresh process. First: empty caches (imports, "
            "compilation, the native kernel's build); repeated: the programs come from JAX's persistent "
            "compilation cache; without cache: `--no-compile-cache`, as before the cache (native kernel built). "
            "n = 1000 for equilibrium, max-latitude and modal; n = 100 and short spans for simulate and climb.",
            "",
            "| command | first | repeated | without cache |",
            "|---|---|---|---|",
            *rows,
            "",
            f"`python -c 'import tether_jax'`: {t_import:.2f} s (the public names load on first use); "
            f"`import jax` alone: {t_jax:.2f} s.",
            "",
        ]
    )
