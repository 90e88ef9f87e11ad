"""Modal analysis at the uniform-stress equilibrium (MODEL.md section 5, paper III).

The linearisation is the exact Jacobian of :func:`tether_jax.physics.dynamics.vector_field`
(the same function the integrator uses) at the equilibrium with zero
velocity; it replaces the paper's hand linearisation (23)-(34). With the flat
state ``x = (positions, velocities)`` of the N moving nodes (xyz interleaved
per node) the Jacobian is::

    J = [[0, I], [K_p, K_v]]

where ``K_p = d(acc)/d(pos)`` is block-tridiagonal in 3 x 3 node blocks
(springs join neighbours, gravity and the centrifugal term are per node) and
``K_v = d(acc)/d(vel)`` is the Coriolis term (block diagonal) plus
Kelvin-Voigt damping (block-tridiagonal). Two paths build it:

* :func:`jacobian_dense`: plain ``jax.jacfwd`` (the reference, O(N^2) memory);
* :func:`jacobian_blocks`: 18 compressed JVPs with the node colouring
  ``colour = 3 * (node % 3) + component`` (9 for positions, 9 for velocities),
  decompressed into the three block diagonals. Neighbouring nodes never share
  a colour, so the recovery is exact, not approximate.

The eigenvalues nearest zero (the slow modes) come from ARPACK shift-invert
(``scipy.sparse.linalg.eigs`` with ``sigma = 0``) on the sparse 6N x 6N
Jacobian. :func:`mode_periods` makes the periods differentiable through the
equilibrium by first-order eigenvalue perturbation,
``d lambda = w^T (dJ) v / (w^T v)`` with the left eigenvector ``w``, where
``(dJ) v`` is a JVP of the Jacobian-vector product, so no dense ``dJ`` exists.

Checks: the equilibrium must be feasible (:func:`tether_jax.equilibrium.feasibility.ensure_feasible`),
the Jacobian finite and resolvable in float64 (:func:`check_resolvable`: the
balanced state matrix's norm at most ``RESOLUTION / eps`` times the frame's
rotation rate, else the slow eigenvalues are rounding noise), and a failed
factorisation or ARPACK run is a :class:`ModalError` with the reason. Fewer oscillatory modes than asked (strong
damping makes the others real, overdamped) is never silent: a
:class:`ModalWarning` says so and ``ModalResult.n_requested`` keeps the request.

Perturbations (MODEL.md 9): J2 is in the vector field's gravity, so the
Jacobian, the periods and their derivatives (d/dJ2 included) carry it; the
tides are a time-dependent forcing and are left out of the linearisation
(``TetherSystem.without_tides``).
"""

from __future__ import annotations

import warnings

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import scipy.linalg
import scipy.sparse

from .._base.validate import check_int
from ..equilibrium.chain import Equilibrium
from ..equilibrium.feasibility import ensure_feasible
from ..equilibrium.uniform import solve_equilibrium
from ..physics.dynamics import TetherSystem
from ..physics.params import TetherParams
from .eigen import (
    BALANCE_FREQUENCY,
    ModalError,
    ModalWarning,
    balancing,
    check_resolvable,
    eigs_nearest_zero,
    select_oscillatory,
)
from .jacobian import jacobian_blocks

__all__ = [
    "MODE_KINDS",
    "ModalResult",
    "analyse_system",
    "classify_mode",
    "modal_analysis",
    "modal_table",
    "modes_from_jacobian",
]

MAX_MODES = 50
MODE_KINDS = (
    "in-plane pendular",
    "out-of-plane pendular",
    "in-plane bending",
    "out-of-plane bending",
    "longitudinal",
)
SECONDS_PER_HOUR = 3600.0


class ModalResult(eqx.Module):
    """Slowest oscillatory modes at an equilibrium, longest period first.

    Attributes:
        eigenvalues: lambda = s + i w (1/s), Im > 0 (the conjugates are implied).
        periods_h: 2 pi / w (h).
        real_parts: s (1/s); negative is damped.
        shapes: (n_modes, N, 3) real node displacements (rotating frame), the
            complex shape phase-aligned so its largest entry is real, then its
            real part, scaled to max |displacement| = 1. Counterweight last.
        shapes_complex: the same, complex (Coriolis makes the motion elliptic).
        kinds: one of :data:`MODE_KINDS` per mode.
        fractions: (n_modes, 3) mass-weighted share of the motion along the
            tangent, the in-plane (x-z) normal and y.
        zero_crossings: sign changes of the dominant transverse component
            along the tether (0: pendular).
        stable: every computed eigenvalue (the oscillatory ones and any
            real ones among those nearest zero) has s <= ``stability_rtol * |lambda|``.
        max_real_part: the largest s among the computed eigenvalues (1/s).
        stability_rtol: the tolerance used for ``stable``.
    """

    eigenvalues: np.ndarray
    periods_h: np.ndarray
    real_parts: np.ndarray
    shapes: np.ndarray
    shapes_complex: np.ndarray
    kinds: tuple = eqx.field(static=True)
    fractions: np.ndarray
    zero_crossings: np.ndarray
    stable: bool = eqx.field(static=True)
    max_real_part: float = eqx.field(static=True)
    stability_rtol: float = eqx.field(static=True)
    n_requested: int = eqx.field(static=True, default=0)

    @property
    def n_found(self) -> int:
        """Oscillatory modes found (fewer than ``n_requested`` only with a :class:`ModalWarning`)."""
        return len(self.kinds)


