"""The static equilibrium of a tether of any given taper (MODEL.md sections 2-4, generalised).

:mod:`tether_jax.equilibrium.uniform` solves the uniform-stress tether, whose areas
are unknowns fixed by the design stress. Here the areas are given, one per
spring boundary (A_1..A_{n+1}, as in MODEL.md 2), with the anchor tension
|T_1| and the anchor latitude; the unknowns are the node positions and the
counterweight mass that closes the chain. The formulation is the one of
:mod:`tether_jax.equilibrium.uniform`: once the direction of spring 1 is known, the
node balance ``T_{i+1} = T_i - m_i g(r_i)`` (``m_i`` now known from the
areas) gives every tension in turn, and spring i+1 is stretched by its own
stress, ``|d_{i+1}| = L_{i+1} (1 + |T_{i+1}| / (E A_{i+1}))``. The
counterweight balance ``m_c g_c = T_{n+1}`` fixes m_c by its magnitude and
the launch angle of spring 1 by its direction: one scalar root find
(optimistix Newton after a coarse bisection), differentiated implicitly, so
the equilibrium is differentiable with respect to every area, the anchor
tension, the latitude and the parameters. The forces are those of
:mod:`tether_jax.physics.forces`; the full nodal residual of :mod:`tether_jax.physics.dynamics`
is evaluated at the result and reported.

An optional parked climber (mass m at unstrained distance s along the tether
from the anchor) is an extra point load: its mass is shared by the two
nodes on either side of s with linear weights (the anchor's share is
carried by the ground), which is how a parked climber held by static
friction loads the lumped tether (MODEL.md 6, the weights (1 - xi, xi)).

With the areas of the uniform-stress equilibrium and |T_1| = sigma0 A_1 this
is the same chain as :func:`tether_jax.solve_equilibrium`, node by node
(tests/test_taper.py holds them equal).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from .._base.validate import check_nonnegative, check_positive, check_range, is_concrete
from ..physics import forces
from ..physics.dynamics import TetherSystem, static_residual
from ..physics.params import TetherParams
from .chain import (
    RESIDUAL_TOL,
    EquilibriumError,
    anchor_point,
    direction_mismatch,
    guard_tangents,
    hemisphere_of,
    tether_system,
)

__all__ = ["TaperEquilibrium", "climber_weights", "solve_taper"]


class TaperEquilibrium(eqx.Module):
    """The equilibrium of a tether with given areas (SI units).

    Attributes:
        latitude_deg: anchor latitude (deg).
        anchor: r_0 (m).
        positions: (n + 1, 3) node positions, counterweight last (m).
        areas: (n + 1,) the given boundary areas A_1..A_{n+1} (m^2).
        tensions: (n + 1,) spring tension magnitudes |T_j| (N).
        node_masses: (n,) tether node masses (kg), the climber excluded.
        climber_loads: (n + 1,) the parked climber's mass on each moving node (kg).
        counterweight_mass: m_c (kg).
        stiffness, rest_lengths: (n + 1,) K_j = E A_j / L_j (N/m) and L_j (m).
        droop_angle_deg: alpha_1, as in :class:`tether_jax.Equilibrium` (deg).
        launch_angle: atan2(z, x) of spring 1 (rad).
        max_force_residual: largest nodal force imbalance / |T_1|.
        closure_residual: counterweight direction mismatch (rad).
        iterations: Newton steps; result: optimistix result code.
        feasible: the root find converged, every tension, area and the
            counterweight are positive and finite, the counterweight pulls
            outward, and the nodal residual is below ``residual_tol``.
    """

    latitude_deg: Float[Array, ""]
    anchor: Float[Array, "3"]
    positions: Float[Array, "N 3"]
    areas: Float[Array, " N"]
    tensions: Float[Array, " N"]
    node_masses: Float[Array, " n"]
    climber_loads: Float[Array, " N"]
    counterweight_mass: Float[Array, ""]
    stiffness: Float[Array, " N"]
    rest_lengths: Float[Array, " N"]
    droop_angle_deg: Float[Array, ""]
    launch_angle: Float[Array, ""]
    max_force_residual: Float[Array, ""]
    closure_residual: Float[Array, ""]
    iterations: Int[Array, ""]
    result: optx.RESULTS
    feasible: Bool[Array, ""]

    @property
    def stresses(self) -> Float[Array, " N"]:
        """|T_j| / A_j, the stress of every spring (Pa)."""
        return self.tensions / self.areas

    @property
    def tether_mass(self) -> Float[Array, ""]:
        return jnp.sum(self.node_masses, axis=-1)

    @property
    def total_mass(self) -> Float[Array, ""]:
        """Tether plus counterweight (kg), the climber excluded."""
        return self.tether_mass + self.counterweight_mass

    @property
    def masses(self) -> Float[Array, " N"]:
        """Masses of the moving nodes with the parked climber's shares, counterweight last (kg)."""
        return jnp.concatenate([self.node_masses, self.counterweight_mass[None]]) + self.climber_loads

    def system(self, params: TetherParams) -> TetherSystem:
        """The vector-field parameters at this equilibrium (the parked climber as node mass)."""
        return tether_system(self, params)


