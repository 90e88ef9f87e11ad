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
force residual is still evaluated from :mod:`tether_jax.forces` and reported.

Perturbations (MODEL.md 9): J2 enters through ``forces.specific_force`` (it is
axisymmetric and north-south symmetric, so the meridian plane stays a plane
of symmetry and one angle still closes the chain); tides (``params.tides``)
are ignored here: they are a time-dependent forcing, not part of the static
balance.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from . import forces
from ._validate import check_range, is_concrete
from .dynamics import TetherSystem, static_residual
from .params import TetherParams

__all__ = [
    "Equilibrium",
    "EquilibriumError",
    "LatitudeError",
    "solve_equilibrium",
    "max_latitude",
    "closure_residual",
]


class EquilibriumError(RuntimeError):
    """The equilibrium solver did not converge."""


class LatitudeError(ValueError):
    """The requested anchor latitude is beyond the reachable maximum."""


class Equilibrium(eqx.Module):
    """A uniform-stress equilibrium in the rotating frame (SI units).

    Attributes:
        latitude_deg: anchor latitude theta0 (deg).
        anchor: anchor position r_0 (m).
        positions: (n + 1, 3) node positions; the last is the counterweight (m).
        areas: (n + 1,) boundary areas A_1..A_{n+1} (m^2).
        node_masses: (n,) tether node masses m_1..m_n (kg).
        counterweight_mass: m_c (kg).
        stiffness: (n + 1,) spring stiffnesses K_j = E A_j / L_j (N/m).
        rest_lengths: (n + 1,) unstrained spring lengths L_j (m).
        droop_angle_deg: alpha_1, angle of spring 1 below the equatorial
            plane, positive toward the equator (deg).
        launch_angle: in-plane direction angle of spring 1 above the
            equatorial plane, atan2(z, x) of its direction (rad).
        feasible: alpha_1 <= 90 deg - |theta0| (the tether clears the ground).
        max_force_residual: largest nodal force imbalance of the full
            3(n+1) system, divided by the anchor tension sigma0 A_1.
        closure_residual: the counterweight direction mismatch (rad).
        iterations: Newton steps taken.
        result: optimistix result code.
    """

    latitude_deg: Float[Array, ""]
    anchor: Float[Array, "3"]
    positions: Float[Array, "N 3"]
    areas: Float[Array, " N"]
    node_masses: Float[Array, " n"]
    counterweight_mass: Float[Array, ""]
    stiffness: Float[Array, " N"]
    rest_lengths: Float[Array, " N"]
    droop_angle_deg: Float[Array, ""]
    launch_angle: Float[Array, ""]
    feasible: Bool[Array, ""]
    max_force_residual: Float[Array, ""]
    closure_residual: Float[Array, ""]
    iterations: Int[Array, ""]
    result: optx.RESULTS

    @property
    def masses(self) -> Float[Array, " N"]:
        """Masses of all moving nodes, counterweight last (kg)."""
        return jnp.concatenate([self.node_masses, self.counterweight_mass[..., None]], axis=-1)

    @property
    def tether_mass(self) -> Float[Array, ""]:
        return jnp.sum(self.node_masses, axis=-1)

    @property
    def mass_ratio(self) -> Float[Array, ""]:
        """Counterweight mass over tether mass."""
        return self.counterweight_mass / self.tether_mass

    @property
    def n_segments(self) -> int:
        return self.node_masses.shape[-1]

    def system(self, params: TetherParams) -> TetherSystem:
        """The vector-field parameters at this equilibrium (damping C_j = eta K_j; the tides of ``params``)."""
        return TetherSystem(
            anchor=self.anchor,
            masses=self.masses,
            stiffness=self.stiffness,
            rest_lengths=self.rest_lengths,
            damping=params.damping_time * self.stiffness,
            earth=params.earth,
            tides=params.tides,
        )


def _anchor(params: TetherParams, latitude_rad):
    R = params.earth.radius
    return R * jnp.stack([jnp.cos(latitude_rad), jnp.zeros_like(latitude_rad), jnp.sin(latitude_rad)])


