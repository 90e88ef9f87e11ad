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

Checks: the equilibrium must be feasible (:func:`tether_jax.equilibrium.uniform.ensure_feasible`),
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

import functools
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg
from jaxtyping import Array, Float

from .._base.validate import check_int, check_range
from ..equilibrium.uniform import Equilibrium, ensure_feasible, solve_equilibrium
from ..physics.dynamics import TetherState, TetherSystem, vector_field
from ..physics.params import TetherParams

__all__ = [
    "BlockJacobian",
    "ModalError",
    "ModalResult",
    "ModalWarning",
    "MODE_KINDS",
    "flat_vector_field",
    "jacobian_dense",
    "jacobian_blocks",
    "modal_analysis",
    "analyse_system",
    "modes_from_jacobian",
    "mode_periods",
    "modal_table",
    "classify_mode",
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


class ModalError(RuntimeError):
    """The eigen-solve of the linearised tether failed; the message says why."""


class ModalWarning(UserWarning):
    """Fewer oscillatory modes were found than were asked for."""


# ---------------------------------------------------------------- Jacobian
def flat_vector_field(x: Float[Array, " 6N"], system: TetherSystem) -> Float[Array, " 6N"]:
    """:func:`vector_field` on the flat state ``(positions.ravel(), velocities.ravel())``."""
    n = system.n_nodes
    state = TetherState(x[: 3 * n].reshape(n, 3), x[3 * n :].reshape(n, 3))
    out = vector_field(0.0, state, system)
    return jnp.concatenate([out.positions.ravel(), out.velocities.ravel()])


def equilibrium_state(positions: Float[Array, "N 3"]) -> Float[Array, " 6N"]:
    """Flat state at rest at the given positions."""
    return jnp.concatenate([positions.ravel(), jnp.zeros(positions.size, positions.dtype)])


@jax.jit
def jacobian_dense(system: TetherSystem, positions: Float[Array, "N 3"]) -> Float[Array, "6N 6N"]:
    """Reference Jacobian of the flat vector field by ``jax.jacfwd`` (dense)."""
    return jax.jacfwd(flat_vector_field)(equilibrium_state(positions), system)


class BlockJacobian(eqx.Module):
    """The Jacobian ``[[0, I], [K_p, K_v]]`` as the block diagonals of K_p and K_v.

    ``*_diag[i] = d acc_i / d x_i`` (N, 3, 3); ``*_lower[i] = d acc_{i+1} / d x_i``
    and ``*_upper[i] = d acc_i / d x_{i+1}`` (N - 1, 3, 3). Units 1/s^2 (p), 1/s (v).
    """

    kp_diag: Float[Array, "N 3 3"]
    kp_lower: Float[Array, "N-1 3 3"]
    kp_upper: Float[Array, "N-1 3 3"]
    kv_diag: Float[Array, "N 3 3"]
    kv_lower: Float[Array, "N-1 3 3"]
    kv_upper: Float[Array, "N-1 3 3"]

    @property
    def n_nodes(self) -> int:
        return self.kp_diag.shape[0]

    def to_scipy(self) -> scipy.sparse.csr_matrix:
        """The 6N x 6N Jacobian as a SciPy CSR matrix (float64)."""
        n = self.n_nodes
        rows, cols, vals = [], [], []
        b, a = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")  # block row b, column a
        for col_off, diag, lower, upper in (
            (0, self.kp_diag, self.kp_lower, self.kp_upper),
            (3 * n, self.kv_diag, self.kv_lower, self.kv_upper),
        ):
            for blocks, ri, ci in (
                (diag, np.arange(n), np.arange(n)),
                (lower, np.arange(1, n), np.arange(n - 1)),
                (upper, np.arange(n - 1), np.arange(1, n)),
            ):
                blocks = np.asarray(blocks)
                rows.append((3 * n + 3 * ri[:, None, None] + b[None]).ravel())
                cols.append((col_off + 3 * ci[:, None, None] + a[None]).ravel())
                vals.append(blocks.ravel())
        rows.append(np.arange(3 * n))
        cols.append(3 * n + np.arange(3 * n))
        vals.append(np.ones(3 * n))
        mat = scipy.sparse.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(6 * n, 6 * n)
        )
        return mat.tocsr()

    def to_dense(self) -> np.ndarray:
        return self.to_scipy().toarray()