def climber_weights(params: TetherParams, height) -> Float[Array, " N"]:
    """Shares (summing to at most 1) of a point load at unstrained distance ``height`` (m) on the N moving nodes.

    Linear between the two neighbouring nodes (tether node i sits at the
    middle of segment i, the counterweight at L); between the anchor and node
    1 the anchor's share is carried by the ground. Differentiable in ``height``.
    """
    seg = params.segment_lengths
    mids = jnp.cumsum(seg) - 0.5 * seg
    arcs = jnp.concatenate([jnp.zeros(1), mids, params.length[None]])  # anchor, nodes, counterweight
    s = jnp.clip(height, 0.0, params.length)
    k = jnp.clip(jnp.searchsorted(arcs, s, side="right") - 1, 0, arcs.shape[0] - 2)
    frac = (s - arcs[k]) / (arcs[k + 1] - arcs[k])
    w = jnp.zeros(arcs.shape[0]).at[k].add(1.0 - frac).at[k + 1].add(frac)
    return w[1:]


def _march(params: TetherParams, areas, loads, latitude_rad, launch_angle, anchor_tension):
    """The chain from the anchor for a spring-1 direction: (anchor, positions, tensions, node masses, T_{n+1})."""
    modulus = params.youngs_modulus
    seg = params.segment_lengths
    rest = params.spring_rest_lengths
    masses = 0.5 * params.density * seg * (areas[:-1] + areas[1:])
    r0 = anchor_point(params, latitude_rad)
    e1 = jnp.stack([jnp.cos(launch_angle), jnp.zeros_like(launch_angle), jnp.sin(launch_angle)])
    r1 = r0 + rest[0] * (1.0 + anchor_tension / (modulus * areas[0])) * e1

    def step(carry, xs):
        r, tension = carry
        m, area_next, rest_next = xs
        tension_next = tension - m * forces.specific_force(r, params.earth)
        size = forces.safe_norm(tension_next)
        r_next = r + rest_next * (1.0 + size / (modulus * area_next)) * tension_next / size
        return (r_next, tension_next), (r, size)

    (r_top, t_top), (r_nodes, sizes) = jax.lax.scan(
        step, (r1, anchor_tension * e1), (masses + loads[:-1], areas[1:], rest[1:])
    )
    positions = jnp.concatenate([r_nodes, r_top[None]], axis=0)
    tensions = jnp.concatenate([jnp.asarray(anchor_tension)[None], sizes])
    return r0, positions, tensions, masses, t_top


def _closure(params, areas, loads, lat, launch_angle, anchor_tension):
    _, positions, _, _, t_top = _march(params, areas, loads, lat, launch_angle, anchor_tension)
    return direction_mismatch(t_top, forces.specific_force(positions[-1], params.earth))


@eqx.filter_jit
def _solve(params, areas, loads, latitude_deg, anchor_tension, rtol, atol, max_steps, residual_tol):
    lat = jnp.deg2rad(latitude_deg)

    def fn(droop, args):
        p, a, w, la, t1 = args
        return -hemisphere_of(la) * _closure(p, a, w, la, -hemisphere_of(la) * droop, t1)

    # As in equilibrium._solve: a coarse bisection over the physical droop range
    # finds the basin, Newton converges, and only Newton is differentiated.
    tangent = 0.5 * jnp.pi - jnp.abs(lat)
    args = (params, areas, loads, lat, anchor_tension)
    coarse = optx.root_find(
        fn,
        optx.Bisection(rtol=0.0, atol=1e-4, flip=False),
        jax.lax.stop_gradient(0.5 * tangent),
        jax.lax.stop_gradient(args),
        options=dict(lower=-0.2, upper=jax.lax.stop_gradient(tangent) + 0.2),
        max_steps=64,
        throw=False,
    )
    sol = optx.root_find(
        fn,
        optx.Newton(rtol=rtol, atol=atol),
        jax.lax.stop_gradient(coarse.value),
        args,
        max_steps=max_steps,
        throw=False,
    )
    phi = -hemisphere_of(lat) * sol.value
    r0, positions, tensions, masses, t_top = _march(params, areas, loads, lat, phi, anchor_tension)
    g_top = forces.specific_force(positions[-1], params.earth)
    m_c = forces.safe_norm(t_top) / forces.safe_norm(g_top) - loads[-1]
    rest = params.spring_rest_lengths
    stiffness = params.youngs_modulus * areas / rest
    sg = jax.lax.stop_gradient
    system = TetherSystem(
        r0,
        jnp.concatenate([masses, m_c[None]]) + loads,
        stiffness,
        rest,
        jnp.zeros_like(stiffness),
        params.earth,
    )
    max_resid = sg(jnp.max(forces.safe_norm(static_residual(system, positions))) / anchor_tension)
    finite = jnp.all(jnp.isfinite(positions)) & jnp.isfinite(m_c)
    physical = jnp.all(tensions > 0) & (m_c > 0) & (jnp.dot(t_top, g_top) > 0)
    feasible = sg((sol.result == optx.RESULTS.successful) & finite & physical & (max_resid <= residual_tol))
    eq = TaperEquilibrium(
        latitude_deg=jnp.asarray(latitude_deg),
        anchor=r0,
        positions=positions,
        areas=areas,
        tensions=tensions,
        node_masses=masses,
        climber_loads=loads,
        counterweight_mass=m_c,
        stiffness=stiffness,
        rest_lengths=rest,
        droop_angle_deg=jnp.rad2deg(-hemisphere_of(lat) * phi),
        launch_angle=phi,
        max_force_residual=max_resid,
        closure_residual=sg(direction_mismatch(t_top, g_top)),
        iterations=sol.stats["num_steps"],
        result=sol.result,
        feasible=feasible,
    )
    # No equilibrium, no derivative (see equilibrium.guard_tangents).
    return guard_tangents(eq, feasible, (params, areas, loads, latitude_deg, anchor_tension))


