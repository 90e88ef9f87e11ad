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

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from .._base.validate import check_range, is_concrete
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
    "ensure_feasible",
    "infeasibility_error",
    "max_latitude",
    "solve_equilibrium",
]

#: Largest accepted nodal force imbalance of a feasible equilibrium, as a fraction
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


def _closure(params, latitude_rad, launch_angle):
    """Signed angle between the last spring and the counterweight's specific force."""
    _, positions, _, _, t_top = _march(params, latitude_rad, launch_angle)
    # Zero when the counterweight is balanced (or, unphysically, pushed: see _status).
    return direction_mismatch(t_top, forces.specific_force(positions[-1], params.earth))


def closure_residual(params: TetherParams, latitude_deg, launch_angle) -> Float[Array, ""]:
    """Counterweight balance mismatch (rad) for a trial spring-1 direction (rad)."""
    return _closure(params, jnp.deg2rad(latitude_deg), launch_angle)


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


def _build(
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


@eqx.filter_jit
def _solve(params: TetherParams, latitude_deg, rtol, atol, max_steps, residual_tol):
    lat = jnp.deg2rad(latitude_deg)
    hemi = hemisphere_of(lat)

    def fn(droop, args):
        p, la = args
        # In terms of the droop angle (rad), mirrored so that the residual
        # increases with the droop in either hemisphere.
        return -hemisphere_of(la) * _closure(p, la, -hemisphere_of(la) * droop)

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
    eq = _build(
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
    eq = _solve(_tide_free(params), lat, rtol, atol, max_steps, float(residual_tol))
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


def ensure_feasible(params: TetherParams, equilibrium: Equilibrium, what: str = "") -> None:
    """Raise :func:`infeasibility_error` unless a concrete ``equilibrium`` is feasible.

    The entry check of everything that starts from an equilibrium (the modal
    analysis, the simulators); ``what`` names the caller in the message.
    """
    if not is_concrete(equilibrium.droop_angle_deg):
        return
    ok = np.asarray(equilibrium.feasible)
    if ok.ndim != 0:
        raise ValueError(f"{what or 'this'} needs one equilibrium, got a batch of shape {ok.shape}")
    if not bool(ok):
        err = infeasibility_error(params, equilibrium)
        raise type(err)(f"{what}: {err}" if what else str(err))
    concrete = all(is_concrete(x) for x in jax.tree_util.tree_leaves((params, equilibrium)))
    differs = params_mismatch(params, equilibrium) if concrete else None
    if differs is not None:
        raise ValueError(
            f"{what or 'this'}: the equilibrium was solved for other parameters ({differs}): solve it with "
            "these params"
        )


def params_mismatch(params: TetherParams, equilibrium, rtol: float = 1e-9) -> str | None:
    """What of ``params`` differs from the parameters ``equilibrium`` was solved for (None: nothing).

    An equilibrium does not carry its parameters; the relations it was built
    with do: its node count (n_segments), rest lengths (length), stiffnesses
    K_j = E A_j / L_j (youngs_modulus), node masses rho (l/2)(A_i + A_{i+1})
    (density), the anchor on the sphere (earth.radius) and, for a
    uniform-stress equilibrium, A_1 (anchor_area) and the counterweight
    sigma0 A_{n+1} / |g(top)| (design_stress or earth). Fields that do not
    enter the equilibrium (damping_time, tides) are not compared.
    """
    pos = np.asarray(equilibrium.positions)
    if pos.shape != (params.n_segments + 1, 3):
        return f"n_segments: it has {pos.shape[0] - 1} segments, params.n_segments = {params.n_segments}"
    areas = np.asarray(equilibrium.areas, float)
    rest = np.asarray(params.spring_rest_lengths, float)
    seg = np.asarray(params.segment_lengths, float)
    pairs = [
        ("length", np.asarray(equilibrium.rest_lengths), rest),
        ("youngs_modulus", np.asarray(equilibrium.stiffness), float(params.youngs_modulus) * areas / rest),
        (
            "density",
            np.asarray(equilibrium.node_masses),
            0.5 * float(params.density) * seg * (areas[:-1] + areas[1:]),
        ),
        ("earth.radius", np.linalg.norm(np.asarray(equilibrium.anchor)), float(params.earth.radius)),
    ]
    if isinstance(equilibrium, Equilibrium):
        g_top = np.linalg.norm(np.asarray(forces.specific_force(jnp.asarray(pos[-1]), params.earth)))
        pairs += [
            ("anchor_area", areas[0], float(params.anchor_area)),
            (
                "design_stress or earth (mu, omega, j2)",
                float(equilibrium.counterweight_mass),
                float(params.design_stress) * areas[-1] / g_top,
            ),
        ]
    for name, have, want in pairs:
        have, want = np.asarray(have, float), np.asarray(want, float)
        if not np.allclose(have, want, rtol=rtol, atol=0.0):
            off = float(np.max(np.abs(have - want) / np.maximum(np.abs(want), 1e-300)))
            return f"params.{name} does not match it (relative difference {off:.3g})"
    return None


# ---------------------------------------------------------------- explanations
def _fmt_km(metres) -> str:
    return f"{float(metres) / 1e3:,.0f} km"


def _fmt_stress(pa) -> str:
    pa = float(pa)
    return f"{pa / 1e9:.4g} GPa" if 1e6 <= pa < 1e15 else f"{pa:.3g} Pa"


def taper_log_ratio(params: TetherParams, latitude_deg) -> float:
    """ln(A_GEO / A_1) of the continuum uniform-stress taper from the anchor to GEO (MODEL.md 4).

    ln A(r)/A_1 = density (U(r) - U(r_0)) / (sigma0 (1 + sigma0/E)), with U at
    its maximum, -1.5 (mu omega)^(2/3), on the geostationary ring.
    """
    e = params.earth
    mu, om, big_r = float(e.mu), float(e.omega), float(e.radius)
    lat = np.deg2rad(float(latitude_deg))
    u0 = -mu / big_r - 0.5 * om**2 * (big_r * np.cos(lat)) ** 2
    u_geo = -1.5 * (mu * om) ** (2.0 / 3.0)
    sigma = float(params.design_stress)
    return float(params.density) * (u_geo - u0) / (sigma * (1.0 + sigma / float(params.youngs_modulus)))


def _ratio_text(log_ratio: float) -> str:
    return f"{np.exp(log_ratio):.3g}" if log_ratio < 700 else f"e^{log_ratio:.4g}"


def infeasibility_error(
    params: TetherParams, equilibrium: Equilibrium, *, residual_tol: float = RESIDUAL_TOL
) -> EquilibriumError:
    """The exception, with a one-line physical reason, for one concrete equilibrium that is not feasible.

    The reason is computed from the values (the top's reach against r_GEO, the
    segments the taper needs, the maximum latitude, the taper's area ratio,
    the design strain), not just the status code.
    """
    eq = equilibrium
    status = EquilibriumStatus[eq.status]
    code = int(np.asarray(eq.status._value))
    lat = float(eq.latitude_deg)
    sigma = float(params.design_stress)
    modulus = float(params.youngs_modulus)
    strain = sigma / modulus
    n = params.n_segments
    length = float(params.length)
    earth = params.earth
    r_geo = float(earth.geo_radius)
    reach = float(earth.radius) + length * (1.0 + strain)
    log_ratio = taper_log_ratio(params, lat)
    where = f"at latitude_deg = {lat:g}"
    st = EquilibriumStatus

    def is_(item):
        return code == int(np.asarray(item._value))

    if is_(st.top_below_geo):
        return NoEquilibriumError(
            f"the tether's top at {_fmt_km(reach)} from the Earth's centre (R_E + L (1 + sigma0/E), "
            f"L = {length:.6g} m) is below the GEO radius {_fmt_km(r_geo)}: no counterweight can hold it; "
            f"lengthen the tether to L > {(r_geo - float(earth.radius)) / (1.0 + strain):.4g} m"
        )
    if is_(st.too_few_segments):
        g0 = float(
            forces.safe_norm(forces.specific_force(anchor_point(params, jnp.deg2rad(jnp.asarray(lat))), earth))
        )
        half_weight = 0.5 * float(params.density) * (length / n) * g0
        n_min = int(np.floor(0.5 * float(params.density) * length * g0 / sigma)) + 1
        return NoEquilibriumError(
            f"at {_fmt_stress(sigma)} the taper (continuum area ratio {_ratio_text(log_ratio)} at GEO) "
            f"is beyond what n = {n} segments can represent: half a {_fmt_km(length / n)} segment near the "
            f"anchor weighs 0.5 rho l g = {_fmt_stress(half_weight)} per unit area, more than the design "
            f"stress carries, so no positive area balances node 1; raise n to at least {n_min} or the stress"
        )
    if is_(st.beyond_max_latitude):
        limit = float(max_latitude(params, residual_tol=residual_tol, throw=False))
        if np.isfinite(limit):
            return LatitudeError(
                f"latitude_deg = {lat:g} is beyond the maximum reachable latitude {limit:.4f} deg for these "
                f"parameters (design_stress = {sigma:.6g} Pa): valid range is [-{limit:.4f}, {limit:.4f}] deg"
            )
        return LatitudeError(
            f"latitude_deg = {lat:g} is beyond the maximum reachable latitude for these parameters "
            f"(design_stress = {sigma:.6g} Pa): even along the ground the last spring cannot point along "
            "the counterweight's pull, so the tether would pass under the ground"
        )
    # The remaining verdicts concern the computed configuration; first the input
    # ranges where float64 cannot hold the taper, the stretch or the stress.
    max_resid = float(eq.max_force_residual)
    ratio_resid = 1e-15 * np.exp(min(log_ratio, 700.0))
    rest_min = float(np.min(np.asarray(params.spring_rest_lengths)))
    strain_resid = np.finfo(float).eps * reach / (rest_min * strain) if strain > 0 else np.inf
    if is_(st.not_finite):
        if sigma > 1e150 or not np.isfinite(reach):
            culprit = (
                f"the design stress {sigma:.3g} Pa (strain sigma0/E = {strain:.3g}, stretched length "
                f"{length * (1 + strain):.3g} m) overflows float64 in the node balance"
            )
        elif log_ratio > 700:
            culprit = f"the taper's area ratio {_ratio_text(log_ratio)} at GEO overflows float64"
        else:
            culprit = (
                f"an area, mass or position overflowed float64 (design stress {sigma:.3g} Pa, "
                f"E {modulus:.3g} Pa, strain {strain:.3g})"
            )
        return NoEquilibriumError(
            f"no finite equilibrium {where}: {culprit}; these inputs are outside what the model can represent"
        )
    if is_(st.not_physical) or is_(st.force_residual):
        if ratio_resid > 0.1 * residual_tol and ratio_resid >= strain_resid:
            return NoEquilibriumError(
                f"at {_fmt_stress(sigma)} (density {float(params.density):.4g} kg/m^3) the uniform-stress "
                f"taper needs an area ratio of {_ratio_text(log_ratio)} between the anchor and GEO: too "
                f"large for float64 to resolve its force balance (nodal residual {max_resid:.3g} of the "
                f"anchor tension, tolerance residual_tol = {residual_tol:.3g}) {where}; raise the stress or lower the "
                "density"
            )
        if strain_resid > 0.1 * residual_tol:
            return NoEquilibriumError(
                f"the design strain sigma0/E = {strain:.3g} is too small for float64 to resolve the "
                f"springs' stretch at positions of {_fmt_km(reach)} (nodal residual {max_resid:.3g} of the "
                f"anchor tension, tolerance residual_tol = {residual_tol:.3g}) {where}; lower E (E = "
                f"{modulus:.3g} Pa), raise the stress, or raise residual_tol to accept it"
            )
    if is_(st.not_physical):
        areas = np.asarray(eq.areas)
        masses = np.asarray(eq.node_masses)
        droop = float(eq.droop_angle_deg)
        if np.any(areas <= 0) or np.any(masses <= 0):
            i = int(np.argmax((areas <= 0) | np.append(masses <= 0, False)))
            detail = (
                f"boundary {i + 1} of {n + 1} gets a non-positive area: raise n (now {n}) or the stress "
                f"(continuum area ratio {_ratio_text(log_ratio)} at GEO)"
            )
        elif (
            float(eq.counterweight_mass) <= 0 or float(np.dot(_top_tension(eq), _top_force(eq, params))) <= 0
        ):
            detail = (
                f"the counterweight's specific force at the top ({_fmt_km(np.linalg.norm(eq.positions[-1]))} "
                "from the centre) points against the last spring, so it cannot hold the tether"
            )
        else:
            detail = f"the droop angle {droop:.6g} deg is outside [0, {90 - abs(lat):g}] deg"
        return NoEquilibriumError(f"no physical equilibrium {where}: {detail}")
    if is_(st.force_residual):
        return NoEquilibriumError(
            f"no equilibrium {where} to within residual_tol: the nodal force residual is {max_resid:.3g} "
            f"of the anchor tension, above residual_tol = {residual_tol:.3g}"
        )
    if is_(st.no_tangency):
        return EquilibriumError(
            "max_latitude: the tangency condition has no root in [0.01, 89.99] deg "
            f"(design_stress = {sigma:.6g} Pa, n_segments = {n})"
        )
    limit = float(max_latitude(params, residual_tol=residual_tol, throw=False))
    lim_text = f"{limit:.4f} deg" if np.isfinite(limit) else "none found"
    return EquilibriumError(
        f"equilibrium root find did not converge {where} after {int(eq.iterations)} Newton steps "
        f"(closure residual {abs(float(eq.closure_residual)):.3g} rad, maximum latitude {lim_text}; "
        f"status: {status or 'unknown'})"
    )


def _top_tension(eq):
    pos = np.asarray(eq.positions)
    return pos[-1] - pos[-2]


def _top_force(eq, params):
    return np.asarray(forces.specific_force(jnp.asarray(eq.positions[-1]), params.earth))


def _tide_free(params: TetherParams) -> TetherParams:
    """``params`` without its tides: the static balance ignores them (and compiles once for both)."""
    return params if params.tides is None else dataclasses.replace(params, tides=None)


@eqx.filter_jit
def _max_latitude(params: TetherParams, rtol, atol, max_steps, residual_tol):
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
    # The tangent equilibrium at the root must pass the same physical checks
    # as any other (positive areas and masses, outward counterweight, residual).
    lat = jax.lax.stop_gradient(sol.value)
    solved = sol.result == optx.RESULTS.successful
    tangent = _build(
        jax.lax.stop_gradient(params),
        jnp.rad2deg(lat),
        lat,
        -(0.5 * jnp.pi - lat),
        result=sol.result,
        iterations=sol.stats["num_steps"],
        beyond=jnp.asarray(False),
        solved=bracketed & solved,
        unsolved=EquilibriumStatus.where(
            bracketed, EquilibriumStatus.not_converged, EquilibriumStatus.no_tangency
        ),
        residual_tol=residual_tol,
        droop_range=False,
    )
    return jnp.rad2deg(sol.value), tangent


def max_latitude(
    params: TetherParams,
    *,
    rtol: float = 0.0,
    atol: float = 1e-13,
    max_steps: int = 256,
    residual_tol: float = RESIDUAL_TOL,
    throw: bool = True,
) -> Float[Array, ""]:
    """Maximum reachable anchor latitude (deg) for these parameters.

    The root in latitude of the tangency condition alpha_1 = 90 deg - theta0
    (bisection on [0.01, 89.99] deg, then implicit differentiation), so it is
    differentiable with respect to every parameter. The southern limit is its
    negative. The tangent equilibrium at the root passes the physical checks
    of :func:`solve_equilibrium` (else there is no maximum to report). With
    ``throw=False`` a failure returns NaN; with ``throw=True`` it raises the
    physical reason (:class:`NoEquilibriumError`) or :class:`EquilibriumError`.
    """
    value, tangent = _max_latitude(_tide_free(params), rtol, atol, max_steps, float(residual_tol))
    ok = tangent.feasible
    if not throw:
        return jnp.where(ok, value, jnp.nan)
    if is_concrete(value):
        if not np.all(np.asarray(ok)):
            err = infeasibility_error(params, tangent, residual_tol=residual_tol)
            raise type(err)(f"max_latitude: {err}" if not str(err).startswith("max_latitude") else str(err))
        return value
    return tangent.status.error_if(value, ~ok)
