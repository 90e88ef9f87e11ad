"""Taper design: the least tether-plus-counterweight mass for a stress limit (issue 12, study 1).

The areas A_1..A_{n+1} are free (n + 1 parameters, scaled by T_1 / sigma_max);
the equilibrium of each trial taper comes from :func:`tether_jax.equilibrium.taper.solve_taper`
at the given anchor latitude and anchor tension T_1. Objective: tether plus
counterweight mass (its gradient in reverse mode, through the implicit root
find). Constraints: the stress |T_j| / A_j <= sigma_max in every spring (their
Jacobian in forward mode). Optimiser: SciPy's SLSQP (:mod:`tether_jax.design.optimize`).

The result is compared with the vertex where every stress constraint is
active, the uniform-stress taper (the classical optimum for a tether alone;
with a parked climber, the uniform-stress taper that carries the climber too,
found by the fixed-point iteration A_j <- |T_j| / sigma_max). With n + 1
constraints on n + 1 areas that vertex is one point, and it is the optimum
exactly when its KKT multipliers lambda = (dc/dA)^-T grad M are all >= 0;
lambda_j is the mass saved per unit relative raise of spring j's stress limit.
"""

from __future__ import annotations

import dataclasses
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._base.validate import check_int, check_nonnegative, check_positive, check_range
from ..equilibrium.taper import solve_taper
from ..equilibrium.uniform import solve_equilibrium
from ..physics.params import TetherParams
from .optimize import minimize

__all__ = ["design_taper", "uniform_stress_vertex"]


@eqx.filter_jit
def _evaluate(params, x, a_ref, lat, tension, climber, sigma_max):
    """(mass (kg), d mass / dx, constraints 1 - sigma_j / sigma_max, their Jacobian) at scaled areas x."""

    def solve(x):
        return solve_taper(
            params, x * a_ref, lat, tension, climber_mass=climber[0], climber_height=climber[1], throw=False
        )

    def mass(x):
        eq = solve(x)
        return jnp.where(eq.feasible, eq.total_mass, jnp.nan)

    def cons(x):
        return 1.0 - solve(x).stresses / sigma_max

    m, g = jax.value_and_grad(mass)(x)
    return m, g, cons(x), jax.jacfwd(cons)(x)


def _mass_numpy(params: TetherParams, areas, counterweight) -> float:
    """Tether plus counterweight mass summed in NumPy from the areas (MODEL.md 2)."""
    a = np.asarray(areas, dtype=float)
    seg = float(params.length) / params.n_segments
    return float(np.sum(0.5 * float(params.density) * seg * (a[:-1] + a[1:])) + float(counterweight))


def uniform_stress_vertex(params, lat, tension, sigma_max, climber, areas, max_iterations=500):
    """The taper with every spring at sigma_max (all constraints active), by A_j <- |T_j| / sigma_max.

    ``climber`` is (mass (kg), unstrained distance from the anchor (m)); ``areas`` the first guess
    (for example the uniform-stress taper without the climber). Returns (areas, iterations).
    """
    for k in range(max_iterations):
        eq = solve_taper(params, areas, lat, tension, climber_mass=climber[0], climber_height=climber[1])
        new = eq.tensions / sigma_max
        change = float(jnp.max(jnp.abs(new / areas - 1.0)))
        areas = new
        if change < 1e-14:
            return areas, k + 1
    raise RuntimeError(
        f"design_taper: the uniform-stress vertex did not converge in {max_iterations} iterations"
    )


def _check(
    n_segments, latitude_deg, sigma_max, anchor_tension, climber_mass, climber_height, length, fraction
):
    check_int("n_segments", n_segments, 2, 5000)
    check_range("latitude_deg", latitude_deg, -89.0, 89.0, "deg")
    check_positive("sigma_max", sigma_max, "Pa")
    check_positive("anchor_tension", anchor_tension, "N")
    check_nonnegative("climber_mass", climber_mass, "kg")
    check_range("climber_height", climber_height, 0.0, length, "m")
    check_range("start_stress_fraction", fraction, 0.1, 1.0)