def tangents_and_normals(anchor, positions):
    """Unit tangent (along the tether, upward) and in-plane (x-z) normal at each node."""
    pts = np.concatenate([np.asarray(anchor)[None], np.asarray(positions)], axis=0)
    # Central chord through each node; one-sided at the counterweight.
    ahead = np.concatenate([pts[2:], pts[-1:]], axis=0)
    tangent = ahead - pts[:-1]
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.cross(np.array([0.0, 1.0, 0.0]), tangent)  # e_y x t lies in the x-z plane
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return tangent, normal


def classify_mode(shape_complex, masses, tangent, normal, transverse_tol=0.5):
    """Kind, component fractions and zero crossings of one complex mode shape.

    The motion is split into tangent (longitudinal), in-plane normal (the
    anchor meridian plane x-z) and y (out-of-plane) parts, weighted by node
    mass. Longitudinal when the tangent share exceeds ``transverse_tol``;
    otherwise the larger transverse share names the plane, and the number of
    sign changes of that component along the tether (nodes of the mode)
    separates pendular (none) from bending.
    """
    m = np.asarray(masses)
    ut = np.einsum("ik,ik->i", shape_complex, tangent)
    un = np.einsum("ik,ik->i", shape_complex, normal)
    uy = shape_complex[:, 1]
    energy = np.array([np.sum(m * np.abs(u) ** 2) for u in (ut, un, uy)])
    fractions = energy / np.sum(energy)
    u = un if fractions[1] >= fractions[2] else uy
    # Phase-align the dominant component so it is (nearly) real, then count sign
    # changes of the real part, ignoring nodes where it is tiny.
    k = np.argmax(np.abs(u))
    ur = (u * np.exp(-1j * np.angle(u[k]))).real
    big = ur[np.abs(ur) > 1e-3 * np.max(np.abs(ur))]
    crossings = int(np.sum(np.signbit(big[1:]) != np.signbit(big[:-1])))
    plane = "in-plane" if fractions[1] >= fractions[2] else "out-of-plane"
    if fractions[0] > transverse_tol:
        kind = "longitudinal"
    else:
        kind = f"{plane} {'pendular' if crossings == 0 else 'bending'}"
    return kind, fractions, crossings


def _check_modes(n_modes, n_nodes):
    check_int("n_modes", n_modes, 1, min(MAX_MODES, 3 * n_nodes - 1))


def modal_analysis(
    params: TetherParams,
    equilibrium: Equilibrium,
    n_modes: int = 10,
    *,
    stability_rtol: float = 1e-8,
    dense: bool = False,
) -> ModalResult:
    """The slowest ``n_modes`` oscillatory modes of the linearised free tether.

    Args:
        params: the tether (its ``damping_time`` sets the Kelvin-Voigt damping).
        equilibrium: from :func:`solve_equilibrium` with the same ``params``.
        n_modes: how many oscillatory modes, 1..50.
        stability_rtol: ``stable`` means every real part <= this times |lambda|.
        dense: use a dense ``scipy.linalg.eig`` of the full Jacobian instead
            of shift-invert Krylov (the reference; small n only).

    Returns:
        A :class:`ModalResult` (NumPy arrays; not traceable: use
        :func:`mode_periods` for gradients). Fewer than ``n_modes`` modes
        (strong damping) come with a :class:`ModalWarning`.

    Raises:
        NoEquilibriumError: the equilibrium is not feasible (the reason given).
        ModalError: the Jacobian is not finite, too badly scaled for float64 to
            resolve the slow modes (:func:`check_resolvable`: damping far beyond
            the modal time scales), or the eigen-solve failed.
    """
    n_nodes = equilibrium.positions.shape[0]
    _check_modes(n_modes, n_nodes)
    if n_nodes != params.n_segments + 1:
        raise ValueError(
            f"equilibrium has {n_nodes} nodes but params.n_segments = {params.n_segments} "
            f"needs {params.n_segments + 1}: solve the equilibrium with the same params"
        )
    ensure_feasible(params, equilibrium, "modal_analysis")
    # Tides are a forcing of the simulation, not part of the linearisation (docs/perturbations.md).
    return analyse_system(
        equilibrium.system(params).without_tides(),
        equilibrium.positions,
        n_modes,
        stability_rtol=stability_rtol,
        dense=dense,
    )