def _colour_seeds(n: int, dtype) -> Float[Array, "9 N 3"]:
    """Seed c marks component c % 3 of every node with node % 3 == c // 3."""
    node = np.arange(n)
    seeds = np.zeros((9, n, 3))
    for c in range(9):
        seeds[c, node[node % 3 == c // 3], c % 3] = 1.0
    return jnp.asarray(seeds, dtype)


def _decompress(out: Float[Array, "9 N 3"]):
    """Recover the three block diagonals from the 9 compressed products.

    ``out[c, i, b] = sum_j J[(i, b), (j, c % 3)]`` over the j in {i-1, i, i+1}
    with ``j % 3 == c // 3``: exactly one such j, so each entry is one term.
    """
    n = out.shape[1]
    i = jnp.arange(n)
    comp = jnp.arange(3)

    def blocks(j_of_i, rows):
        colour = 3 * (j_of_i[:, None] % 3) + comp[None, :]  # (rows, 3): colour of column (j, a)
        # block[r, b, a] = out[colour[r, a], rows[r], b]
        return out[colour[:, None, :], rows[:, None, None], comp[None, :, None]]

    diag = blocks(i, i)
    lower = blocks(i[:-1], i[1:])  # d acc_{i+1} / d x_i
    upper = blocks(i[1:], i[:-1])  # d acc_i / d x_{i+1}
    return diag, lower, upper


@jax.jit
def jacobian_blocks(system: TetherSystem, positions: Float[Array, "N 3"]) -> BlockJacobian:
    """The Jacobian at rest at ``positions`` from 18 compressed JVPs (exact)."""
    n = positions.shape[0]
    x0 = equilibrium_state(positions)
    seeds = _colour_seeds(n, positions.dtype).reshape(9, 3 * n)
    zeros = jnp.zeros_like(seeds)
    tangents = jnp.concatenate(
        [jnp.concatenate([seeds, zeros], axis=1), jnp.concatenate([zeros, seeds], axis=1)], axis=0
    )
    f = lambda x: flat_vector_field(x, system)
    products = jax.vmap(lambda t: jax.jvp(f, (x0,), (t,))[1])(tangents)  # (18, 6N)
    acc = products[:, 3 * n :].reshape(18, n, 3)
    kp = _decompress(acc[:9])
    kv = _decompress(acc[9:])
    return BlockJacobian(*kp, *kv)


# ---------------------------------------------------------------- eigen-solution
#: The balancing frequency, in units of the frame's rotation rate (see :func:`balancing`).
BALANCE_FREQUENCY = 4.0


def balancing(masses, frequency) -> np.ndarray:
    """Diagonal similarity D for the eigen-solve: D J D^-1 has the same eigenvalues.

    In SI units J is badly scaled: K_p ~ 0.1 1/s^2 against eigenvalues
    ~ 1e-5 1/s, and node masses span three decades (the counterweight). With
    ``D = diag(frequency sqrt(m), sqrt(m))`` on (positions, velocities) the
    undamped part becomes ``[[0, W I], [M^-1/2 K M^-1/2 / W, G]]``: symmetric
    stiffness, skew Coriolis, no mass ratio, so the slow eigenvalues (those
    near ``frequency``) are well conditioned. Eigenvalues are unchanged.
    """
    sm = np.repeat(np.sqrt(np.asarray(masses, float)), 3)
    return np.concatenate([frequency * sm, sm])


#: The accuracy, as a fraction of the frame's rotation rate Omega, to which the modal analysis
#: must know the eigenvalues nearest zero (see :func:`check_resolvable`).
RESOLUTION = 1e-4


def check_resolvable(jac: scipy.sparse.csr_matrix, balance, omega: float, damped: bool) -> float:
    """Raise :class:`ModalError` if float64 cannot resolve the slow modes of ``jac``; else the ratio.

    The criterion (independent of the eigen-solver and of the LAPACK build): any
    backward-stable eigen-solve of the balanced matrix ``J~ = D J D^-1`` (the
    one the solve sees, :func:`balancing`) returns eigenvalues with errors of
    order ``eps ||J~||`` (``||.||``: the largest absolute row sum). The slow
    modes live on the frame's time scale ``Omega``; they are resolved only if
    ``eps ||J~|| <= RESOLUTION * Omega``, i.e. ``||J~|| / Omega <= RESOLUTION / eps``
    (about 4.5e11). Undamped tethers stay far below (about 2e7 at n = 1000);
    Kelvin-Voigt damping adds rates ``~ damping_time * k / m`` and crosses the
    limit near damping_time = 1e10 s at n = 50 (a tether overdamped in every
    mode). Above the limit whether an eigenvalue is oscillatory cannot be told
    from rounding, so the analysis fails with this reason rather than report
    whatever the eigen-solver returns. Below it an overdamped tether reports
    its modes with no oscillation: fewer (or no) modes and a :class:`ModalWarning`.

    Returns:
        ``||J~|| / Omega``.
    """
    jb = scipy.sparse.diags(balance) @ jac @ scipy.sparse.diags(1.0 / balance)
    norm = float(abs(jb).sum(axis=1).max())
    ratio = norm / omega
    limit = RESOLUTION / np.finfo(float).eps
    if not ratio <= limit:
        why = (
            ": the Kelvin-Voigt damping rates dominate the state matrix (damping far beyond the modal "
            "time scales, every mode overdamped): reduce damping_time"
            if damped
            else ""
        )
        raise ModalError(
            f"the eigen-solve cannot resolve the slow modes in float64: the balanced state matrix has "
            f"norm {norm:.3g} 1/s, {ratio:.3g} times the frame's rotation rate {omega:.3g} 1/s, beyond "
            f"the limit {limit:.3g} (eigenvalues known only to eps * norm = {np.finfo(float).eps * norm:.3g} "
            f"1/s, more than {RESOLUTION:g} Omega){why}"
        )
    return ratio


def _eigs_nearest_zero(jac: scipy.sparse.csr_matrix, k: int, balance=None):
    """The k eigenpairs of ``jac`` nearest zero by ARPACK shift-invert.

    With ``balance`` (a vector d), the solve runs on D J D^-1 and the returned
    right eigenvectors are those of J.
    """
    n = jac.shape[0]
    if balance is not None:
        jac = scipy.sparse.diags(balance) @ jac @ scipy.sparse.diags(1.0 / balance)
    try:
        if k >= n - 1:  # ARPACK needs k < n - 1: tiny systems go dense
            lam, vec = scipy.linalg.eig(jac.toarray())
            order = np.argsort(np.abs(lam))[:k]
            lam, vec = lam[order], vec[:, order]
        else:
            v0 = np.ones(n) / np.sqrt(n)
            lam, vec = scipy.sparse.linalg.eigs(jac.tocsc(), k=k, sigma=0.0, which="LM", v0=v0, tol=0.0)
    except (RuntimeError, ValueError, np.linalg.LinAlgError, scipy.sparse.linalg.ArpackError) as err:
        # ArpackNoConvergence is an ArpackError; a singular J fails splu ("failed to factorize").
        raise ModalError(
            f"the eigen-solve for the {k} eigenvalues nearest zero failed ({type(err).__name__}: "
            f"{' '.join(str(err).split())[:200]}): the linearisation is singular or too badly scaled "
            "(a zero-stiffness spring, or damping far beyond the modal time scales)"
        ) from None
    if balance is not None:
        vec = vec / balance[:, None]
    return lam, vec


def _left_vectors(jac: scipy.sparse.csr_matrix, lam: np.ndarray, balance=None) -> np.ndarray:
    """Left eigenvectors w (J^T w = lambda w) by two steps of inverse iteration."""
    n = jac.shape[0]
    if balance is not None:
        jac = scipy.sparse.diags(balance) @ jac @ scipy.sparse.diags(1.0 / balance)
    jt = jac.T.tocsc().astype(complex)
    eye = scipy.sparse.identity(n, dtype=complex, format="csc")
    rng = np.random.default_rng(0)
    out = np.empty((n, lam.size), complex)
    for m, lm in enumerate(lam):
        # A shift a hair off the eigenvalue keeps the factorisation regular.
        shift = lm * (1.0 + 1e-12) + 1e-300
        lu = scipy.sparse.linalg.splu((jt - shift * eye).tocsc())
        w = rng.standard_normal(n) + 1j * rng.standard_normal(n)
        for _ in range(2):
            w = lu.solve(w)
            w /= np.linalg.norm(w)
        out[:, m] = w
    if balance is not None:
        out = out * balance[:, None]  # w^T J = lambda w^T for w = D w~
    return out


def _select_oscillatory(lam, vec, n_modes, osc_rtol=1e-8):
    """Eigenpairs with Im > 0 (one of each conjugate pair), longest period first."""
    keep = lam.imag > osc_rtol * np.abs(lam)
    lam, vec = lam[keep], vec[:, keep]
    order = np.argsort(lam.imag)
    return lam[order][:n_modes], vec[:, order][:, :n_modes]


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
        lam_all, vec_all = _eigs_nearest_zero(jac, min(2 * n_modes + 8, jac.shape[0] - 2), bal)
    lam, vec = _select_oscillatory(lam_all, vec_all, n_modes)
    if lam.size < n_modes and not dense:
        lam_all, vec_all = _eigs_nearest_zero(jac, min(4 * n_modes + 20, jac.shape[0] - 2), bal)
        lam, vec = _select_oscillatory(lam_all, vec_all, n_modes)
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


# ---------------------------------------------------------------- differentiable periods
def _eig_callback(n_modes, masses, omega, kp_d, kp_l, kp_u, kv_d, kv_l, kv_u):
    jac = BlockJacobian(*(np.asarray(a) for a in (kp_d, kp_l, kp_u, kv_d, kv_l, kv_u))).to_scipy()
    bal = balancing(masses, BALANCE_FREQUENCY * float(omega))
    lam, vec = _eigs_nearest_zero(jac, min(2 * n_modes + 8, jac.shape[0] - 2), bal)
    lam, vec = _select_oscillatory(lam, vec, n_modes)
    if lam.size < n_modes:
        raise RuntimeError(f"mode_periods: only {lam.size} oscillatory modes found, asked for {n_modes}")
    w = _left_vectors(jac, lam, bal)
    return lam, vec.T, w.T


def _eigenpairs(blocks: BlockJacobian, system: TetherSystem, n_modes: int):
    n = blocks.n_nodes
    shapes = (
        jax.ShapeDtypeStruct((n_modes,), jnp.complex128),
        jax.ShapeDtypeStruct((n_modes, 6 * n), jnp.complex128),
        jax.ShapeDtypeStruct((n_modes, 6 * n), jnp.complex128),
    )
    leaves = (
        system.masses,
        system.earth.omega,
        blocks.kp_diag,
        blocks.kp_lower,
        blocks.kp_upper,
        blocks.kv_diag,
        blocks.kv_lower,
        blocks.kv_upper,
    )
    return jax.pure_callback(
        functools.partial(_eig_callback, n_modes), shapes, *leaves, vmap_method="sequential"
    )


def _linearisation_point(params: TetherParams, latitude_deg):
    eq = solve_equilibrium(params, latitude_deg, throw=False)
    return eq.system(params).without_tides(), eq.positions


@functools.partial(jax.custom_jvp, nondiff_argnums=(2,))
def _eigenvalues(params: TetherParams, latitude_deg, n_modes: int):
    system, positions = _linearisation_point(params, latitude_deg)
    lam, _, _ = _eigenpairs(jacobian_blocks(system, positions), system, n_modes)
    return lam


@_eigenvalues.defjvp
def _eigenvalues_jvp(n_modes, primals, tangents):
    params, latitude_deg = primals
    system, positions = _linearisation_point(params, latitude_deg)
    lam, v, w = _eigenpairs(jacobian_blocks(system, positions), system, n_modes)
    v = jax.lax.stop_gradient(v)
    w = jax.lax.stop_gradient(w)

    def jv(p, lat, vr):
        # J(theta) v_r for a fixed real vector v_r: one JVP of the vector field.
        sys_, pos = _linearisation_point(p, lat)
        f = lambda x: flat_vector_field(x, sys_)
        return jax.jvp(f, (equilibrium_state(pos),), (vr,))[1]

    def djv(vr):
        return jax.jvp(lambda p, lat: jv(p, lat, vr), primals, tangents)[1]

    vecs = jnp.concatenate([v.real, v.imag], axis=0)  # (2 m, 6N)
    dj = jax.vmap(djv)(vecs)
    dj_v = dj[:n_modes] + 1j * dj[n_modes:]
    dlam = jnp.sum(w * dj_v, axis=1) / jnp.sum(w * v, axis=1)
    return lam, dlam


def mode_periods(params: TetherParams, latitude_deg, n_modes: int = 7) -> Float[Array, " n_modes"]:
    """Periods (h) of the ``n_modes`` slowest oscillatory modes, longest first.

    Differentiable (forward and reverse mode) with respect to every float leaf
    of ``params`` and ``latitude_deg``, through the equilibrium, by
    first-order eigenvalue perturbation (simple eigenvalues assumed).
    Jit-able: the eigen-solve is a host callback. An infeasible equilibrium
    raises (its physical reason for concrete inputs, an ``eqx.error_if`` under ``jit``).
    """
    check_int("n_modes", n_modes, 1, min(MAX_MODES, 3 * (params.n_segments + 1) - 1))
    check_range("latitude_deg", latitude_deg, -90.0, 90.0, "deg")
    lat = jnp.asarray(latitude_deg, jnp.float64)
    # The linearisation point must be a feasible equilibrium (checked without a gradient).
    eq = solve_equilibrium(jax.lax.stop_gradient(params), jax.lax.stop_gradient(lat), throw=False)
    ensure_feasible(params, eq, "mode_periods")
    lam = _eigenvalues(params, lat, n_modes)
    return eq.status.error_if(2 * jnp.pi / jnp.imag(lam) / SECONDS_PER_HOUR, ~eq.feasible)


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
