"""Modal sweeps: every case's slowest modes in one compiled computation, as a labelled dataset (issue 11).

:func:`sweep_modes` solves the equilibria as :func:`tether_jax.sweeps.runs.sweep_equilibria`
does, then runs one computation, vmapped over the cases and sharded: each
case's block-tridiagonal Jacobian (18 compressed JVPs) and its eigen-solve,
ARPACK on the host (the same :func:`tether_jax.modal.analysis.modes_from_jacobian` as
:func:`tether_jax.modal_analysis`), called per case through
``jax.pure_callback(vmap_method="sequential")``. No Python loop over cases.
A case without an equilibrium, or whose eigen-solve fails, is a value
(``modal_status``, ``modal_message``), never an exception.
"""

from __future__ import annotations

import functools
import threading

import jax
import jax.numpy as jnp
import numpy as np

from ..integrate.batching import run_batched
from ..modal.analysis import MODE_KINDS, SECONDS_PER_HOUR, modes_from_jacobian
from ..modal.eigen import ModalError
from ..modal.jacobian import jacobian_blocks
from ..physics.params import TetherParams
from .cases import DEFAULT_MAX_CASES, DEFAULT_MAX_MEMORY_BYTES
from .dataset import Labelled
from .runs import (
    COMPONENTS,
    add_equilibrium,
    case_inputs,
    case_status,
    prepare_cases,
    residual_tolerance_for,
    solve_equilibria,
    stack_cases,
)

__all__ = ["MODAL_CODES", "sweep_modes"]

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
    from ..modal.jacobian import BlockJacobian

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


def _modal_bytes(n_modes, base) -> float:
    """Bytes one case's modal analysis adds to its equilibrium (an estimate): the Jacobian's six
    (n + 1, 3, 3) blocks and the mode shapes (n_modes, n + 1, 3), twice (batch and dataset)."""
    n_nodes = base.n_segments + 1
    k = n_modes if isinstance(n_modes, int) and n_modes > 0 else 1
    return 8.0 * (54 * n_nodes + 2 * k * (3 * n_nodes + 8))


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
    max_cases: int = DEFAULT_MAX_CASES,
    max_memory_bytes: float = DEFAULT_MAX_MEMORY_BYTES,
):
    """The slowest ``n_modes`` modes of every case, as a labelled ``xarray.Dataset``.

    Two compiled computations, each vmapped over every case and sharded:
    the equilibria (as :func:`sweep_equilibria`), then each case's Jacobian
    and its eigen-solve (a host callback per case). (One would do, but
    optimistix's root find inside ``shard_map`` trips an equinox check: see
    :func:`tether_jax.integrate.batching.run_batched`.)

    ``max_cases`` and ``max_memory_bytes`` bound the sweep as in
    :func:`tether_jax.sweeps.runs.sweep_equilibria` (each case also holds its
    Jacobian's blocks and its mode shapes), before anything is compiled.

    Returns:
        The equilibrium's variables (without the node arrays) and, over
        (case dims, mode): ``period`` (s), ``period_h``, ``real_part`` (1/s),
        ``kind``, ``zero_crossings``, ``fractions`` (mode, motion); per case
        ``stable``, ``max_real_part``, ``modes_found``, ``modal_status``
        (:data:`MODAL_CODES`) and ``modal_message``; ``shapes`` (mode, node,
        component) with ``shapes=True``.
    """
    from .._base.validate import check_int
    from ..modal.analysis import MAX_MODES

    limits = (max_cases, max_memory_bytes, functools.partial(_modal_bytes, n_modes))
    spec, base, rows, params_l, lats = prepare_cases("modal", cases, params, latitude_deg, limits)
    check_int("n_modes", n_modes, 1, min(MAX_MODES, 3 * (base.n_segments + 1) - 1))
    call = _ModalCall(n_modes, stability_rtol, residual_tolerance_for(residual_tol))
    stacked = stack_cases(params_l)
    eqs = solve_equilibria(params_l, lats, residual_tol, devices)
    modes = run_batched(call, (stacked, eqs), None, devices=devices)
    feasible, names, reasons = case_status(eqs, params_l, residual_tol)
    lab = Labelled(spec)
    add_equilibrium(lab, eqs, feasible, names, reasons, arrays=False)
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
        "residual_tol": residual_tolerance_for(residual_tol),
    }
    return lab.build(
        {"title": "tether_jax modal sweep", "what": "modal", "inputs": case_inputs("modal", spec, base, options)}
    )
