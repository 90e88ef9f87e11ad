"""The uniform-stress chain (MODEL.md section 4): the equilibrium, its status and errors.

Every spring is at the design stress, so once the direction of spring 1 is
known the whole chain follows node by node in closed form (marching
from the anchor); :func:`closure_mismatch` is the counterweight's direction
mismatch that the solve (:mod:`tether_jax.equilibrium.uniform`) and the maximum
latitude (:mod:`tether_jax.equilibrium.feasibility`) drive to zero, and
:func:`build_equilibrium` builds the :class:`Equilibrium` of a launch angle with
its physical :class:`EquilibriumStatus`, computed from checks that need no
gradient (see :mod:`tether_jax.equilibrium.uniform` for the list).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from ..physics import forces
from ..physics.dynamics import TetherSystem, static_residual
from ..physics.params import TetherParams

__all__ = [
    "RESIDUAL_TOL",
    "Equilibrium",
    "EquilibriumError",
    "EquilibriumStatus",
    "LatitudeError",
    "NoEquilibriumError",
    "closure_residual",
]

#: of the anchor tension sigma0 A_1 (the paper's case gives 5e-12).
RESIDUAL_TOL = 1e-6


class EquilibriumError(RuntimeError):
    """No valid equilibrium was computed. Raised as this class: the root find did not converge."""


class NoEquilibriumError(EquilibriumError, ValueError):
    """No physical uniform-stress equilibrium exists for these inputs; the message says why.

    A ``ValueError`` too: the inputs, not the solver, are at fault.
    """


class LatitudeError(NoEquilibriumError):
    """The requested anchor latitude is beyond the reachable maximum (a ``ValueError``)."""


class EquilibriumStatus(eqx.Enumeration):
    """Why an equilibrium is or is not feasible: a value under ``jit``/``vmap``.

    In order of precedence (the first that applies is reported).
    """

    feasible = ""
    top_below_geo = "the tether cannot reach the GEO radius (R_E + L (1 + sigma0/E) <= r_GEO): no counterweight can hold it"
    too_few_segments = (
        "too few segments for this stress: half a segment near the anchor weighs more per unit area "
        "than the design stress carries (0.5 rho (L/n) |g| >= sigma0), so no positive area balances node 1"
    )
    not_finite = "the equilibrium is not finite (an area, mass or position overflowed float64)"
    beyond_max_latitude = (
        "latitude is beyond the maximum reachable latitude (see max_latitude(params)): "
        "the tether would pass under the ground"
    )
    not_physical = (
        "the equilibrium is not physical: an area or mass is not positive, the droop angle is outside "
        "[0, 90 - |latitude|] deg, or the counterweight does not pull outward along the last spring"
    )
    force_residual = "the nodal force residual exceeds residual_tol times the anchor tension"
    not_converged = "equilibrium root find did not converge"
    no_tangency = "max_latitude: the tangency condition has no root in [0.01, 89.99] deg"


def tether_system(eq, params: TetherParams) -> TetherSystem:
    """The vector-field parameters of an equilibrium (uniform-stress or any taper): its anchor,
    masses, stiffnesses and rest lengths; damping C_j = eta K_j, the Earth and the tides of ``params``."""
    return TetherSystem(
        anchor=eq.anchor,
        masses=eq.masses,
        stiffness=eq.stiffness,
        rest_lengths=eq.rest_lengths,
        damping=params.damping_time * eq.stiffness,
        earth=params.earth,
        tides=params.tides,
    )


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
        feasible: ``status == EquilibriumStatus.feasible``: the root find
            converged and every physical check holds (module docstring).
        max_force_residual: largest nodal force imbalance of the full
            3(n+1) system, divided by the anchor tension sigma0 A_1.
        closure_residual: the counterweight direction mismatch (rad).
        iterations: Newton steps taken.
        result: optimistix result code (the root find only).
        status: :class:`EquilibriumStatus`, the physical verdict.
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
    status: EquilibriumStatus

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
        return tether_system(self, params)


def anchor_point(params: TetherParams, latitude_rad):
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

    r0 = anchor_point(params, latitude_rad)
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


def direction_mismatch(t_top, g_top):
    """In-plane (y) component of t x g for the unit last-spring and specific-force directions."""
    t = t_top / forces.safe_norm(t_top)
    g = g_top / forces.safe_norm(g_top)
    return t[2] * g[0] - t[0] * g[2]


def closure_mismatch(params, latitude_rad, launch_angle):
    """Signed angle between the last spring and the counterweight's specific force."""
    _, positions, _, _, t_top = _march(params, latitude_rad, launch_angle)
    # Zero when the counterweight is balanced (or, unphysically, pushed: see _status).
    return direction_mismatch(t_top, forces.specific_force(positions[-1], params.earth))


def closure_residual(params: TetherParams, latitude_deg, launch_angle) -> Float[Array, ""]:
    """Counterweight balance mismatch (rad) for a trial spring-1 direction (rad)."""
    return closure_mismatch(params, jnp.deg2rad(latitude_deg), launch_angle)


def hemisphere_of(latitude_rad):
    return jnp.where(latitude_rad < 0, -1.0, 1.0)


def _droop_deg(latitude_rad, launch_angle):
    return jnp.rad2deg(-hemisphere_of(latitude_rad) * launch_angle)


