"""Sweeps of equilibria, modal analyses and climbs over grids of cases, as labelled datasets (issue 11).

* :func:`sweep_equilibria`: every case's equilibrium in one compiled, vmapped
  computation, the batch sharded over every device and process
  (:func:`tether_jax.integrate.batching.run_batched`).
* :func:`tether_jax.sweeps.modes.sweep_modes`: the same equilibria, then each
  case's Jacobian and its host eigen-solve.
* :func:`sweep_climbs`: the equilibria as above, then every feasible case's
  climb in :func:`tether_jax.simulation.batch.climb_batch` (one compiled
  computation per chunk for the whole batch).

Cases that cannot exist (no equilibrium: beyond the maximum latitude for its
stress, a tether too short for GEO, ...) are marked per case (``feasible``,
``status`` and ``reason``), their numbers are NaN (never computed from a
non-equilibrium), and they neither stop nor change the other cases: every
case of the batch is computed on its own (vmap), and an infeasible climb is
left out of the climb batch. Each sweep returns an ``xarray.Dataset``
(:mod:`tether_jax.sweeps.dataset`).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from .._base.validate import check_range
from ..equilibrium.chain import RESIDUAL_TOL, EquilibriumStatus
from ..equilibrium.feasibility import infeasibility_error
from ..equilibrium.uniform import solve_equilibrium
from ..integrate.batching import run_batched
from ..physics.params import TetherParams
from .cases import DEFAULT_MAX_CASES, DEFAULT_MAX_MEMORY_BYTES, as_cases, check_size, check_uses, split
from .dataset import Labelled, params_json

__all__ = ["equilibrium_sweep", "sweep_equilibria"]

_STATUS_NAMES = tuple(EquilibriumStatus._name_to_item)
COMPONENTS = ("x", "y", "z")


# ---------------------------------------------------------------- cases -> batch
def _case_params(base: TetherParams, cases: list[dict]) -> list[TetherParams]:
    """One validated TetherParams per case (the base with the case's tether fields)."""
    out = []
    for i, case in enumerate(cases):
        fields = split(case)["tether"]
        try:
            out.append(dataclasses.replace(base, **fields) if fields else base)
        except ValueError as err:
            raise ValueError(f"sweep case {i} ({format_case(case)}): {err}") from None
    return out


def format_case(case: dict) -> str:
    return ", ".join(f"{k} = {v:g}" for k, v in case.items())


def stack_cases(trees):
    return jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(v) for v in x]), *trees)


def _latitudes(cases: list[dict], latitude_deg: float) -> np.ndarray:
    return np.array([float(c.get("latitude_deg", latitude_deg)) for c in cases])


def equilibrium_bytes(n_segments: int) -> float:
    """Bytes one case's equilibrium takes in a sweep (an estimate): its arrays (positions, areas,
    masses, stiffnesses, rest lengths: about 7 (n + 1) floats) twice (the batch and the
    dataset), and the case's Python objects (its row and TetherParams)."""
    return 8.0 * 2 * (7 * (n_segments + 1) + 16) + 4096


def prepare_cases(what, cases, params, latitude_deg, limits):
    """(spec, base params, rows, per-case params, latitudes), every input checked; ``limits`` =
    (max_cases, max_memory_bytes, extra bytes per case beyond its equilibrium, a function of
    the base params), checked before any case is built."""
    spec = as_cases(cases)
    check_uses(what, spec)
    base = TetherParams() if params is None else params
    if not isinstance(base, TetherParams):
        raise ValueError(f"params must be a TetherParams, got {type(base).__name__}")
    check_range("latitude_deg", latitude_deg, -90.0, 90.0, "deg")
    max_cases, max_memory_bytes, extra = limits
    per_case = equilibrium_bytes(base.n_segments) + (extra(base) if extra is not None else 0.0)
    check_size(what, spec, per_case, max_cases, max_memory_bytes)
    rows = spec.cases()
    return spec, base, rows, _case_params(base, rows), _latitudes(rows, latitude_deg)


def residual_tolerance_for(residual_tol):
    return RESIDUAL_TOL if residual_tol is None else residual_tol


# ---------------------------------------------------------------- equilibria
def solve_equilibria(params_l, lats, residual_tol, devices):
    """The batch's equilibria (NumPy, the case first)."""
    return run_batched(
        _EqCall(residual_tolerance_for(residual_tol)),
        (stack_cases(params_l), lats),
        None,
        devices=devices,
        partition="auto",
    )


class _EqCall:
    """The per-case equilibrium (hashable: equal options share one compilation)."""

    def __init__(self, residual_tol):
        self.residual_tol = float(residual_tol)

    def __call__(self, case, shared):
        del shared
        params, lat = case
        return solve_equilibrium(params, lat, throw=False, residual_tol=self.residual_tol)

    def __hash__(self):
        return hash(("equilibrium", self.residual_tol))

    def __eq__(self, other):
        return isinstance(other, _EqCall) and other.residual_tol == self.residual_tol


def one_case(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i] if isinstance(x, np.ndarray) else x, tree)


def case_status(eqs, params_l, residual_tol):
    """(feasible (B,), status names (B,), reasons (B,)): the physical reason of each infeasible case."""
    feasible = np.asarray(eqs.feasible, bool)
    codes = np.asarray(eqs.status._value).astype(int)
    names = np.array([_STATUS_NAMES[c] for c in codes], dtype=object)
    reasons = np.full(feasible.shape, "", dtype=object)
    known = {}  # equal inputs have equal reasons (the maximum latitude is a root find: once each)
    for i in np.nonzero(~feasible)[0]:
        key = (codes[i], float(np.asarray(eqs.latitude_deg)[i]), _leaves_key(params_l[i]))
        if key not in known:
            try:
                known[key] = str(
                    infeasibility_error(params_l[i], one_case(eqs, i), residual_tol=residual_tolerance_for(residual_tol))
                )
            except Exception as err:  # noqa: BLE001 - the status's own message then
                known[key] = f"{EquilibriumStatus._index_to_message[codes[i]]} ({type(err).__name__})"
        reasons[i] = known[key]
    return feasible, names, reasons