def _optimise(fn, x0, max_iterations, tol, restarts) -> dict:
    """SLSQP on the scaled areas, run again from where it stopped (at most ``restarts`` times) until it succeeds."""
    bounds = [(0.05, 50.0)] * x0.size
    run = minimize(fn, x0, kind="ineq", bounds=bounds, max_iterations=max_iterations, tol=tol)
    for _ in range(restarts):
        # SLSQP can stop on a failed line search next to the vertex with a constraint off by
        # ~1e-6; a fresh start from there (a new quadratic model) sometimes finishes the job.
        if run["success"] or run["iterations"] >= max_iterations:
            break
        again = minimize(fn, run["x"], kind="ineq", bounds=bounds, max_iterations=max_iterations, tol=tol)
        again.update(
            iterations=run["iterations"] + again["iterations"],
            evaluations=run["evaluations"] + again["evaluations"],
            wall_s=run["wall_s"] + again["wall_s"],
            restarts=run.get("restarts", 0) + 1,
        )
        run = again
    return run


def _vertex_comparison(params, lat, tension, sigma_max, climber, args, areas, m_final):
    """(the comparison with the all-active vertex, the vertex's areas): module docstring."""
    a_ref = tension / sigma_max
    classical = solve_equilibrium(
        dataclasses.replace(params, design_stress=sigma_max, anchor_area=a_ref), lat
    )
    if float(climber[0]) > 0:
        v_areas, v_iter = uniform_stress_vertex(params, lat, tension, sigma_max, climber, classical.areas)
    else:
        v_areas, v_iter = classical.areas, 0
    m_v, g_v, _, jac_v = _evaluate(params, v_areas / a_ref, *args)
    lam = np.linalg.solve(np.asarray(jac_v).T, np.asarray(g_v))  # grad M = sum lambda_j grad c_j
    plain = solve_taper(
        params, classical.areas, lat, tension, climber_mass=climber[0], climber_height=climber[1], throw=False
    )
    comparison = dict(
        mass=float(m_v),
        iterations=v_iter,
        optimum_over_vertex_minus_1=m_final / float(m_v) - 1.0,
        max_area_deviation=float(jnp.max(jnp.abs(areas / v_areas - 1.0))),
        multipliers_min_kg=float(lam.min()),
        multipliers_max_kg=float(lam.max()),
        multipliers_sum_kg=float(lam.sum()),
        classical_mass=float(classical.tether_mass + classical.counterweight_mass),
        classical_max_stress_over_sigma_max=float(jnp.max(plain.stresses) / sigma_max),
    )
    return comparison, v_areas


