"""Climb design (issue 12, study 3): a speed profile that leaves the counterweight quieter after arrival.

The paper's half-sine profile (36)-(37) is shaped during its cruise by smooth
zero-mean harmonics (:class:`tether_jax.physics.control.ShapedSpeedProfile`: 2K
coefficients; the ramps, the distance to GEO and so the trip time are the
paper's exactly). The objective is the counterweight's residual oscillation
after arrival, ``residual_rms`` of :func:`tether_jax.simulation.objective.climb_outputs`
(sqrt(2) x the RMS of its lateral and vertical displacement about their means
over the parked window, combined in quadrature: smooth, unlike a peak-to-peak).
SciPy's SLSQP minimises it with the gradient from JAX (the checkpointed reverse
adjoint: one ``jax.grad``, the default; or forward mode: one ``jax.jvp`` per
coefficient), in the box |s_k|, |c_k| <= ``bound`` and with the cruise speed
factor 1 + m(u) within ``speed_factor`` (default 0.25-2: the climber keeps
climbing, at most twice its cruise speed; linear constraints on 401 points,
m being linear in the coefficients). Until 2026-12-17 the search space was the
box alone with 2 K bound < 0.9, a sufficient condition for 1 + m > 0.1 that
is far from necessary (its corners keep 1 + m >= 0.52): the optimum sat at the
box's corners. The report says which constraints are active at the optimum
(``active``, ``interior``). Defaults (issue 20 item 7): n = 250 on the
Rosenbrock-W engine (``DESIGN_CASE``), reverse mode.

The optimum is then re-simulated from scratch with :func:`tether_jax.climb`
(the chunked simulator, its own start state and contact search, no events), at
the design's n (``objective_resolved``) and, if asked, at a larger n (the
paper's n = 1000) for both the paper's profile and the optimum.

Units: SI inside (s, m, m/s); the report gives km and h where named so.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..integrate.options import as_options
from ..physics.climber import Climber
from ..physics.control import ShapedSpeedProfile, SpeedProfile
from ..physics.params import TetherParams
from ..simulation.objective import ClimbProblem, climb_jvp, climb_value_and_grad
from ..simulation.rosw_traced import MAX_STRETCH, plan_stale

__all__ = ["climb_case", "design_climb", "resimulate_climb"]

HOUR = 3600.0


def climb_case(
    n_segments: int = 20,
    latitude: float = 30.0,
    *,
    speed: float = 50.0,
    mass: float = 1000.0,
    harmonics: int = 2,
    distance: float | None = None,
    accel_distance: float | None = None,
    residual_time: float = 140 * HOUR,
    saves: int = 300,
    solver: str = "tsit5",
    rtol: float = 1e-8,
    atol: float = 1.0,
    adjoint: str = "forward",
    checkpoints: int = 64,
    max_steps: int = 500_000,
):
    """(params, climber, problem) of a climb design: the paper's climber with a flat shaped profile.

    ``distance`` None: to the GEO radius (the paper's case; the distance is then
    recomputed from the equilibrium inside the objective); else this many m
    along the tether. ``accel_distance`` None: the paper's 25 km scaled by
    speed / 50 m/s (so T_a = 1000 s).
    """
    from ..equilibrium.uniform import solve_equilibrium
    from ..simulation.climb_setup import PAPER_START, paper_climber

    n_segments = int(n_segments)
    if n_segments < 2:
        raise ValueError(f"n_segments = {n_segments} is invalid: valid range is [2, inf)")
    if int(harmonics) != harmonics or harmonics < 1:
        raise ValueError(f"harmonics = {harmonics!r} is invalid: an integer >= 1")
    params = TetherParams(n_segments=n_segments)
    ha = 25e3 * speed / 50.0 if accel_distance is None else accel_distance
    if distance is None:
        eq = solve_equilibrium(params, latitude)
        base = paper_climber(eq, params, speed=speed, mass=mass, accel_distance=ha).profile
    else:
        base = SpeedProfile(distance=distance, cruise_speed=speed, accel_distance=ha)
    climber = Climber(ShapedSpeedProfile.flat(base, int(harmonics)), mass=mass, start_distance=PAPER_START)
    problem = ClimbProblem(
        latitude_deg=latitude,
        residual_time=float(residual_time),
        to_geo=distance is None,
        solver=solver,
        rtol=rtol,
        atol=atol,
        saves=saves,
        max_steps=max_steps,
        adjoint=adjoint,
        checkpoints=checkpoints,
    )
    return params, climber, problem


def _with_coefficients(climber: Climber, x) -> Climber:
    k = climber.profile.sine.shape[0]
    x = jnp.asarray(x, jnp.float64)
    return eqx.tree_at(lambda c: (c.profile.sine, c.profile.cosine), climber, (x[:k], x[k:]))


def _objective_and_gradient(params, climber, problem, x):
    """(residual_rms (m), its gradient in the 2K coefficients, outputs) at coefficients x."""
    climber = _with_coefficients(climber, x)
    if problem.adjoint == "reverse":
        out, (_, g) = climb_value_and_grad(params, climber, problem)
        grad = np.concatenate([np.asarray(g.profile.sine), np.asarray(g.profile.cosine)])
    else:
        zero_p = jax.tree_util.tree_map(jnp.zeros_like, params)
        grad = np.zeros(x.shape[0])
        for i in range(x.shape[0]):
            d = _with_coefficients(jax.tree_util.tree_map(jnp.zeros_like, climber), np.eye(x.shape[0])[i])
            out, tangents = climb_jvp(params, climber, problem, zero_p, d)
            grad[i] = float(tangents["residual_rms"])
    if not bool(out.successful):
        from ..integrate.diagnosis import SimulationError

        raise SimulationError(
            f"the climb failed at coefficients {np.asarray(x).tolist()} (diffrax result not successful, "
            "or the equilibrium infeasible): raise max_steps or narrow the bounds"
        )
    return float(out.residual_rms), grad, out


def resimulate_climb(params: TetherParams, climber: Climber, problem: ClimbProblem, **climb_kwargs) -> dict:
    """Re-simulate a climb design from scratch with :func:`tether_jax.climb` and compute its objective.

    The distance to GEO is recomputed at ``params``' n (as the paper's climber);
    the objective is ``residual_rms`` from the simulator's own track (every
    track save in the parked window, trapezoid means). ``climb_kwargs`` go to
    :func:`tether_jax.climb` (default: the problem's solver and tolerances).
    Returns a dict (residual_rms, its lateral and vertical parts, max_lateral
    (m), steps, wall_s, and the parked series for figures).
    """
    from ..equilibrium.uniform import solve_equilibrium
    from ..simulation.climb_setup import paper_climber
    from ..simulation.climbing import climb

    eq = solve_equilibrium(params, float(problem.latitude_deg))
    profile = climber.profile
    if problem.to_geo:
        base = paper_climber(
            eq,
            params,
            speed=float(profile.cruise_speed),
            accel_distance=float(profile.accel_distance),
            decel_time=float(profile.decel_time),
        ).profile
        profile = ShapedSpeedProfile(base, profile.sine, profile.cosine)
    flat = not (np.any(np.asarray(profile.sine)) or np.any(np.asarray(profile.cosine)))
    if flat:  # the paper's profile itself: the native kernel may step it
        profile = profile.base
    # Saves at least as dense as the objective's (the trapezoid means then agree).
    spacing = min(120.0, problem.residual_time / (problem.saves - 1))  # and the Hermite steps short
    kw = dict(
        solver=problem.solver, rtol=problem.rtol, atol=problem.atol, progress=False, save_interval=spacing
    )
    kw.update(climb_kwargs)
    t0 = time.perf_counter()
    c = climb(
        params, eq, Climber(profile, mass=climber.mass), residual_time=problem.residual_time, **as_options(kw)
    )
    wall = time.perf_counter() - t0
    t_arr = float(profile.end_time)
    parked = c.ts >= t_arr
    ts = c.ts[parked]
    lat, vert = c.counterweight_lateral[parked], c.counterweight_vertical[parked]
    # The objective's own times (the window from the arrival exactly), by cubic
    # Hermite interpolation of the track's counterweight displacement and velocity.
    t_obj = t_arr + np.linspace(0.0, 1.0, problem.saves) * problem.residual_time
    axes = np.stack([np.array([0.0, 1.0, 0.0]), np.asarray(c.vertical)])
    x = _hermite(
        c.ts,
        c.track["counterweight_displacement"] @ axes.T,
        c.track["counterweight_velocity"] @ axes.T,
        t_obj,
    )
    rms = [_rms_amplitude(t_obj, x[:, i]) for i in range(2)]
    return {
        "residual_rms": math.hypot(*rms),
        "residual_rms_lateral": rms[0],
        "residual_rms_vertical": rms[1],
        "residual_amplitude_lateral": float(c.residual_amplitude("lateral")),
        "residual_amplitude_vertical": float(c.residual_amplitude("vertical")),
        "max_lateral": float(np.max(c.track["max_lateral"])),
        "solver": str(c.stats["solver"]),
        "steps": int(c.stats["steps"]),
        "native": bool(c.stats["native"]),
        "wall_s": wall,
        "series": {
            "t_h": ((ts - ts[0]) / HOUR).tolist(),
            "lateral_m": lat.tolist(),
            "vertical_m": vert.tolist(),
        },
    }


def _hermite(ts, x, v, t):
    """Cubic Hermite interpolation of samples x (T, m) with derivatives v at times ts, at times t."""
    i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, ts.size - 2)
    h = (ts[i + 1] - ts[i])[:, None]
    s = ((t - ts[i])[:, None]) / h
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * x[i] + h10 * h * v[i] + h01 * x[i + 1] + h11 * h * v[i + 1]


def _rms_amplitude(t, x) -> float:
    """sqrt(2) x the RMS of x about its trapezoid mean over t (as climb_objective's, for any sampling)."""
    span = t[-1] - t[0]
    mean = np.trapezoid(x, t) / span
    return float(np.sqrt(2.0 * np.trapezoid((x - mean) ** 2, t) / span))


#: the design's defaults (issue 20 item 7): n = 250 on the Rosenbrock-W engine with reverse gradients
DESIGN_SEGMENTS = 250
DESIGN_CASE = {"solver": "ros2w"}
#: the cruise speed factor 1 + m(u) is kept within [MIN_SPEED_FACTOR, MAX_SPEED_FACTOR] (the climber
#: keeps climbing, at no more than twice its cruise speed), on CONSTRAINT_POINTS points of the cruise
MIN_SPEED_FACTOR = 0.25
MAX_SPEED_FACTOR = 2.0
CONSTRAINT_POINTS = 401


def design_climb(
    n_segments: int = DESIGN_SEGMENTS,
    latitude: float = 30.0,
    *,
    speed: float = 50.0,
    mass: float = 1000.0,
    harmonics: int = 2,
    bound: float = 1.0,
    speed_factor: tuple = (MIN_SPEED_FACTOR, MAX_SPEED_FACTOR),
    maxiter: int = 25,
    mode: str = "reverse",
    resimulate_segments: int | None = 1000,
    case: dict | None = None,
    max_replans: int = 2,
) -> dict:
    """Optimise the cruise's shape for the least residual oscillation after arrival (JSON-able dict).

    Args:
        n_segments: n of the design (the optimisation).
        latitude: anchor latitude (deg).
        speed, mass: the climber's cruise speed (m/s) and mass (kg); the trip
            time is the paper's profile's at this speed, to the GEO radius.
        harmonics: K (2K coefficients).
        bound: the box |s_k|, |c_k| <= bound.
        speed_factor: (low, high): the cruise speed factor 1 + m(u) is kept within it on
            CONSTRAINT_POINTS points of the cruise (linear constraints: m is linear in the
            coefficients), 0.1 < low < 1 < high. The search space is the box and these bounds;
            the report says which of them are active at the optimum (``active``).
        maxiter: SLSQP's iteration limit (per round).
        mode: "forward" (one jvp per coefficient) or "reverse" (one checkpointed grad).
        resimulate_segments: also re-simulate the paper's profile and the
            optimum from scratch at this n with :func:`tether_jax.climb`
            (its default solver: ros2w at n >= 500); None: skip.
        case: more keyword arguments of :func:`climb_case` (distance,
            residual_time, saves, solver, rtol, atol, ...); default ``DESIGN_CASE``
            (ros2w at its 100 s steps).
        max_replans: ros2w: the step plan is made at the paper's profile and moves with its events;
            when the optimum's own plan crosses other nodes, orders its events otherwise, has
            10 % more steps, or the design stretches an interval between two crossings by more than
            MAX_STRETCH (its steps then lengthen by as much), the plan is made again there and the search goes on from the
            optimum, at most this many times.

    Returns:
        objective_initial, objective_final, objective_resolved (m: the paper's
        profile, the optimum, the optimum re-simulated by tj.climb at
        ``n_segments``), constraints, iterations, evaluations, wall_s, the
        coefficients, the history, and ``resimulated`` (at ``resimulate_segments``).
    """
    _check_design(mode, harmonics, bound, maxiter, speed_factor)
    start = time.perf_counter()
    params, climber, problem = climb_case(
        n_segments, latitude, speed=speed, mass=mass, harmonics=harmonics, adjoint=mode,
        **(DESIGN_CASE if case is None else case),
    )
    # ros2w: one step plan at the paper's profile serves the search (its grid moves with its
    # events), so that every evaluation runs the one compiled derivative; re-planned at the optimum
    # when the design moved its events too far for that plan
    problem = problem.planned(params, climber)
    opt = _optimise(params, climber, problem, harmonics, bound, maxiter, speed_factor)
    replans = 0
    while replans < max_replans and (fresh := _fresh_plan(params, _with_coefficients(climber, opt.x), problem)):
        replans += 1
        problem = fresh
        more = _optimise(
            params, climber, problem, harmonics, bound, maxiter, speed_factor, x0=opt.x, scale=(opt.j0, opt.out0)
        )
        opt = more._replace(
            j0=opt.j0,
            out0=opt.out0,
            history=opt.history + more.history,
            rounds=opt.rounds + 1,
            iterations=opt.iterations + more.iterations,
        )
    best = _with_coefficients(climber, opt.x)
    resolved = resimulate_climb(params, best, problem)
    report = {
        "study": "climb",
        "n_segments": int(n_segments),
        "latitude_deg": float(latitude),
        "speed_m_s": float(speed),
        "mass_kg": float(mass),
        "harmonics": int(harmonics),
        "mode": mode,
        **_optimum_report(opt, best, problem, harmonics, bound, speed_factor, resolved["residual_rms"]),
        "replans": replans,
        "resolved": {k: v for k, v in resolved.items() if k != "series"},
    }
    if resimulate_segments is not None:
        report["resimulated"] = _resimulated(climber, best, problem, opt.x, int(resimulate_segments))
    report["wall_s"] = time.perf_counter() - start
    return report


def _check_design(mode: str, harmonics: int, bound: float, maxiter, speed_factor) -> None:
    """The design's own arguments, before any compilation (climb_case checks the climb's)."""
    if mode not in ("forward", "reverse"):
        raise ValueError(f"mode = {mode!r} is invalid: valid values are 'forward', 'reverse'")
    if not (math.isfinite(bound) and bound > 0):
        raise ValueError(f"bound = {bound} is invalid: valid range is (0, inf)")
    low, high = speed_factor
    if not (0.1 < low < 1.0 < high and math.isfinite(high)):
        raise ValueError(
            f"speed_factor = ({low}, {high}) is invalid: valid range is 0.1 < low < 1 < high < inf "
            "(the cruise speed factor 1 + m(u); 0.1 is ShapedSpeedProfile's floor)"
        )
    if int(maxiter) != maxiter or maxiter < 1:
        raise ValueError(f"maxiter = {maxiter!r} is invalid: an integer >= 1")


def _modulation_matrix(climber: Climber, points: int) -> np.ndarray:
    """(points, 2K): m(u_i) per unit coefficient (m is linear in them), u on [0, 1]."""
    u = np.linspace(0.0, 1.0, points)
    k2 = 2 * climber.profile.sine.shape[0]
    return np.stack(
        [np.asarray(_with_coefficients(climber, np.eye(k2)[i]).profile.modulation(jnp.asarray(u))) for i in range(k2)],
        axis=1,
    )


def _fresh_plan(params, climber: Climber, problem):
    """The problem re-planned at this design when the ros2w plan made at the paper's profile is
    stale for it (:func:`tether_jax.simulation.rosw_traced.plan_stale`), else None (also for a
    problem without a plan)."""
    if problem.plan is None:
        return None
    fresh = dataclasses.replace(problem, plan=None).planned(params, climber)
    return fresh if plan_stale(problem.plan, fresh.plan, MAX_STRETCH) is not None else None


class _Optimum(NamedTuple):
    """What SLSQP found: its result, the optimum x, the objectives and outputs at x0 and x, the history."""

    result: object
    x: np.ndarray
    j0: float
    out0: object
    j_final: float
    out: object
    history: list
    rounds: int = 1
    iterations: int = 0  # SLSQP's iterations over all rounds


def _optimise(
    params, climber, problem, harmonics: int, bound: float, maxiter, speed_factor, x0=None, scale=None
) -> _Optimum:
    """SLSQP on the objective scaled by its value at the paper's profile (x = 0), in the box |x| <= bound
    and with the cruise speed factor within ``speed_factor`` (linear constraints)."""
    from scipy.optimize import minimize

    from .optimize import evaluation_bar

    history: list[dict] = []
    cache: dict = {}
    bar = evaluation_bar(2 * int(maxiter) + 2, f"climb design n = {params.n_segments}")

    def evaluate(x):
        key = np.asarray(x, float).tobytes()
        if key not in cache:
            j, g, out = _objective_and_gradient(params, climber, problem, np.asarray(x, float))
            history.append(
                {"x": np.asarray(x).tolist(), "objective": j, "gradient_norm": float(np.linalg.norm(g))}
            )
            cache[key] = (j, g, out)
            bar.update(1)
            bar.set_postfix(residual_km=f"{j / 1e3:.4g}", best_km=f"{min(h['objective'] for h in history) / 1e3:.4g}")
        return cache[key]

    zero = np.zeros(2 * harmonics)
    # a later round (re-planned) keeps the first round's scale: no evaluation at x = 0 again
    j0, out0 = scale if scale is not None else evaluate(zero)[::2]
    start = zero if x0 is None else np.asarray(x0, float)
    m = _modulation_matrix(climber, CONSTRAINT_POINTS)
    low, high = speed_factor

    def fun(x):
        j, g, _ = evaluate(x)
        return j / j0, g / j0

    result = minimize(
        fun,
        start,
        jac=True,
        method="SLSQP",
        bounds=[(-bound, bound)] * zero.size,
        constraints=[
            {"type": "ineq", "fun": lambda x: m @ x - (low - 1.0), "jac": lambda x: m},
            {"type": "ineq", "fun": lambda x: (high - 1.0) - m @ x, "jac": lambda x: -m},
        ],
        options={"maxiter": int(maxiter), "ftol": 1e-6},
    )
    x = np.asarray(result.x)
    j_final, _, out = evaluate(x)
    bar.close()
    return _Optimum(result, x, j0, out0, j_final, out, history, iterations=int(result.nit))


def _optimum_report(
    opt: _Optimum, best: Climber, problem, harmonics: int, bound: float, speed_factor, resolved_rms
) -> dict:
    """The report's entries on the optimum: objectives, coefficients, constraints, convergence, settings."""
    result, x, out, out0 = opt.result, opt.x, opt.out, opt.out0
    u = np.linspace(0.0, 1.0, 2001)
    factor = 1.0 + np.asarray(best.profile.modulation(u))
    low, high = speed_factor
    # a constraint is active where the optimum sits on it (to 1e-3 of its range)
    active = {
        "coefficients_at_bound": int(np.sum(np.abs(x) >= bound * (1 - 1e-3))),
        "speed_floor": bool(np.min(factor) <= low + 1e-3 * (1 - low)),
        "speed_cap": bool(np.max(factor) >= high - 1e-3 * (high - 1)),
    }
    return {
        "objective": "residual_rms (m): sqrt(2) x RMS of the counterweight's lateral and vertical displacement "
        "about their means over the parked window, in quadrature",
        "objective_initial": opt.j0,
        "objective_final": opt.j_final,
        "objective_resolved": resolved_rms,
        "improvement": 1.0 - opt.j_final / opt.j0,
        "sine": x[:harmonics].tolist(),
        "cosine": x[harmonics:].tolist(),
        "constraints": {
            "trip_time_h": float(out.trip_time) / HOUR,
            "trip_time_paper_h": float(out0.trip_time) / HOUR,
            "min_speed_factor": float(np.min(factor)),
            "max_speed_factor": float(np.max(factor)),
            "coefficient_bound": float(bound),
            "speed_factor_bounds": [float(low), float(high)],
            "max_abs_coefficient": float(np.max(np.abs(x))),
            "max_lateral_m": float(out.max_lateral),
            "max_lateral_paper_m": float(out0.max_lateral),
        },
        "active": active,
        "interior": not (active["coefficients_at_bound"] or active["speed_floor"] or active["speed_cap"]),
        "iterations": int(opt.iterations),
        "rounds": int(opt.rounds),
        "evaluations": len(opt.history),
        "optimizer": f"scipy SLSQP: {result.message}",
        # SLSQP's verdict (its iterates keep the box; the linear speed bounds hold at the end)
        "converged": bool(result.success),
        "convergence": "converged"
        if result.success
        else f"SLSQP stopped after {int(result.nit)} iterations: {result.message}",
        "history": opt.history,
        "settings": {
            "solver": problem.solver,
            "rtol": problem.rtol,
            "atol_m": problem.atol,
            "residual_time_h": problem.residual_time / HOUR,
            "saves": problem.saves,
        },
    }


def _resimulated(climber: Climber, best: Climber, problem, x, n_segments: int) -> dict:
    """The paper's profile and the optimum re-simulated from scratch at ``n_segments`` by tj.climb's
    default solver ("auto": ros2w at n >= 500, else Dopri8 at rtol 1e-8, atol 1 m), the same for both."""
    big = TetherParams(n_segments=n_segments)
    flat = _with_coefficients(climber, np.zeros_like(x))
    kw = dict(solver="auto", rtol=1e-8, atol=1.0)
    sim = {
        "n_segments": n_segments,
        "paper": resimulate_climb(big, flat, problem, **kw),
        "optimum": resimulate_climb(big, best, problem, **kw),
    }
    sim["improvement"] = 1.0 - sim["optimum"]["residual_rms"] / sim["paper"]["residual_rms"]
    return sim
