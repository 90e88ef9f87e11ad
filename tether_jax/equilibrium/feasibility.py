"""Feasibility: why an equilibrium is not feasible, the entry check, the maximum latitude.

:func:`infeasibility_error` turns a failed :class:`~tether_jax.equilibrium.chain.EquilibriumStatus`
into one exception whose one-line message gives the physical reason, computed in
Python from the values (the top's reach against r_GEO, the segments the taper
needs, the maximum latitude, the taper's area ratio, the design strain).
:func:`ensure_feasible` is the entry check of everything that starts from an
equilibrium; :func:`max_latitude` is the root in latitude of the tangency
condition (MODEL.md section 4), which the explanations quote.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float

from .._base.validate import is_concrete
from ..physics import forces
from ..physics.params import TetherParams
from .chain import (
    RESIDUAL_TOL,
    Equilibrium,
    EquilibriumError,
    EquilibriumStatus,
    LatitudeError,
    NoEquilibriumError,
    anchor_point,
    build_equilibrium,
    closure_mismatch,
    tide_free,
)

__all__ = ["ensure_feasible", "infeasibility_error", "max_latitude"]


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


class _Facts(NamedTuple):
    """The values every explanation quotes, in Python floats."""

    lat: float
    sigma: float
    modulus: float
    strain: float
    n: int
    length: float
    r_geo: float
    reach: float
    log_ratio: float
    where: str


def _facts(params: TetherParams, eq) -> _Facts:
    lat = float(eq.latitude_deg)
    sigma = float(params.design_stress)
    modulus = float(params.youngs_modulus)
    strain = sigma / modulus
    length = float(params.length)
    earth = params.earth
    return _Facts(
        lat=lat,
        sigma=sigma,
        modulus=modulus,
        strain=strain,
        n=params.n_segments,
        length=length,
        r_geo=float(earth.geo_radius),
        reach=float(earth.radius) + length * (1.0 + strain),
        log_ratio=taper_log_ratio(params, lat),
        where=f"at latitude_deg = {lat:g}",
    )


def _is(code: int, item) -> bool:
    return code == int(np.asarray(item._value))


def _input_error(params, f: _Facts, code: int, residual_tol) -> EquilibriumError | None:
    """The verdicts that depend on the inputs alone: the top below GEO, too few segments, the latitude."""
    st = EquilibriumStatus
    if _is(code, st.top_below_geo):
        return NoEquilibriumError(
            f"the tether's top at {_fmt_km(f.reach)} from the Earth's centre (R_E + L (1 + sigma0/E), "
            f"L = {f.length:.6g} m) is below the GEO radius {_fmt_km(f.r_geo)}: no counterweight can hold it; "
            f"lengthen the tether to L > {(f.r_geo - float(params.earth.radius)) / (1.0 + f.strain):.4g} m"
        )
    if _is(code, st.too_few_segments):
        return _too_few_segments_error(params, f)
    if _is(code, st.beyond_max_latitude):
        return _beyond_latitude_error(params, f, residual_tol)
    return None


def _too_few_segments_error(params, f: _Facts) -> NoEquilibriumError:
    anchor = anchor_point(params, jnp.deg2rad(jnp.asarray(f.lat)))
    g0 = float(forces.safe_norm(forces.specific_force(anchor, params.earth)))
    half_weight = 0.5 * float(params.density) * (f.length / f.n) * g0
    n_min = int(np.floor(0.5 * float(params.density) * f.length * g0 / f.sigma)) + 1
    return NoEquilibriumError(
        f"at {_fmt_stress(f.sigma)} the taper (continuum area ratio {_ratio_text(f.log_ratio)} at GEO) "
        f"is beyond what n = {f.n} segments can represent: half a {_fmt_km(f.length / f.n)} segment near the "
        f"anchor weighs 0.5 rho l g = {_fmt_stress(half_weight)} per unit area, more than the design "
        f"stress carries, so no positive area balances node 1; raise n to at least {n_min} or the stress"
    )


def _beyond_latitude_error(params, f: _Facts, residual_tol) -> LatitudeError:
    limit = float(max_latitude(params, residual_tol=residual_tol, throw=False))
    if np.isfinite(limit):
        return LatitudeError(
            f"latitude_deg = {f.lat:g} is beyond the maximum reachable latitude {limit:.4f} deg for these "
            f"parameters (design_stress = {f.sigma:.6g} Pa): valid range is [-{limit:.4f}, {limit:.4f}] deg"
        )
    return LatitudeError(
        f"latitude_deg = {f.lat:g} is beyond the maximum reachable latitude for these parameters "
        f"(design_stress = {f.sigma:.6g} Pa): even along the ground the last spring cannot point along "
        "the counterweight's pull, so the tether would pass under the ground"
    )


def _float64_error(params, eq, f: _Facts, code: int, residual_tol) -> NoEquilibriumError | None:
    """The input ranges where float64 cannot hold the taper, the stretch or the stress.

    These verdicts concern the computed configuration (not finite, not physical,
    or a force residual) when the inputs, not the solve, are the cause.
    """
    st = EquilibriumStatus
    max_resid = float(eq.max_force_residual)
    ratio_resid = 1e-15 * np.exp(min(f.log_ratio, 700.0))
    rest_min = float(np.min(np.asarray(params.spring_rest_lengths)))
    strain_resid = np.finfo(float).eps * f.reach / (rest_min * f.strain) if f.strain > 0 else np.inf
    if _is(code, st.not_finite):
        return NoEquilibriumError(
            f"no finite equilibrium {f.where}: {_overflow_culprit(f)}; these inputs are outside what the "
            "model can represent"
        )
    if not (_is(code, st.not_physical) or _is(code, st.force_residual)):
        return None
    if ratio_resid > 0.1 * residual_tol and ratio_resid >= strain_resid:
        return NoEquilibriumError(
            f"at {_fmt_stress(f.sigma)} (density {float(params.density):.4g} kg/m^3) the uniform-stress "
            f"taper needs an area ratio of {_ratio_text(f.log_ratio)} between the anchor and GEO: too "
            f"large for float64 to resolve its force balance (nodal residual {max_resid:.3g} of the "
            f"anchor tension, tolerance residual_tol = {residual_tol:.3g}) {f.where}; raise the stress or lower the "
            "density"
        )
    if strain_resid > 0.1 * residual_tol:
        return NoEquilibriumError(
            f"the design strain sigma0/E = {f.strain:.3g} is too small for float64 to resolve the "
            f"springs' stretch at positions of {_fmt_km(f.reach)} (nodal residual {max_resid:.3g} of the "
            f"anchor tension, tolerance residual_tol = {residual_tol:.3g}) {f.where}; lower E (E = "
            f"{f.modulus:.3g} Pa), raise the stress, or raise residual_tol to accept it"
        )
    return None


def _overflow_culprit(f: _Facts) -> str:
    """What overflowed float64 in a configuration that is not finite."""
    if f.sigma > 1e150 or not np.isfinite(f.reach):
        return (
            f"the design stress {f.sigma:.3g} Pa (strain sigma0/E = {f.strain:.3g}, stretched length "
            f"{f.length * (1 + f.strain):.3g} m) overflows float64 in the node balance"
        )
    if f.log_ratio > 700:
        return f"the taper's area ratio {_ratio_text(f.log_ratio)} at GEO overflows float64"
    return (
        f"an area, mass or position overflowed float64 (design stress {f.sigma:.3g} Pa, "
        f"E {f.modulus:.3g} Pa, strain {f.strain:.3g})"
    )


def _not_physical_detail(params, eq, f: _Facts) -> str:
    """Which physical check a configuration that is not physical fails."""
    areas = np.asarray(eq.areas)
    masses = np.asarray(eq.node_masses)
    droop = float(eq.droop_angle_deg)
    if np.any(areas <= 0) or np.any(masses <= 0):
        i = int(np.argmax((areas <= 0) | np.append(masses <= 0, False)))
        return (
            f"boundary {i + 1} of {f.n + 1} gets a non-positive area: raise n (now {f.n}) or the stress "
            f"(continuum area ratio {_ratio_text(f.log_ratio)} at GEO)"
        )
    if float(eq.counterweight_mass) <= 0 or float(np.dot(_top_tension(eq), _top_force(eq, params))) <= 0:
        return (
            f"the counterweight's specific force at the top ({_fmt_km(np.linalg.norm(eq.positions[-1]))} "
            "from the centre) points against the last spring, so it cannot hold the tether"
        )
    return f"the droop angle {droop:.6g} deg is outside [0, {90 - abs(f.lat):g}] deg"


def _configuration_error(params, eq, f: _Facts, code: int, residual_tol) -> EquilibriumError | None:
    """The verdicts on the computed configuration: not physical, force residual, no tangency."""
    st = EquilibriumStatus
    if _is(code, st.not_physical):
        return NoEquilibriumError(f"no physical equilibrium {f.where}: {_not_physical_detail(params, eq, f)}")
    if _is(code, st.force_residual):
        return NoEquilibriumError(
            f"no equilibrium {f.where} to within residual_tol: the nodal force residual is "
            f"{float(eq.max_force_residual):.3g} of the anchor tension, above residual_tol = {residual_tol:.3g}"
        )
    if _is(code, st.no_tangency):
        return EquilibriumError(
            "max_latitude: the tangency condition has no root in [0.01, 89.99] deg "
            f"(design_stress = {f.sigma:.6g} Pa, n_segments = {f.n})"
        )
    return None


def _not_converged_error(params, eq, f: _Facts, residual_tol) -> EquilibriumError:
    limit = float(max_latitude(params, residual_tol=residual_tol, throw=False))
    lim_text = f"{limit:.4f} deg" if np.isfinite(limit) else "none found"
    status = EquilibriumStatus[eq.status]
    return EquilibriumError(
        f"equilibrium root find did not converge {f.where} after {int(eq.iterations)} Newton steps "
        f"(closure residual {abs(float(eq.closure_residual)):.3g} rad, maximum latitude {lim_text}; "
        f"status: {status or 'unknown'})"
    )


def infeasibility_error(
    params: TetherParams, equilibrium: Equilibrium, *, residual_tol: float = RESIDUAL_TOL
) -> EquilibriumError:
    """The exception, with a one-line physical reason, for one concrete equilibrium that is not feasible.

    The reason is computed from the values (the top's reach against r_GEO, the
    segments the taper needs, the maximum latitude, the taper's area ratio,
    the design strain), not just the status code. The verdicts are tried in
    order: the inputs alone, then float64's range, then the configuration;
    what is left is a root find that did not converge.
    """
    eq = equilibrium
    code = int(np.asarray(eq.status._value))
    f = _facts(params, eq)
    err = (
        _input_error(params, f, code, residual_tol)
        or _float64_error(params, eq, f, code, residual_tol)
        or _configuration_error(params, eq, f, code, residual_tol)
    )
    return err if err is not None else _not_converged_error(params, eq, f, residual_tol)


def _top_tension(eq):
    pos = np.asarray(eq.positions)
    return pos[-1] - pos[-2]


def _top_force(eq, params):
    return np.asarray(forces.specific_force(jnp.asarray(eq.positions[-1]), params.earth))


@eqx.filter_jit
def _max_latitude(params: TetherParams, rtol, atol, max_steps, residual_tol):
    def fn(lat, p):
        # Tangency: spring 1 leaves along the ground toward the equator.
        return closure_mismatch(p, lat, -(0.5 * jnp.pi - lat))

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
    tangent = build_equilibrium(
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
    value, tangent = _max_latitude(tide_free(params), rtol, atol, max_steps, float(residual_tol))
    ok = tangent.feasible
    if not throw:
        return jnp.where(ok, value, jnp.nan)
    if is_concrete(value):
        if not np.all(np.asarray(ok)):
            err = infeasibility_error(params, tangent, residual_tol=residual_tol)
            raise type(err)(f"max_latitude: {err}" if not str(err).startswith("max_latitude") else str(err))
        return value
    return tangent.status.error_if(value, ~ok)