def design_taper(
    n_segments: int = 50,
    latitude_deg: float = 30.0,
    *,
    sigma_max: float | None = None,
    anchor_tension: float | None = None,
    climber_mass: float = 0.0,
    climber_height: float = 1.0e7,
    start_stress_fraction: float = 0.8,
    max_iterations: int = 100,
    tol: float = 1e-10,
    objective_scale: float = 1.0,
    restarts: int = 2,
    params: TetherParams | None = None,
) -> dict:
    """Minimise tether + counterweight mass over the areas, with every stress <= sigma_max.

    Args:
        n_segments: n (the design has n + 1 areas); ignored if ``params`` is given.
        latitude_deg: anchor latitude (deg).
        sigma_max: the stress limit (Pa); default ``params.design_stress`` (60 GPa).
        anchor_tension: T_1 (N); default sigma_max times ``params.anchor_area`` (300 kN).
        climber_mass, climber_height: a parked climber (kg) at this unstrained
            distance along the tether from the anchor (m); mass 0 for none.
        start_stress_fraction: the start is the uniform-stress taper at this
            fraction of sigma_max with the same anchor tension (feasible, heavier).
        max_iterations, tol: SLSQP's iteration limit and ftol (on the scaled mass).
        objective_scale: SLSQP sees mass / start mass times this times n + 1.
        restarts: SLSQP runs again from where it stopped, at most this often, until it succeeds.
        params: the tether (E, density, length, n, earth); default the paper's.

    Returns a JSON-able dict: objective_initial, objective_final,
    objective_resolved (kg; the last re-solved from scratch at the optimum and
    summed in NumPy), constraints, iterations, wall_s, the design, and the
    comparison with the uniform-stress vertex (module docstring).
    """
    params = params if params is not None else TetherParams(n_segments=n_segments)
    sigma_max = float(params.design_stress) if sigma_max is None else sigma_max
    tension = sigma_max * float(params.anchor_area) if anchor_tension is None else anchor_tension
    length = float(params.length)
    _check(params.n_segments, latitude_deg, sigma_max, tension, climber_mass, climber_height, length,
           start_stress_fraction)  # fmt: skip
    t_start = time.perf_counter()
    sigma_max, tension, lat = float(sigma_max), float(tension), float(latitude_deg)
    climber = (jnp.asarray(float(climber_mass)), jnp.asarray(float(climber_height)))
    a_ref = tension / sigma_max
    s0 = start_stress_fraction * sigma_max
    start = solve_equilibrium(dataclasses.replace(params, design_stress=s0, anchor_area=tension / s0), lat)
    x0 = np.asarray(start.areas) / a_ref
    args = (jnp.asarray(a_ref), jnp.asarray(lat), jnp.asarray(tension), climber, jnp.asarray(sigma_max))
    m0 = float(_evaluate(params, jnp.asarray(x0), *args)[0])

    # The optimum is a vertex of the stress constraints (all active, module docstring); SLSQP's first
    # quadratic model has a unit Hessian, so the mass is scaled to make its first step reach them.
    scale = objective_scale * x0.size / m0

    def fn(x):
        m, g, c, jac = _evaluate(params, jnp.asarray(x), *args)
        return m * scale, np.asarray(g) * scale, c, jac

    run = _optimise(fn, x0, max_iterations, tol, restarts)
    areas = jnp.asarray(run["x"] * a_ref)
    m_final = float(_evaluate(params, jnp.asarray(run["x"]), *args)[0])
    # From scratch: a fresh equilibrium of the optimal areas (it must be feasible), masses summed in NumPy.
    fresh = solve_taper(
        params, areas, lat, tension, climber_mass=float(climber_mass), climber_height=float(climber_height)
    )
    resolved = _mass_numpy(params, areas, fresh.counterweight_mass)
    ratio = np.asarray(fresh.stresses) / sigma_max
    uniform, v_areas = _vertex_comparison(params, lat, tension, sigma_max, climber, args, areas, m_final)
    return dict(
        study="taper",
        objective="tether + counterweight mass (kg)",
        n_segments=params.n_segments,
        latitude_deg=lat,
        length_m=length,
        sigma_max_pa=sigma_max,
        anchor_tension_n=tension,
        climber_mass_kg=float(climber_mass),
        climber_height_m=float(climber_height),
        objective_initial=m0,
        objective_final=m_final,
        objective_resolved=resolved,
        constraints=dict(
            max_stress_over_sigma_max=float(ratio.max()),
            min_stress_over_sigma_max=float(ratio.min()),
            active=int(np.sum(ratio > 1.0 - 1e-6)),
            count=int(ratio.size),
            force_residual=float(fresh.max_force_residual),
        ),
        iterations=run["iterations"],
        evaluations=run["evaluations"],
        restarts=run.get("restarts", 0),
        success=run["success"],
        message=run["message"],
        wall_s=time.perf_counter() - t_start,
        optimizer_wall_s=run["wall_s"],
        uniform_stress=uniform,
        design=dict(
            areas_m2=[float(a) for a in np.asarray(areas)],
            stress_over_sigma_max=[float(r) for r in ratio],
            tether_mass_kg=float(fresh.tether_mass),
            counterweight_mass_kg=float(fresh.counterweight_mass),
            droop_angle_deg=float(fresh.droop_angle_deg),
            start_areas_m2=[float(a) for a in np.asarray(start.areas)],
            uniform_areas_m2=[float(a) for a in np.asarray(v_areas)],
        ),
    )