def _leaves_key(tree) -> tuple:
    return tuple(np.asarray(x).tobytes() for x in jax.tree_util.tree_leaves(tree))


def _masked(values, feasible):
    """Float values with NaN where the case has no equilibrium."""
    values = np.asarray(values, np.float64)
    mask = feasible.reshape((-1,) + (1,) * (values.ndim - 1))
    return np.where(mask, values, np.nan)


def add_equilibrium(lab: Labelled, eqs, feasible, names, reasons, *, arrays: bool):
    lab.add("feasible", feasible, long_name="an equilibrium exists (every physical check holds)")
    lab.add("status", names, long_name="EquilibriumStatus name (feasible, beyond_max_latitude, ...)")
    lab.add("reason", reasons, long_name="why the case has no equilibrium ('' when feasible)")
    lab.add("latitude", np.asarray(eqs.latitude_deg), units="deg", long_name="anchor latitude")
    for name, values, units, long in (
        ("droop_angle", eqs.droop_angle_deg, "deg", "droop angle alpha_1 of the first spring"),
        ("counterweight_mass", eqs.counterweight_mass, "kg", "counterweight mass m_c"),
        ("tether_mass", np.sum(np.asarray(eqs.node_masses), axis=-1), "kg", "tether mass"),
        ("max_force_residual", eqs.max_force_residual, "1", "largest nodal force residual / anchor tension"),
    ):
        lab.add(name, _masked(values, feasible), units=units, long_name=long)
    lab.add(
        "mass_ratio",
        _masked(np.asarray(eqs.counterweight_mass) / np.sum(np.asarray(eqs.node_masses), axis=-1), feasible),
        units="1",
        long_name="counterweight mass / tether mass",
    )
    if arrays:
        n_nodes = np.asarray(eqs.positions).shape[1]
        lab.coord("node", np.arange(n_nodes), "1", "moving node (tether nodes, counterweight last)")
        lab.coord("component", np.array(COMPONENTS, dtype=object), None, "rotating-frame axis")
        lab.add(
            "positions",
            _masked(eqs.positions, feasible),
            ("node", "component"),
            "m",
            "equilibrium node positions (rotating frame)",
        )
        lab.add("areas", _masked(eqs.areas, feasible), ("node",), "m^2", "boundary areas A_1..A_{n+1}")


def case_inputs(what, spec, base, options) -> dict:
    return {"what": what, "params": params_json(base), "cases": spec.to_json(), "options": options}


def sweep_equilibria(
    cases,
    params: TetherParams | None = None,
    *,
    latitude_deg: float = 0.0,
    residual_tol=None,
    devices=None,
    max_cases: int = DEFAULT_MAX_CASES,
    max_memory_bytes: float = DEFAULT_MAX_MEMORY_BYTES,
):
    """The equilibrium of every case, as a labelled ``xarray.Dataset``.

    Args:
        cases: a :class:`tether_jax.sweeps.cases.Grid`, a
            :class:`~tether_jax.sweeps.cases.CaseList`, a mapping of parameter
            lists (a grid) or a list of case mappings.
        params: the base tether (default: the paper's); each case overrides its fields.
        latitude_deg: the latitude of cases that do not name one (deg).
        residual_tol: as :func:`tether_jax.solve_equilibrium`.
        devices: the devices to shard the batch over (default: all, of every process).
        max_cases: the most cases the sweep may have.
        max_memory_bytes: the most memory its output may take (an estimate per
            case, :func:`equilibrium_bytes`); both are checked before any case
            is built (ValueError).

    Returns:
        Variables ``feasible``, ``status``, ``reason``, ``droop_angle``,
        ``counterweight_mass``, ``tether_mass``, ``mass_ratio``,
        ``max_force_residual``, ``positions`` (node, component) and ``areas``
        (node), over the case dims.
    """
    limits = (max_cases, max_memory_bytes, None)
    spec, base, rows, params_l, lats = prepare_cases("equilibrium", cases, params, latitude_deg, limits)
    eqs = solve_equilibria(params_l, lats, residual_tol, devices)
    feasible, names, reasons = case_status(eqs, params_l, residual_tol)
    lab = Labelled(spec)
    add_equilibrium(lab, eqs, feasible, names, reasons, arrays=True)
    options = {"latitude_deg": latitude_deg, "residual_tol": residual_tolerance_for(residual_tol)}
    return lab.build(
        {
            "title": "tether_jax equilibrium sweep",
            "what": "equilibrium",
            "inputs": case_inputs("equilibrium", spec, base, options),
        }
    )


def equilibrium_sweep(params: TetherParams, latitudes_deg, *, devices=None):
    """Equilibria at many latitudes (deg), as NumPy arrays; read ``feasible`` and ``status`` per case.

    The batched :class:`tether_jax.Equilibrium` (the case first); the labelled
    form, over any parameter, is :func:`tether_jax.sweep` ("equilibrium").
    """
    lats = np.asarray(latitudes_deg, dtype=np.float64)
    if lats.ndim != 1:
        raise ValueError(f"latitudes_deg must be one-dimensional, got shape {lats.shape}")
    check_range("latitudes_deg", lats, -90.0, 90.0, "deg")
    if not isinstance(params, TetherParams):
        raise ValueError(f"params must be a TetherParams, got {type(params).__name__}")
    return solve_equilibria([params] * lats.size, lats, None, devices)
