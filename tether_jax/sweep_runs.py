"""Sweeps of equilibria, modal analyses and climbs over grids of cases, as labelled datasets (issue 11).

* :func:`sweep_equilibria`: every case's equilibrium in one compiled, vmapped
  computation, the batch sharded over every device and process
  (:func:`tether_jax.batching.run_batched`).
* :func:`sweep_modes`: the same computation goes on to each case's Jacobian
  (18 compressed JVPs, vmapped) and its eigen-solve, ARPACK on the host called
  per case through ``jax.pure_callback`` (``vmap_method="sequential"``): one
  compiled computation, no Python loop over cases.
* :func:`sweep_climbs`: the equilibria as above, then every feasible case's
  climb in :func:`tether_jax.climb_batch.climb_batch` (one compiled
  computation per chunk for the whole batch).

Cases that cannot exist (no equilibrium: beyond the maximum latitude for its
stress, a tether too short for GEO, ...) are marked per case (``feasible``,
``status`` and ``reason``), their numbers are NaN (never computed from a
non-equilibrium), and they neither stop nor change the other cases: every
case of the batch is computed on its own (vmap), and an infeasible climb is
left out of the climb batch. Each sweep returns an ``xarray.Dataset``
(:mod:`tether_jax.sweep_dataset`).
"""

from __future__ import annotations

import dataclasses
import functools
import threading

import jax
import jax.numpy as jnp
import numpy as np

from .batching import run_batched
from .equilibrium import RESIDUAL_TOL, EquilibriumStatus, infeasibility_error, solve_equilibrium
from .modal import MODE_KINDS, SECONDS_PER_HOUR, ModalError, jacobian_blocks, modes_from_jacobian
from .params import TetherParams
from .sweep_cases import as_cases, check_uses, split
from .sweep_dataset import Labelled, params_json

__all__ = ["MODAL_CODES", "sweep_equilibria", "sweep_modes"]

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
            raise ValueError(f"sweep case {i} ({_fmt_case(case)}): {err}") from None
    return out


def _fmt_case(case: dict) -> str:
    return ", ".join(f"{k} = {v:g}" for k, v in case.items())


def _stack(trees):
    return jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(v) for v in x]), *trees)


def _latitudes(cases: list[dict], latitude_deg: float) -> np.ndarray:
    return np.array([float(c.get("latitude_deg", latitude_deg)) for c in cases])


def _prepare(what, cases, params, latitude_deg):
    spec = as_cases(cases)
    check_uses(what, spec)
    base = TetherParams() if params is None else params
    if not isinstance(base, TetherParams):
        raise ValueError(f"params must be a TetherParams, got {type(base).__name__}")
    rows = spec.cases()
    from ._validate import check_range

    check_range("latitude_deg", latitude_deg, -90.0, 90.0, "deg")
    return spec, base, rows, _case_params(base, rows), _latitudes(rows, latitude_deg)


def _residual_tol(residual_tol):
    return RESIDUAL_TOL if residual_tol is None else residual_tol


# ---------------------------------------------------------------- equilibria
def _equilibria(params_l, lats, residual_tol, devices):
    """The batch's equilibria (NumPy, the case first)."""
    return run_batched(
        _EqCall(_residual_tol(residual_tol)),
        (_stack(params_l), lats),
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


def _one(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i] if isinstance(x, np.ndarray) else x, tree)


def _status(eqs, params_l, residual_tol):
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
                    infeasibility_error(params_l[i], _one(eqs, i), residual_tol=_residual_tol(residual_tol))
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


def _add_equilibrium(lab: Labelled, eqs, feasible, names, reasons, *, arrays: bool):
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


def _inputs(what, spec, base, options) -> dict:
    return {"what": what, "params": params_json(base), "cases": spec.to_json(), "options": options}


def sweep_equilibria(
    cases, params: TetherParams | None = None, *, latitude_deg: float = 0.0, residual_tol=None, devices=None
):
    """The equilibrium of every case, as a labelled ``xarray.Dataset``.

    Args:
        cases: a :class:`tether_jax.sweep_cases.Grid`, a
            :class:`~tether_jax.sweep_cases.CaseList`, a mapping of parameter
            lists (a grid) or a list of case mappings.
        params: the base tether (default: the paper's); each case overrides its fields.
        latitude_deg: the latitude of cases that do not name one (deg).
        residual_tol: as :func:`tether_jax.solve_equilibrium`.
        devices: the devices to shard the batch over (default: all, of every process).

    Returns:
        Variables ``feasible``, ``status``, ``reason``, ``droop_angle``,
        ``counterweight_mass``, ``tether_mass``, ``mass_ratio``,
        ``max_force_residual``, ``positions`` (node, component) and ``areas``
        (node), over the case dims.
    """
    spec, base, rows, params_l, lats = _prepare("equilibrium", cases, params, latitude_deg)
    eqs = _equilibria(params_l, lats, residual_tol, devices)
    feasible, names, reasons = _status(eqs, params_l, residual_tol)
    lab = Labelled(spec)
    _add_equilibrium(lab, eqs, feasible, names, reasons, arrays=True)
    options = {"latitude_deg": latitude_deg, "residual_tol": _residual_tol(residual_tol)}
    return lab.build(
        {
            "title": "tether_jax equilibrium sweep",
            "what": "equilibrium",
            "inputs": _inputs("equilibrium", spec, base, options),
        }
    )


