"""The eigen-solution of the linearised tether: balancing, the float64 check, ARPACK, left vectors.

The eigenvalues nearest zero (the slow modes) come from ARPACK shift-invert
(``scipy.sparse.linalg.eigs`` with ``sigma = 0``) on the sparse 6N x 6N
Jacobian, balanced first (:func:`balancing`); :func:`check_resolvable` refuses a
Jacobian whose slow eigenvalues float64 cannot resolve, and a failed
factorisation or ARPACK run is a :class:`ModalError` with the reason.
:func:`left_vectors` gives the left eigenvectors that the differentiable
periods (:mod:`tether_jax.modal.periods`) need.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

__all__ = ["ModalError", "ModalWarning"]


class ModalError(RuntimeError):
    """The eigen-solve of the linearised tether failed; the message says why."""


class ModalWarning(UserWarning):
    """Fewer oscillatory modes were found than were asked for."""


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


def eigs_nearest_zero(jac: scipy.sparse.csr_matrix, k: int, balance=None):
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


def left_vectors(jac: scipy.sparse.csr_matrix, lam: np.ndarray, balance=None) -> np.ndarray:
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


def select_oscillatory(lam, vec, n_modes, osc_rtol=1e-8):
    """Eigenpairs with Im > 0 (one of each conjugate pair), longest period first."""
    keep = lam.imag > osc_rtol * np.abs(lam)
    lam, vec = lam[keep], vec[:, keep]
    order = np.argsort(lam.imag)
    return lam[order][:n_modes], vec[:, order][:, :n_modes]