def _params_checks(params: TetherParams, latitude_rad):
    """(top_below_geo, too_few_segments): the two conditions that depend on the inputs alone.

    The tether's top is at most R_E + L (1 + sigma0/E) from the Earth's centre;
    below r_GEO the specific force there points inward at every latitude, so no
    counterweight can pull outward. Node 1's balance is a quadratic in A_2 with
    a positive root only if half a segment's weight per unit area,
    0.5 rho l |g|, is below sigma0; |g| is largest at the anchor.
    """
    earth = params.earth
    reach = earth.radius + params.length * (1.0 + params.strain)
    g0 = forces.safe_norm(forces.specific_force(anchor_point(params, latitude_rad), earth))
    half_weight = 0.5 * params.density * (params.length / params.n_segments) * g0
    return reach <= earth.geo_radius, half_weight >= params.design_stress


def build_equilibrium(
    params, latitude_deg, lat, phi, *, result, iterations, beyond, solved, unsolved, residual_tol, droop_range
):
    """The Equilibrium for launch angle ``phi`` at latitude ``lat`` (rad), with its physical status.

    ``beyond``: the latitude is known to be past the maximum; ``solved``: the
    root find succeeded (else the status is ``unsolved``); ``droop_range``:
    check 0 <= alpha_1 <= 90 deg - |theta0|.
    """
    r0, positions, areas, masses, t_top = _march(params, lat, phi)
    rest = params.spring_rest_lengths
    g_top = forces.specific_force(positions[-1], params.earth)
    m_c = params.design_stress * areas[-1] / forces.safe_norm(g_top)
    stiffness = params.youngs_modulus * areas / rest
    droop = _droop_deg(lat, phi)
    system = TetherSystem(
        anchor=r0,
        masses=jnp.concatenate([masses, m_c[None]]),
        stiffness=stiffness,
        rest_lengths=rest,
        damping=jnp.zeros_like(stiffness),
        earth=params.earth,
    )
    sg = jax.lax.stop_gradient
    resid = sg(static_residual(system, positions))
    anchor_tension = sg(params.design_stress * params.anchor_area)
    max_resid = jnp.max(forces.safe_norm(resid)) / anchor_tension
    status = _status(
        sg(params),
        sg(lat),
        sg((positions, areas, masses, m_c, t_top, g_top, droop)),
        sg(max_resid),
        beyond=beyond,
        solved=solved,
        unsolved=unsolved,
        residual_tol=residual_tol,
        droop_range=droop_range,
    )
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
        feasible=status == EquilibriumStatus.feasible,
        max_force_residual=max_resid,
        closure_residual=sg(direction_mismatch(t_top, g_top)),
        iterations=iterations,
        result=result,
        status=status,
    )


def _status(params, lat, config, max_resid, *, beyond, solved, unsolved, residual_tol, droop_range):
    """The :class:`EquilibriumStatus` of a configuration (no gradient flows here)."""
    positions, areas, masses, m_c, t_top, g_top, droop = config
    below_geo, too_few = _params_checks(params, lat)
    finite = (
        jnp.all(jnp.isfinite(positions))
        & jnp.all(jnp.isfinite(areas))
        & jnp.all(jnp.isfinite(masses))
        & jnp.isfinite(m_c)
        & jnp.isfinite(droop)
    )
    # The counterweight pulls outward: its specific force points along the last
    # spring (the closure alone is also zero when it points against it).
    outward = jnp.dot(t_top, g_top) > 0
    physical = jnp.all(areas > 0) & jnp.all(masses > 0) & (m_c > 0) & outward
    if droop_range:
        physical = physical & (droop >= -1e-9) & (droop <= 90.0 - jnp.abs(jnp.rad2deg(lat)))
    st = EquilibriumStatus
    # Lowest precedence first: each later check overrides the earlier verdicts.
    status = st.where(solved, st.feasible, unsolved)
    status = st.where(max_resid <= residual_tol, status, st.force_residual)  # NaN fails too
    status = st.where(physical, status, st.not_physical)
    status = st.where(beyond, st.beyond_max_latitude, status)
    status = st.where(finite, status, st.not_finite)
    status = st.where(too_few, st.too_few_segments, status)
    return st.where(below_geo, st.top_below_geo, status)


@jax.custom_jvp
def _scale_tangent(factor, x):
    """``x``, whose tangent is multiplied by ``factor`` (no derivative flows into ``factor``)."""
    return x


@_scale_tangent.defjvp
def _scale_tangent_jvp(primals, tangents):
    factor, x = primals
    # Linear in the tangent, so reverse mode transposes it.
    return x, tangents[1] * factor.astype(x.dtype)


def guard_tangents(tree, ok, inputs):
    """``tree`` whose float leaves' derivatives are NaN where ``ok`` is False (their values unchanged).

    The feasibility check of ``throw=True`` sits on the primal outputs; a
    caller that uses only a derivative (``jit(grad(f))``, ``jvp``, ``jacfwd``)
    drops it, so the derivative itself must carry the verdict. Where not
    ``ok``, the outputs' own tangents are cut (so the root find's implicit
    adjoint sees a zero cotangent, not a NaN it would refuse) and a zero built
    from the differentiable ``inputs`` is added whose tangent is NaN; where
    ``ok`` nothing changes (the added zero carries a zero tangent).
    """
    sg = jax.lax.stop_gradient
    ok = sg(ok)
    leaves = [x for x in jax.tree_util.tree_leaves(inputs) if eqx.is_inexact_array(x)]
    zero = sum((jnp.sum(x - sg(x)) for x in leaves), jnp.zeros(()))
    zero = _scale_tangent(jnp.where(ok, 0.0, jnp.nan), zero)
    keep = jnp.where(ok, 1.0, 0.0)
    return jax.tree_util.tree_map(
        lambda x: _scale_tangent(keep, x) + zero.astype(x.dtype) if eqx.is_inexact_array(x) else x, tree
    )


def tide_free(params: TetherParams) -> TetherParams:
    """``params`` without its tides: the static balance ignores them (and compiles once for both)."""
    return params if params.tides is None else dataclasses.replace(params, tides=None)