def analyse_system(
    system: TetherSystem,
    positions,
    n_modes: int = 10,
    *,
    stability_rtol: float = 1e-8,
    dense: bool = False,
) -> ModalResult:
    """:func:`modal_analysis` for any rest configuration and system (no equilibrium check).

    ``positions`` must be a rest point of ``system`` for the result to mean
    anything; :func:`modal_analysis` is the checked entry point.
    """
    positions = jnp.asarray(positions)
    _check_modes(n_modes, positions.shape[0])
    jac = jacobian_blocks(system, positions).to_scipy()
    result, warning = modes_from_jacobian(
        jac,
        np.asarray(system.masses),
        np.asarray(system.anchor),
        np.asarray(positions),
        float(system.earth.omega),
        bool(np.any(np.asarray(system.damping) > 0)),
        n_modes,
        stability_rtol=stability_rtol,
        dense=dense,
    )
    if warning is not None:
        warnings.warn(ModalWarning(warning), stacklevel=2)
    return result


def modes_from_jacobian(
    jac: scipy.sparse.csr_matrix,
    masses,
    anchor,
    positions,
    omega: float,
    damped: bool,
    n_modes: int,
    *,
    stability_rtol: float = 1e-8,
    dense: bool = False,
) -> tuple[ModalResult, str | None]:
    """The host half of :func:`analyse_system`: the modes of a CSR Jacobian (NumPy in, NumPy out).

    Returns ``(result, warning)``: ``warning`` is the :class:`ModalWarning`'s
    text when fewer than ``n_modes`` modes are oscillatory, else None (the
    caller warns, or records it: the sweeps call this per case from a host
    callback). Raises :class:`ModalError` as :func:`analyse_system` does.
    """
    if not np.all(np.isfinite(jac.data)):
        raise ModalError(
            "the Jacobian of the vector field at this configuration is not finite (an overflowing "
            "stiffness, damping or mass): no modes can be computed"
        )
    bal = balancing(masses, BALANCE_FREQUENCY * omega)
    check_resolvable(jac, bal, omega, damped)
    if dense:
        lam_all, vec_all = scipy.linalg.eig(jac.toarray())
    else:
        lam_all, vec_all = eigs_nearest_zero(jac, min(2 * n_modes + 8, jac.shape[0] - 2), bal)
    lam, vec = select_oscillatory(lam_all, vec_all, n_modes)
    if lam.size < n_modes and not dense:
        lam_all, vec_all = eigs_nearest_zero(jac, min(4 * n_modes + 20, jac.shape[0] - 2), bal)
        lam, vec = select_oscillatory(lam_all, vec_all, n_modes)
    warning = None
    if lam.size < n_modes:
        why = (
            "the other eigenvalues nearest zero are real: with this damping those modes are overdamped"
            if damped
            else "the other eigenvalues nearest zero are real"
        )
        warning = f"only {lam.size} of the {n_modes} requested modes are oscillatory: {why}"
    return _result(anchor, masses, positions, lam, vec, lam_all, stability_rtol, n_modes), warning


def _result(anchor, masses, positions, lam, vec, lam_all, stability_rtol, n_requested):
    n = positions.shape[0]
    disp = vec[: 3 * n].T.reshape(-1, n, 3)
    tangent, normal = tangents_and_normals(anchor, positions)
    masses = np.asarray(masses)
    shapes_c = np.empty_like(disp)
    kinds, fracs, crossings = [], [], []
    for m in range(disp.shape[0]):
        d = disp[m]
        mag = np.linalg.norm(d, axis=1)
        i, k = np.unravel_index(np.argmax(np.abs(d)), d.shape)
        d = d * np.exp(-1j * np.angle(d[i, k])) / np.max(mag)
        shapes_c[m] = d
        kind, frac, cross = classify_mode(d, masses, tangent, normal)
        kinds.append(kind)
        fracs.append(frac)
        crossings.append(cross)
    real = lam.real
    # Every computed eigenvalue counts, the non-oscillatory (divergent) ones too.
    stable = bool(np.all(lam_all.real <= stability_rtol * np.abs(lam_all)))
    return ModalResult(
        eigenvalues=lam,
        periods_h=2 * np.pi / lam.imag / SECONDS_PER_HOUR,
        real_parts=real,
        shapes=shapes_c.real.copy(),
        shapes_complex=shapes_c,
        kinds=tuple(kinds),
        fractions=np.array(fracs).reshape(-1, 3),
        zero_crossings=np.array(crossings, int),
        stable=stable,
        max_real_part=float(np.max(lam_all.real)),
        stability_rtol=stability_rtol,
        n_requested=n_requested,
    )



# ---------------------------------------------------------------- tables
def modal_table(params: TetherParams, latitudes, n_modes: int = 7) -> list[dict]:
    """One row per (latitude, mode): latitude_deg, mode, period_h, real_part, kind, zero_crossings."""
    rows = []
    for lat in latitudes:
        eq = solve_equilibrium(params, float(lat))
        res = modal_analysis(params, eq, n_modes)
        for k in range(len(res.kinds)):
            rows.append(
                dict(
                    latitude_deg=float(lat),
                    mode=k + 1,
                    period_h=float(res.periods_h[k]),
                    real_part=float(res.real_parts[k]),
                    kind=res.kinds[k],
                    zero_crossings=int(res.zero_crossings[k]),
                    stable=res.stable,
                )
            )
    return rows