# ---------------------------------------------------------------- modal analyses
_HOST_LOCK = threading.Lock()  # SciPy's sparse solvers are not documented thread-safe
MESSAGE_BYTES = 400
MODAL_CODES = ("ok", "no_equilibrium", "eigen_failed", "too_few_modes")


def _modal_host(
    n_modes,
    stability_rtol,
    feasible,
    kp_d,
    kp_l,
    kp_u,
    kv_d,
    kv_l,
    kv_u,
    masses,
    anchor,
    positions,
    omega,
    damping,
):
    """One case's eigen-solve on the host (a pure_callback): fixed-shape NumPy outputs, never raises."""
    from .modal import BlockJacobian

    n = np.asarray(masses).shape[0]
    out = {
        "lam_real": np.full(n_modes, np.nan),
        "lam_imag": np.full(n_modes, np.nan),
        "kind": np.full(n_modes, -1, np.int64),
        "zero_crossings": np.full(n_modes, -1, np.int64),
        "fractions": np.full((n_modes, 3), np.nan),
        "shapes": np.full((n_modes, n, 3), np.nan),
        "stable": np.asarray(False),
        "max_real_part": np.asarray(np.nan),
        "n_found": np.asarray(0, np.int64),
        "code": np.asarray(MODAL_CODES.index("no_equilibrium"), np.int64),
        "message": np.zeros(MESSAGE_BYTES, np.uint8),
    }
    if not bool(feasible):
        return out
    jac = BlockJacobian(*(np.asarray(a) for a in (kp_d, kp_l, kp_u, kv_d, kv_l, kv_u))).to_scipy()
    try:
        with _HOST_LOCK:
            res, warning = modes_from_jacobian(
                jac,
                np.asarray(masses),
                np.asarray(anchor),
                np.asarray(positions),
                float(omega),
                bool(np.any(np.asarray(damping) > 0)),
                int(n_modes),
                stability_rtol=float(stability_rtol),
            )
    except ModalError as err:
        out["code"] = np.asarray(MODAL_CODES.index("eigen_failed"), np.int64)
        out["message"] = _encode(str(err))
        return out
    m = res.n_found
    out["lam_real"][:m] = res.eigenvalues.real
    out["lam_imag"][:m] = res.eigenvalues.imag
    out["kind"][:m] = [MODE_KINDS.index(k) for k in res.kinds]
    out["zero_crossings"][:m] = res.zero_crossings
    out["fractions"][:m] = res.fractions
    out["shapes"][:m] = res.shapes
    out["stable"] = np.asarray(res.stable)
    out["max_real_part"] = np.asarray(res.max_real_part)
    out["n_found"] = np.asarray(m, np.int64)
    code = "ok" if warning is None else "too_few_modes"
    out["code"] = np.asarray(MODAL_CODES.index(code), np.int64)
    out["message"] = _encode(warning or "")
    return out


def _encode(text: str) -> np.ndarray:
    raw = text.encode()[:MESSAGE_BYTES]
    buf = np.zeros(MESSAGE_BYTES, np.uint8)
    buf[: len(raw)] = np.frombuffer(raw, np.uint8)
    return buf


def _decode(buf) -> str:
    return bytes(np.asarray(buf, np.uint8)).rstrip(b"\0").decode(errors="replace")


class _ModalCall:
    """The per-case modal computation (hashable: equal options share one compilation)."""

    def __init__(self, n_modes, stability_rtol, residual_tol):
        self.key = (int(n_modes), float(stability_rtol), float(residual_tol))

    def __hash__(self):
        return hash(("modal",) + self.key)

    def __eq__(self, other):
        return isinstance(other, _ModalCall) and other.key == self.key

    def __call__(self, case, shared):
        del shared
        n_modes, stability_rtol, _ = self.key
        params, eq = case
        system = eq.system(params).without_tides()
        positions = eq.positions  # an infeasible case's Jacobian is built but never used
        blocks = jacobian_blocks(system, positions)
        n = positions.shape[0]
        f64, i64 = jnp.float64, jnp.int64
        shapes = {
            "lam_real": jax.ShapeDtypeStruct((n_modes,), f64),
            "lam_imag": jax.ShapeDtypeStruct((n_modes,), f64),
            "kind": jax.ShapeDtypeStruct((n_modes,), i64),
            "zero_crossings": jax.ShapeDtypeStruct((n_modes,), i64),
            "fractions": jax.ShapeDtypeStruct((n_modes, 3), f64),
            "shapes": jax.ShapeDtypeStruct((n_modes, n, 3), f64),
            "stable": jax.ShapeDtypeStruct((), jnp.bool_),
            "max_real_part": jax.ShapeDtypeStruct((), f64),
            "n_found": jax.ShapeDtypeStruct((), i64),
            "code": jax.ShapeDtypeStruct((), i64),
            "message": jax.ShapeDtypeStruct((MESSAGE_BYTES,), jnp.uint8),
        }
        modes = jax.pure_callback(
            functools.partial(_modal_host, n_modes, stability_rtol),
            shapes,
            eq.feasible,
            blocks.kp_diag,
            blocks.kp_lower,
            blocks.kp_upper,
            blocks.kv_diag,
            blocks.kv_lower,
            blocks.kv_upper,
            system.masses,
            system.anchor,
            positions,
            system.earth.omega,
            system.damping,
            vmap_method="sequential",
        )
        return modes