def _check_areas(params: TetherParams, areas) -> None:
    if not is_concrete(areas):
        return
    a = np.asarray(areas)
    n1 = params.n_segments + 1
    if a.shape != (n1,):
        raise ValueError(f"areas must have shape ({n1},) (n_segments + 1 boundary areas), got {a.shape}")
    bad = ~np.isfinite(a) | (a <= 0)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"areas[{i}] = {a[i]} is invalid: valid range is (0, inf) (m^2)")


def solve_taper(
    params: TetherParams,
    areas: Float[Array, " N"],
    latitude_deg,
    anchor_tension=None,
    *,
    climber_mass=0.0,
    climber_height=0.0,
    rtol: float = 1e-12,
    atol: float = 1e-14,
    max_steps: int = 64,
    residual_tol: float = RESIDUAL_TOL,
    throw: bool = True,
) -> TaperEquilibrium:
    """The equilibrium of a tether with the given ``areas`` anchored at ``latitude_deg``.

    Args:
        params: the tether (E, density, length, n_segments, earth; its
            design_stress and anchor_area set only the default anchor tension).
        areas: (n_segments + 1,) boundary areas A_1..A_{n+1} (m^2).
        latitude_deg: anchor latitude in [-90, 90] (deg).
        anchor_tension: |T_1| (N); default sigma0 A_1 of ``params``.
        climber_mass: a parked climber's mass (kg), default none.
        climber_height: its unstrained distance along the tether from the anchor, in [0, L] (m).
        rtol, atol, max_steps: Newton settings on the launch angle (rad).
        residual_tol: largest accepted nodal force imbalance / |T_1|.
        throw: raise :class:`tether_jax.EquilibriumError` unless feasible
            (concrete inputs; traced inputs get an ``eqx.error_if``).

    Differentiable (forward and reverse mode) with respect to the areas, the
    anchor tension, the latitude, the climber and every float leaf of ``params``.
    """
    check_range("latitude_deg", latitude_deg, -90.0, 90.0, "deg")
    _check_areas(params, areas)
    if anchor_tension is None:
        anchor_tension = params.design_stress * params.anchor_area
    check_positive("anchor_tension", anchor_tension, "N")
    check_nonnegative("climber_mass", climber_mass, "kg")
    if is_concrete(params.length):
        check_range("climber_height", climber_height, 0.0, float(params.length), "m")
    loads = climber_mass * climber_weights(params, jnp.asarray(climber_height, jnp.float64))
    eq = _solve(
        params,
        jnp.asarray(areas, jnp.float64),
        loads,
        jnp.asarray(latitude_deg, jnp.float64),
        jnp.asarray(anchor_tension, jnp.float64),
        rtol,
        atol,
        max_steps,
        float(residual_tol),
    )
    if not throw:
        return eq
    if is_concrete(eq.feasible):
        if not bool(eq.feasible):
            raise EquilibriumError(
                f"no equilibrium for this taper at latitude_deg = {float(latitude_deg):g}: root find "
                f"{'converged' if eq.result == optx.RESULTS.successful else 'did not converge'} "
                f"(closure {abs(float(eq.closure_residual)):.3g} rad), smallest tension "
                f"{float(jnp.min(eq.tensions)):.4g} N, counterweight {float(eq.counterweight_mass):.4g} kg, "
                f"nodal residual {float(eq.max_force_residual):.3g} of |T_1| (residual_tol = {residual_tol:g})"
            )
        return eq
    return eqx.error_if(eq, ~eq.feasible, "solve_taper: no feasible equilibrium for this taper")
