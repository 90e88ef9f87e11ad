"""Sweeps over latitude, climb speed and any parameter, as labelled results (issue 11): the public API.

``run_sweep(what, cases, params, **options)`` with ``what`` one of
:data:`SWEEPS` runs every case as one vmapped, jit-compiled computation per
device (the batch sharded over every device and process) and returns an
``xarray.Dataset``; :func:`save_sweep` / :func:`load_sweep` write and read it
as NetCDF-4. See ``docs/sweeps.md``.

Example (the paper's two climb studies)::

    from tether_jax.sweeps import Grid, sweep_climbs
    lat = sweep_climbs(Grid(latitude_deg=[0, 10, 20, 30]))           # 50 m/s
    spd = sweep_climbs(Grid(speed=[50, 80, 100]), latitude_deg=30.0)
"""

from __future__ import annotations

from .sweep_cases import PARAMETERS, CaseList, Grid, as_cases
from .sweep_climbs import sweep_climbs
from .sweep_dataset import load_sweep, save_sweep
from .sweep_runs import sweep_equilibria, sweep_modes

__all__ = [
    "PARAMETERS",
    "SWEEPS",
    "CaseList",
    "Grid",
    "as_cases",
    "load_sweep",
    "run_sweep",
    "save_sweep",
    "sweep_climbs",
    "sweep_equilibria",
    "sweep_modes",
]

#: The kinds of sweep, by name.
SWEEPS = {"equilibrium": sweep_equilibria, "modal": sweep_modes, "climb": sweep_climbs}


def run_sweep(what: str, cases, params=None, **options):
    """The ``what`` sweep ("equilibrium", "modal" or "climb") of ``cases``; see each sweep's options."""
    if what not in SWEEPS:
        raise ValueError(f"what = {what!r} is invalid: valid choices are {', '.join(SWEEPS)}")
    return SWEEPS[what](cases, params, **options)
