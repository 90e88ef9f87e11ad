"""Uniform-stress equilibrium, droop angle and maximum latitude (MODEL.md section 4).

Formulation (a reduced one, chosen over the full 3(n+1) Newton system):
every spring is at the design stress, so once the direction of spring 1 is
known the whole chain follows node by node in closed form. At tether node i
the balance ``T_{i+1} = T_i - m_i g_i`` (g the static specific force) with
``m_i = density l_i (A_i + A_{i+1}) / 2`` and ``|T_{i+1}| = sigma0 A_{i+1}`` is a
quadratic in ``A_{i+1}`` with exactly one positive root; node i+1 then sits at
``r_i + L_{i+1} (1 + sigma0/E) T_{i+1}/|T_{i+1}|``. What is left are the three
conditions at the counterweight: ``m_c g_c = T_{n+1}``. Their magnitude fixes
``m_c = sigma0 A_{n+1} / |g_c|`` and their direction fixes the launch angle of
spring 1. By symmetry the tether lies in the anchor's meridian plane, so that
is one scalar root-find (optimistix Newton, implicit adjoint) of a smooth,
monotone function, instead of a 3(n+1) dense Newton system: the same
equations, solved exactly, in one ``lax.scan`` per iteration. The full nodal
force residual is still evaluated from :mod:`tether_jax.physics.forces` and reported.

Feasibility is physics, not a solver code: every solve returns an
:class:`EquilibriumStatus` (a value, so it works under ``jit``/``vmap``),
computed inside the compiled solve from checks that need no gradient. An
equilibrium is feasible only if the root find converged, the tether can reach
the GEO radius, n segments can carry the taper, every area and mass is
positive and finite, the droop lies in [0, 90 deg - |theta0|], the
counterweight pulls outward along the last spring, and the full nodal force
residual is below ``residual_tol`` (default 1e-6) of the anchor tension.
With ``throw=True`` a failed status becomes one exception whose one-line
message gives the physical reason, computed in Python from the values
(:func:`infeasibility_error`).

Perturbations (MODEL.md 9): J2 enters through ``forces.specific_force`` (it is
axisymmetric and north-south symmetric, so the meridian plane stays a plane
of symmetry and one angle still closes the chain); tides (``params.tides``)
are ignored here: they are a time-dependent forcing, not part of the static
balance.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._base.validate import check_range, is_concrete
from ..physics.params import TetherParams
from .chain import (
    RESIDUAL_TOL,
    Equilibrium,
    EquilibriumStatus,
    build_equilibrium,
    closure_mismatch,
    guard_tangents,
    hemisphere_of,
    tide_free,
)
from .feasibility import infeasibility_error

__all__ = ["solve_equilibrium"]


@eqx.filter_jit
def _solve(params: TetherParams, latitude_deg, rtol, atol, max_steps, residual_tol):
    lat = jnp.deg2rad(latitude_deg)
    hemi = hemisphere_of(lat)

    def fn(droop, args):
        p, la = args
        # In terms of the droop angle (rad), mirrored so that the residual
        # increases with the droop in either hemisphere.
        return -hemisphere_of(la) * closure_mismatch(p, la, -hemisphere_of(la) * droop)

    # The closure residual is smooth and monotone in the droop angle (Fig. 6).
    # A coarse bisection over [-margin, tangent + margin] finds the basin for
    # any stress and latitude; Newton then converges quadratically, and only
    # the Newton solve is differentiated (implicit adjoint).
    tangent = 0.5 * jnp.pi - jnp.abs(lat)
    margin = 0.2
    coarse = optx.root_find(
        fn,
        optx.Bisection(rtol=0.0, atol=1e-4, flip=False),
        jax.lax.stop_gradient(0.5 * tangent),
        jax.lax.stop_gradient((params, lat)),
        options=dict(lower=-margin, upper=jax.lax.stop_gradient(tangent) + margin),
        max_steps=64,
        throw=False,
    )
    sol = optx.root_find(
        fn,
        optx.Newton(rtol=rtol, atol=atol),
        jax.lax.stop_gradient(coarse.value),
        (params, lat),
        max_steps=max_steps,
        throw=False,
    )
    # Beyond the maximum latitude the closure is still negative with spring 1
    # along the ground (the tangency): the root lies under the ground.
    beyond = fn(jax.lax.stop_gradient(tangent), jax.lax.stop_gradient((params, lat))) < 0
    eq = build_equilibrium(
        params,
        latitude_deg,
        lat,
        -hemi * sol.value,
        result=sol.result,
        iterations=sol.stats["num_steps"],
        beyond=beyond,
        solved=sol.result == optx.RESULTS.successful,
        unsolved=EquilibriumStatus.not_converged,
        residual_tol=residual_tol,
        droop_range=True,
    )
    # No equilibrium, no derivative: NaN tangents where it is not feasible (throw or not).
    return guard_tangents(eq, eq.feasible, (params, latitude_deg))


def solve_equilibrium(
    params: TetherParams,
    latitude_deg,
    *,
    rtol: float = 1e-12,
    atol: float = 1e-14,
    max_steps: int = 64,
    residual_tol: float = RESIDUAL_TOL,
    throw: bool = True,
) -> Equilibrium:
    """Uniform-stress equilibrium of a tether anchored at ``latitude_deg``.

    Jit-able, vmap-able over the latitude (and any parameter leaf), and
    differentiable with respect to every float leaf of ``params`` and the
    latitude by implicit differentiation of the root find (the physical
    checks carry no gradient).

    Args:
        params: the tether.
        latitude_deg: anchor latitude in [-90, 90] (deg); negative is south.
        rtol, atol: Newton tolerances on the launch angle (rad).
        max_steps: Newton step limit.
        residual_tol: the largest nodal force imbalance of a feasible
            equilibrium, as a fraction of the anchor tension sigma0 A_1.
        throw: raise unless the equilibrium is feasible. With concrete inputs
            the error is a Python exception whose message gives the physical
            reason (:func:`infeasibility_error`); under ``jit``/``vmap`` it is
            an ``eqx.error_if`` runtime error with the status's message.
            Sweeps should pass ``throw=False`` and read ``feasible`` and
            ``status``: failed cases are values and never stop a batch.

    Raises:
        ValueError: latitude outside [-90, 90] or not finite (before compiling).
        LatitudeError: beyond the maximum latitude (the tether would pass under the ground).
        NoEquilibriumError: no physical equilibrium exists (the message says why).
        EquilibriumError: the root find did not converge.
    """
    check_range("latitude_deg", latitude_deg, -90.0, 90.0, "deg")
    if not (isinstance(residual_tol, (int, float)) and 0 < residual_tol < 1):
        raise ValueError(f"residual_tol = {residual_tol!r} is invalid: valid range is (0, 1)")
    lat = jnp.asarray(latitude_deg, dtype=jnp.float64)
    eq = _solve(tide_free(params), lat, rtol, atol, max_steps, float(residual_tol))
    if not throw:
        return eq
    if is_concrete(eq.droop_angle_deg):
        ok = np.asarray(eq.feasible)
        if np.all(ok):
            return eq
        first = int(np.argmax(~ok.ravel()))
        one = (
            eq
            if ok.ndim == 0
            else jax.tree_util.tree_map(lambda x: x.reshape(-1, *x.shape[ok.ndim :])[first], eq)
        )
        raise infeasibility_error(params, one, residual_tol=residual_tol)
    # Traced: attach the check to every output leaf, so that whichever one the
    # caller uses carries it (an unused error_if would be removed).
    return eq.status.error_if(eq, ~eq.feasible)