def sweep_modes(
    cases,
    params: TetherParams | None = None,
    *,
    latitude_deg: float = 0.0,
    n_modes: int = 7,
    shapes: bool = True,
    stability_rtol: float = 1e-8,
    residual_tol=None,
    devices=None,
):
    """The slowest ``n_modes`` modes of every case, as a labelled ``xarray.Dataset``.

    Two compiled computations, each vmapped over every case and sharded:
    the equilibria (as :func:`sweep_equilibria`), then each case's Jacobian
    and its eigen-solve (a host callback per case). (One would do, but
    optimistix's root find inside ``shard_map`` trips an equinox check: see
    :func:`tether_jax.batching.run_batched`.)

    Returns:
        The equilibrium's variables (without the node arrays) and, over
        (case dims, mode): ``period`` (s), ``period_h``, ``real_part`` (1/s),
        ``kind``, ``zero_crossings``, ``fractions`` (mode, motion); per case
        ``stable``, ``max_real_part``, ``modes_found``, ``modal_status``
        (:data:`MODAL_CODES`) and ``modal_message``; ``shapes`` (mode, node,
        component) with ``shapes=True``.
    """
    from ._validate import check_int
    from .modal import MAX_MODES

    spec, base, rows, params_l, lats = _prepare("modal", cases, params, latitude_deg)
    check_int("n_modes", n_modes, 1, min(MAX_MODES, 3 * (base.n_segments + 1) - 1))
    call = _ModalCall(n_modes, stability_rtol, _residual_tol(residual_tol))
    stacked = _stack(params_l)
    eqs = _equilibria(params_l, lats, residual_tol, devices)
    modes = run_batched(call, (stacked, eqs), None, devices=devices)
    feasible, names, reasons = _status(eqs, params_l, residual_tol)
    lab = Labelled(spec)
    _add_equilibrium(lab, eqs, feasible, names, reasons, arrays=False)
    lab.coord("mode", np.arange(1, n_modes + 1), "1", "mode number, longest period first")
    lab.coord(
        "motion",
        np.array(("tangent", "in-plane normal", "out-of-plane"), dtype=object),
        None,
        "part of the motion",
    )
    omega = np.asarray(modes["lam_imag"])
    period = 2 * np.pi / omega
    lab.add("period", period, ("mode",), "s", "modal period 2 pi / Im(lambda)")
    lab.add("period_h", period / SECONDS_PER_HOUR, ("mode",), "h", "modal period")
    lab.add("real_part", modes["lam_real"], ("mode",), "1/s", "Re(lambda): negative is damped")
    kinds = np.asarray(modes["kind"])
    lab.add(
        "kind",
        np.where(kinds >= 0, np.array(MODE_KINDS, dtype=object)[np.maximum(kinds, 0)], ""),
        ("mode",),
        long_name="mode kind (in-plane/out-of-plane pendular or bending, longitudinal)",
    )
    lab.add(
        "zero_crossings", modes["zero_crossings"], ("mode",), "1", "sign changes of the dominant component"
    )
    lab.add("fractions", modes["fractions"], ("mode", "motion"), "1", "mass-weighted share of the motion")
    lab.add(
        "stable",
        np.asarray(modes["stable"], bool),
        long_name="every computed eigenvalue has Re <= rtol |lambda|",
    )
    lab.add("max_real_part", modes["max_real_part"], units="1/s", long_name="largest Re(lambda) computed")
    lab.add("modes_found", modes["n_found"], units="1", long_name="oscillatory modes found")
    lab.add(
        "modal_status",
        np.array(MODAL_CODES, dtype=object)[np.asarray(modes["code"])],
        long_name="modal result code",
    )
    lab.add(
        "modal_message",
        np.array([_decode(m) for m in np.asarray(modes["message"])], dtype=object),
        long_name="why the eigen-solve failed or found fewer modes ('' when ok)",
    )
    if shapes:
        n_nodes = np.asarray(modes["shapes"]).shape[2]
        lab.coord("node", np.arange(n_nodes), "1", "moving node (tether nodes, counterweight last)")
        lab.coord("component", np.array(COMPONENTS, dtype=object), None, "rotating-frame axis")
        lab.add(
            "shapes",
            modes["shapes"],
            ("mode", "node", "component"),
            "1",
            "mode shape, max |displacement| = 1",
        )
    options = {
        "latitude_deg": latitude_deg,
        "n_modes": n_modes,
        "stability_rtol": stability_rtol,
        "residual_tol": _residual_tol(residual_tol),
    }
    return lab.build(
        {"title": "tether_jax modal sweep", "what": "modal", "inputs": _inputs("modal", spec, base, options)}
    )
