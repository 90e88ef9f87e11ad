"""No state leaks between calls (issue 22): a first use under a JAX transform must not poison later calls.

The public names load lazily (PEP 562), so a class, its field defaults and a
module's constants are built wherever a name is first touched; a shared
default built inside a trace keeps tracers for the life of the process. Each
case here is a fresh process (tests/leak_worker.py) whose first use of every
public family happens inside one transform (``jax.jit``, ``jax.vmap``,
``jax.grad``, ``eqx.filter_jit``), each family in its own transformed call:

- parameters: ``TetherParams`` (the default Earth, and with ``Earth(j2)``,
  ``Tides``, damping), its properties;
- equilibrium: ``solve_equilibrium``, ``closure_residual``;
- maximum latitude: ``max_latitude``;
- modal analysis: ``mode_periods`` (``modal_analysis`` is host-level NumPy:
  its module is imported inside the trace);
- simulate: ``tj.simulate`` is a host-level orchestration (chunked solves,
  ``float`` of the parameters) and cannot be traced: its module is imported
  inside the trace, and its inputs and traceable pieces are traced
  (``TetherParams``, the equilibrium, ``initial_state``, ``vector_field``,
  ``jacobi_integral``);
- climb: ``tj.climb`` likewise: its modules load inside the trace, and the
  climber's inputs are built there (``SpeedProfile``, ``ShapedSpeedProfile``,
  ``Climber`` with the default and explicit ``PIGains``, ``Coupling``,
  ``ClimbProblem`` with its default coupling), with the profile and the drive
  force evaluated, and the traced start state of the differentiable climb
  (the whole traced climb, ``climb_outputs``, would add ~10 s of compilation
  per transform; its module is imported inside the trace);
- sweep: ``tj.sweep`` likewise: its modules load inside the trace, ``Grid``
  and ``CaseList`` are built, and the sweep's per-case function (the
  equilibrium) is traced.

Then every family runs eagerly in the same process (``solve_equilibrium``,
``max_latitude``, ``modal_analysis``, ``mode_periods``, ``tj.simulate`` 60 s
(issue 22's failing call), ``tj.climb`` of a 460 km climb, ``tj.sweep``), and
no tracer may remain in any tether_jax module's globals or class field
defaults (the criterion: a tracer outliving its trace is a leak, whatever its
value). The four processes run two at a time. On the code before the fix the
``jit`` case fails: ``TetherParams.earth`` (default) holds a tracer.
"""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

WORKER = Path(__file__).with_name("leak_worker.py")
TRANSFORMS = ("jit", "vmap", "grad", "filter_jit")
FAMILIES = ("params", "equilibrium", "max_latitude", "modal", "simulate", "climb", "sweep")


def _run(transform: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    return subprocess.run(
        [sys.executable, str(WORKER), transform], capture_output=True, text=True, env=env, timeout=600
    )


@pytest.fixture(scope="module")
def runs() -> dict[str, subprocess.CompletedProcess]:
    """The four fresh processes, two at a time."""
    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(TRANSFORMS, pool.map(_run, TRANSFORMS), strict=True))


@pytest.mark.parametrize("transform", TRANSFORMS)
def test_first_use_under_a_transform_leaves_no_tracer(runs, transform):
    proc = runs[transform]
    tail = (proc.stdout + proc.stderr)[-3000:]
    assert proc.returncode == 0, tail
    for family in FAMILIES:
        assert f"{transform} first use of {family}: ok" in proc.stdout, tail
    assert proc.stdout.rstrip().endswith("LEAK-FREE"), tail