def _march(params: TetherParams, latitude_rad, launch_angle):
    """Build the chain from the anchor for a given spring-1 direction.

    Returns (anchor, positions (n+1, 3), areas (n+1,), node masses (n,), T_{n+1}).
    """
    sigma = params.design_stress
    stretch = 1.0 + params.strain
    seg = params.segment_lengths
    rest = params.spring_rest_lengths
    rho = params.density
    earth = params.earth

    r0 = _anchor(params, latitude_rad)
    e1 = jnp.stack([jnp.cos(launch_angle), jnp.zeros_like(launch_angle), jnp.sin(launch_angle)])
    a1 = params.anchor_area
    t1 = sigma * a1 * e1
    r1 = r0 + rest[0] * stretch * e1

    def step(carry, xs):
        r, area, tension = carry
        l_i, rest_next = xs
        g = forces.specific_force(r, earth)
        a = tension - 0.5 * rho * l_i * area * g
        b = 0.5 * rho * l_i * g
        # |a - b A|^2 = (sigma A)^2, i.e. qa A^2 + qb A + qc = 0 with qa < 0 < qc:
        # one positive root, taken in the cancellation-free form.
        qa = jnp.dot(b, b) - sigma**2
        qb = -2.0 * jnp.dot(a, b)
        qc = jnp.dot(a, a)
        s = jnp.sqrt(qb**2 - 4.0 * qa * qc)
        area_next = jnp.where(qb >= 0, (qb + s) / (-2.0 * qa), 2.0 * qc / (s - qb))
        tension_next = a - b * area_next
        mass = 0.5 * rho * l_i * (area + area_next)
        unit = tension_next / (sigma * area_next)
        r_next = r + rest_next * stretch * unit
        return (r_next, area_next, tension_next), (r, area_next, mass)

    (r_top, _, t_top), (r_nodes, areas_rest, masses) = jax.lax.scan(step, (r1, a1, t1), (seg, rest[1:]))
    positions = jnp.concatenate([r_nodes, r_top[None]], axis=0)
    areas = jnp.concatenate([a1[None], areas_rest])
    return r0, positions, areas, masses, t_top


def _closure(params, latitude_rad, launch_angle):
    """Signed angle between the last spring and the counterweight's specific force."""
    _, positions, _, _, t_top = _march(params, latitude_rad, launch_angle)
    g = forces.specific_force(positions[-1], params.earth)
    t = t_top / forces.safe_norm(t_top)
    g = g / forces.safe_norm(g)
    # In-plane (y) component of t x g; zero when the counterweight is balanced.
    return t[2] * g[0] - t[0] * g[2]


def closure_residual(params: TetherParams, latitude_deg, launch_angle) -> Float[Array, ""]:
    """Counterweight balance mismatch (rad) for a trial spring-1 direction (rad)."""
    return _closure(params, jnp.deg2rad(latitude_deg), launch_angle)


def _hemisphere(latitude_rad):
    return jnp.where(latitude_rad < 0, -1.0, 1.0)


def _droop_deg(latitude_rad, launch_angle):
    return jnp.rad2deg(-_hemisphere(latitude_rad) * launch_angle)


@eqx.filter_jit
def _solve(params: TetherParams, latitude_deg, rtol, atol, max_steps):
    lat = jnp.deg2rad(latitude_deg)
    hemi = _hemisphere(lat)

    def fn(droop, args):
        p, la = args
        # In terms of the droop angle (rad), mirrored so that the residual
        # increases with the droop in either hemisphere.
        return -_hemisphere(la) * _closure(p, la, -_hemisphere(la) * droop)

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
    phi = -hemi * sol.value
    r0, positions, areas, masses, _ = _march(params, lat, phi)
    rest = params.spring_rest_lengths
    g_top = forces.specific_force(positions[-1], params.earth)
    m_c = params.design_stress * areas[-1] / forces.safe_norm(g_top)
    stiffness = params.youngs_modulus * areas / rest
    droop = _droop_deg(lat, phi)
    # Every feasible droop lies in [0, 90 - |theta0|] deg, inside the bisection
    # bracket; a Newton root outside it (the closure is periodic in the angle)
    # means there is no equilibrium that clears the ground.
    feasible = (
        (sol.result == optx.RESULTS.successful) & (droop >= -1e-9) & (droop <= 90.0 - jnp.abs(latitude_deg))
    )

    system = TetherSystem(
        anchor=r0,
        masses=jnp.concatenate([masses, m_c[None]]),
        stiffness=stiffness,
        rest_lengths=rest,
        damping=jnp.zeros_like(stiffness),
        earth=params.earth,
    )
    resid = jax.lax.stop_gradient(static_residual(system, positions))
    anchor_tension = jax.lax.stop_gradient(params.design_stress * params.anchor_area)
    max_resid = jnp.max(forces.safe_norm(resid)) / anchor_tension
    return Equilibrium(
        latitude_deg=jnp.asarray(latitude_deg),
        anchor=r0,
        positions=positions,
        areas=areas,
        node_masses=masses,
        counterweight_mass=m_c,
        stiffness=stiffness,
        rest_lengths=rest,
        droop_angle_deg=droop,
        launch_angle=phi,
        feasible=feasible,
        max_force_residual=max_resid,
        closure_residual=jax.lax.stop_gradient(_closure(params, lat, phi)),
        iterations=sol.stats["num_steps"],
        result=sol.result,
    )


