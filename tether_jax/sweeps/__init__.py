"""Sweeps over latitude, climb speed and any parameter, as labelled results (issue 11): the public API.

``tj.sweep(what, cases, params, **options)`` with ``what`` one of
:data:`SWEEPS` runs every case as one vmapped, jit-compiled computation per
device (the batch sharded over every device and process) and returns an
``xarray.Dataset``; :func:`save_sweep` / :func:`load_sweep` write and read it
as NetCDF-4. See ``docs/sweep.md``.

Example (the paper's two climb studies, one call each)::

    import tether_jax as tj
    lat = tj.sweep("climb", {"latitude_deg": [0, 10, 20, 30]})           # 50 m/s
    spd = tj.sweep("climb", {"speed": [50, 80, 100]}, latitude_deg=30.0)
    tj.save_sweep(lat, "latitudes.nc")

``tj.sweeps.check_writable(path)`` raises at once if ``save_sweep`` could not
write ``path`` (h5py missing, folder unwritable): call it before a long sweep,
as ``tether-jax sweep`` does.

The sharding and the multi-process batch: :mod:`tether_jax.integrate.batching`.
"""

from __future__ import annotations

from .cases import PARAMETERS, CaseList, Grid, as_cases
from .climbs import sweep_climbs
from .dataset import check_writable, load_sweep, save_sweep
from .modes import sweep_modes
from .runs import sweep_equilibria

__all__ = [
    "PARAMETERS",
    "SWEEPS",
    "CaseList",
    "Grid",
    "as_cases",
    "check_writable",
    "load_sweep",
    "save_sweep",
    "sweep",
    "sweep_climbs",
    "sweep_equilibria",
    "sweep_modes",
]

#: The kinds of sweep, by name.
SWEEPS = {"equilibrium": sweep_equilibria, "modal": sweep_modes, "climb": sweep_climbs}


def sweep(what: str, cases, params=None, **options):
    """The ``what`` sweep ("equilibrium", "modal" or "climb") of ``cases``, as an ``xarray.Dataset``.

    Args:
        what: "equilibrium" (:func:`sweep_equilibria`), "modal"
            (:func:`sweep_modes`) or "climb" (:func:`sweep_climbs`).
        cases: a :class:`Grid`, a :class:`CaseList`, a mapping of parameter
            lists (a grid, e.g. ``{"latitude_deg": [0, 10], "speed": [50, 80]}``)
            or a list of case mappings; the names are :data:`PARAMETERS`.
        params: the base :class:`tether_jax.TetherParams` (default: the paper's).
        options: the chosen sweep's keyword options (``latitude_deg``,
            ``n_modes``, ``t1``, ``devices``, ...).
    """
    if what not in SWEEPS:
        raise ValueError(f"what = {what!r} is invalid: valid choices are {', '.join(SWEEPS)}")
    return SWEEPS[what](cases, params, **options)
