"""Differentiable mode periods (MODEL.md section 5): :func:`mode_periods`.

The periods are differentiable through the equilibrium by first-order
eigenvalue perturbation, ``d lambda = w^T (dJ) v / (w^T v)`` with the left
eigenvector ``w``, where ``(dJ) v`` is a JVP of the Jacobian-vector product, so
no dense ``dJ`` exists. The eigen-solve itself is a host callback
(``jax.pure_callback``) of :mod:`tether_jax.modal.eigen`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._base.validate import check_int, check_range
from ..equilibrium.feasibility import ensure_feasible
from ..equilibrium.uniform import solve_equilibrium
from ..physics.dynamics import TetherSystem
from ..physics.params import TetherParams
from .analysis import MAX_MODES, SECONDS_PER_HOUR
from .eigen import BALANCE_FREQUENCY, balancing, eigs_nearest_zero, left_vectors, select_oscillatory
from .jacobian import BlockJacobian, equilibrium_state, flat_vector_field, jacobian_blocks

__all__ = ["mode_periods"]


def _eig_callback(n_modes, masses, omega, kp_d, kp_l, kp_u, kv_d, kv_l, kv_u):
    jac = BlockJacobian(*(np.asarray(a) for a in (kp_d, kp_l, kp_u, kv_d, kv_l, kv_u))).to_scipy()
    bal = balancing(masses, BALANCE_FREQUENCY * float(omega))
    lam, vec = eigs_nearest_zero(jac, min(2 * n_modes + 8, jac.shape[0] - 2), bal)
    lam, vec = select_oscillatory(lam, vec, n_modes)
    if lam.size < n_modes:
        raise RuntimeError(f"mode_periods: only {lam.size} oscillatory modes found, asked for {n_modes}")
    w = left_vectors(jac, lam, bal)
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