def solve_equilibrium(
    params: TetherParams,
    latitude_deg,
    *,
    rtol: float = 1e-12,
    atol: float = 1e-14,
    max_steps: int = 64,
    throw: bool = True,
) -> Equilibrium:
    """Uniform-stress equilibrium of a tether anchored at ``latitude_deg``.

    Jit-able, vmap-able over the latitude (and any parameter leaf), and
    differentiable with respect to every float leaf of ``params`` and the
    latitude by implicit differentiation of the root find.

    Args:
        params: the tether.
        latitude_deg: anchor latitude in [-90, 90] (deg); negative is south.
        rtol, atol: Newton tolerances on the launch angle (rad).
        max_steps: Newton step limit.
        throw: raise when the solve fails or the latitude is unreachable. With
            concrete inputs the error is a Python exception naming the maximum
            latitude; under ``jit``/``vmap`` it is an ``eqx.error_if`` runtime
            error. Sweeps should pass ``throw=False`` and read ``result`` and
            ``feasible``.

    Raises:
        ValueError: latitude outside [-90, 90] or not finite (before compiling).
        LatitudeError: no equilibrium (the tether would pass under the ground).
        EquilibriumError: the root find did not converge.
    """
    check_range("latitude_deg", latitude_deg, -90.0, 90.0, "deg")
    lat = jnp.asarray(latitude_deg, dtype=jnp.float64)
    eq = _solve(_tide_free(params), lat, rtol, atol, max_steps)
    if not throw:
        return eq
    if is_concrete(eq.droop_angle_deg):
        feasible = np.asarray(eq.feasible)
        if np.all(feasible):
            return eq
        # Unreachable latitudes first: there the root find may also fail, and
        # the useful message is the maximum, not the solver's complaint.
        limit = float(max_latitude(params))
        beyond = ~feasible & (np.abs(np.asarray(lat)) >= limit - 1e-9)
        if np.any(beyond):
            raise LatitudeError(
                f"latitude_deg = {_first(lat, beyond)} is beyond the maximum reachable latitude "
                f"{limit:.4f} deg for these parameters (design_stress = "
                f"{float(params.design_stress):.6g} Pa): valid range is "
                f"[-{limit:.4f}, {limit:.4f}] deg"
            )
        bad = ~feasible
        raise EquilibriumError(
            f"equilibrium root find did not converge at latitude_deg="
            f"{_first(lat, bad)} after {int(np.max(eq.iterations))} Newton steps "
            f"(closure residual {float(np.max(np.abs(eq.closure_residual))):.3g} rad, "
            f"maximum latitude {limit:.4f} deg)"
        )
    # Traced: attach the checks to every output leaf, so that whichever one the
    # caller uses carries them (an unused error_if would be removed).
    failed = eq.result != optx.RESULTS.successful
    eq = eqx.error_if(
        eq, failed, "equilibrium root find did not converge (is the latitude beyond max_latitude(params)?)"
    )
    return eqx.error_if(
        eq,
        ~failed & ~eq.feasible,
        "latitude is beyond the maximum reachable latitude (see max_latitude(params))",
    )


def _tide_free(params: TetherParams) -> TetherParams:
    """``params`` without its tides: the static balance ignores them (and compiles once for both)."""
    return params if params.tides is None else dataclasses.replace(params, tides=None)


def _first(values, mask):
    v = np.asarray(values)
    m = np.asarray(mask)
    return float(v[m].flat[0]) if v.ndim else float(v)


@eqx.filter_jit
def _max_latitude(params: TetherParams, rtol, atol, max_steps):
    def fn(lat, p):
        # Tangency: spring 1 leaves along the ground toward the equator.
        return _closure(p, lat, -(0.5 * jnp.pi - lat))

    lo, hi = math.radians(0.01), math.radians(89.99)
    # The tangency mismatch is negative near the equator and positive near the
    # pole when a maximum latitude exists; without that sign change (a very
    # coarse tether at a very low stress) there is no root to report.
    f_lo = fn(jnp.asarray(lo), jax.lax.stop_gradient(params))
    f_hi = fn(jnp.asarray(hi), jax.lax.stop_gradient(params))
    bracketed = (f_lo < 0) & (f_hi > 0)
    sol = optx.root_find(
        fn,
        optx.Bisection(rtol=rtol, atol=atol, flip=False),
        jnp.asarray(0.5 * (lo + hi)),
        params,
        options=dict(lower=lo, upper=hi),
        max_steps=max_steps,
        throw=False,
    )
    ok = bracketed & (sol.result == optx.RESULTS.successful)
    return jnp.rad2deg(sol.value), ok


def max_latitude(
    params: TetherParams, *, rtol: float = 0.0, atol: float = 1e-13, max_steps: int = 256, throw: bool = True
) -> Float[Array, ""]:
    """Maximum reachable anchor latitude (deg) for these parameters.

    The root in latitude of the tangency condition alpha_1 = 90 deg - theta0
    (bisection on [0.01, 89.99] deg, then implicit differentiation), so it is
    differentiable with respect to every parameter. The southern limit is its
    negative. With ``throw=False`` a failure returns NaN.
    """
    value, ok = _max_latitude(_tide_free(params), rtol, atol, max_steps)
    if not throw:
        return jnp.where(ok, value, jnp.nan)
    if is_concrete(value):
        if not np.all(np.asarray(ok)):
            raise EquilibriumError(
                "max_latitude: the tangency condition has no root in [0.01, 89.99] deg "
                f"(design_stress = {float(params.design_stress):.6g} Pa, n_segments = "
                f"{params.n_segments}): the stress is too low for this discretisation"
            )
        return value
    return eqx.error_if(value, ~ok, "max_latitude: no tangency root in [0.01, 89.99] deg")
