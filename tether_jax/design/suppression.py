"""Suppression design by gradients (issue 21 item 2): climber motion, anchor motion, dampers, or all three.

The objective is the counterweight's residual oscillation over the parked
window, ``residual_rms`` of :func:`tether_jax.simulation.objective.climb_outputs`
(sqrt(2) x the RMS of its lateral and vertical displacement about their means,
in quadrature), on the Rosenbrock-W engine (``ClimbProblem(solver="ros2w",
adjoint="reverse")``, planned outside ``jit`` at the nominal inputs). SciPy's
L-BFGS-B minimises it, fed with ``jax.value_and_grad`` of that traced climb
(one compilation per case: :func:`_value_and_grad` is a module-level
``eqx.filter_jit``), its iterations capped.

Every bound holds by construction; x = 0 is "no suppression" for every means:

* profile (:class:`tether_jax.physics.profiles.ReversingSpeedProfile`, K sine
  and K cosine coefficients and the stretch s): a_k = A x_k with the box
  |x_k| <= 1 (A = ``SuppressionBounds.profile_coefficient``, default 0.05 of
  v_c T: enough to pause and reverse), s = F x_s with 0 <= x_s <= 1 (F the
  trip-time bound): L-BFGS-B never leaves its box.
* anchor (:class:`tether_jax.physics.anchor.AnchorMotion`, 4K coefficients in
  metres, on the window [0, arrival]: the platform is back at rest when the
  parked window starts, so the residual is the tether's free swing): the raw
  coefficients c = D_max z give offsets e, n and a speed on a fixed grid of
  the window (the basis is linear: two matrices); with r = max(max|e|/D',
  max|n|/D', max speed/V') (D' = 0.99 D_max, V' = 0.99 V_max), the
  coefficients are c tanh(r)/r: the largest offset and speed of the motion
  are then tanh(r) < 1 times D', V' on that grid (checked at the end on the
  4001-point grid of :meth:`AnchorMotion.max_offset_and_speed`).
* dampers (:class:`tether_jax.physics.dampers.Dampers`) on three springs:
  spring 0 (at the anchor), the spring that holds the GEO radius and the
  last one (at the counterweight); c_j = (M_max / mu_d) x_j / (1 + sum x),
  x_j >= 0, so the patches' mass mu_d sum c_j = M_max S/(1 + S) < M_max.
  The mass sits on the nodes (:func:`tether_jax.physics.dampers.with_dampers`);
  the reference configuration is not re-solved, so a design that adds mass
  pays for the sag it starts: the gradient sees it.

Units: SI inside (s, m, kg); reports name km and h where they use them.
"""

from __future__ import annotations

import dataclasses
import math
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..physics.anchor import DEFAULT_MAX_ANCHOR_OFFSET, DEFAULT_MAX_ANCHOR_SPEED, AnchorMotion
from ..physics.climber import Climber
from ..physics.dampers import DEFAULT_MASS_PER_COEFFICIENT, Dampers
from ..physics.params import TetherParams
from ..physics.profiles import DEFAULT_MAX_TRIP_INCREASE, ReversingSpeedProfile
from ..physics.suppression import Suppression
from ..simulation.objective import ClimbProblem, climb_outputs
from .suppression_map import anchor_basis, damper_springs, design_at

__all__ = [
    "MEANS",
    "SuppressionBounds",
    "SuppressionDesign",
    "SuppressionSetup",
    "damper_springs",
    "design_at",
    "design_suppression",
    "evaluate",
    "rebuild_at",
    "resimulate_suppression",
    "suppression_setup",
]

HOUR = 3600.0
#: the means a design can move
MEANS = ("profile", "anchor", "dampers", "all")
#: K of the profile's and the anchor's series on the climb window: sin(K pi u) sin^3(pi u) reaches
#: (K + 3) / 2 cycles over it, so K = 18 (10.5 cycles, 19 h) reaches the in-plane pendular mode
#: (23.6 h at 30 deg: 8.6 cycles of the 204 h climb at 50 m/s); K = 3 (until 2026-12-17) reached
#: periods >= 68 h only, and no means moved the vertical swing (docs/suppression.md)
DEFAULT_HARMONICS = 18


@dataclasses.dataclass(frozen=True)
class SuppressionBounds:
    """The bounds of a design (SI), checked on construction with one line each.

    Attributes:
        max_anchor_offset: D_max (m), the bound on |e| and |n|.
        max_anchor_speed: V_max (m/s), the bound on sqrt(e'^2 + n'^2).
        max_trip_increase: F, the trip time at most (1 + F) times the paper profile's.
        max_damper_mass: M_max (kg), the bound on the patches' mass mu_d sum c_j.
        profile_coefficient: A, the bound on |a_k|, |b_k| of the reversing profile (units of v_c T).
        mass_per_coefficient: mu_d (s), the patches' mass per unit damping coefficient.
    """

    max_anchor_offset: float = DEFAULT_MAX_ANCHOR_OFFSET
    max_anchor_speed: float = DEFAULT_MAX_ANCHOR_SPEED
    max_trip_increase: float = DEFAULT_MAX_TRIP_INCREASE
    max_damper_mass: float = 1000.0
    profile_coefficient: float = 0.05
    mass_per_coefficient: float = DEFAULT_MASS_PER_COEFFICIENT

    def __post_init__(self):
        for name, unit in (
            ("max_anchor_offset", "m"),
            ("max_anchor_speed", "m/s"),
            ("max_damper_mass", "kg"),
            ("profile_coefficient", ""),
            ("mass_per_coefficient", "s"),
        ):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SuppressionBounds.{name} = {v} is invalid: valid range is (0, inf) {unit}".rstrip())
        f = float(self.max_trip_increase)
        if not (math.isfinite(f) and 0 <= f <= 1):
            raise ValueError(f"SuppressionBounds.max_trip_increase = {f} is invalid: valid range is [0, 1]")


class SuppressionSetup(eqx.Module):
    """One case's fixed inputs: the tether, the templates (x = 0), the anchor's grid basis, the problem."""

    params: TetherParams
    climber: Climber
    suppression: Suppression | None
    basis: jax.Array  # (G, 2K) offsets per metre of (sine, cosine) coefficients
    rate_basis: jax.Array  # (G, 2K) d/du of the same
    means: tuple = eqx.field(static=True)
    sizes: tuple = eqx.field(static=True)
    springs: tuple = eqx.field(static=True)
    bounds: SuppressionBounds = eqx.field(static=True)
    problem: ClimbProblem  # its plan and settings are its own static fields
    plan_trip: float | None = eqx.field(static=True, default=None)  # trip time (s) of the plan's design (None: x = 0)


def _active(means: str) -> tuple:
    return ("profile", "anchor", "dampers") if means == "all" else (means,)


def _objective(x, setup: SuppressionSetup):
    climber, supp = design_at(x, setup)
    out = climb_outputs(setup.params, climber, setup.problem, suppression=supp)
    return out.residual_rms, out


#: (residual_rms, outputs), its gradient in x: one compilation per case structure and plan
_value_and_grad = eqx.filter_jit(jax.value_and_grad(_objective, has_aux=True))


def suppression_setup(
    means: str,
    params: TetherParams,
    latitude: float = 30.0,
    speed: float = 50.0,
    *,
    harmonics: int = DEFAULT_HARMONICS,
    residual_time: float = 140 * HOUR,
    bounds: SuppressionBounds | None = None,
    max_dt: float = 100.0,
    saves: int = 300,
    mass: float = 1000.0,
) -> SuppressionSetup:
    """The case of a design: the paper's climber at ``speed`` to GEO, its plan at x = 0 (every input checked)."""
    from ..equilibrium.uniform import solve_equilibrium
    from ..simulation.climb_setup import paper_climber

    if means not in MEANS:
        raise ValueError(f"means = {means!r} is invalid: valid values are {', '.join(MEANS)}")
    if isinstance(harmonics, bool) or not isinstance(harmonics, int) or not 1 <= harmonics <= 20:
        raise ValueError(f"harmonics = {harmonics!r} is invalid: it must be an integer in [1, 20]")
    for name, v in (("speed", speed), ("residual_time", residual_time), ("max_dt", max_dt)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} = {v} is invalid: valid range is (0, inf)")
    bounds = SuppressionBounds() if bounds is None else bounds
    eq = solve_equilibrium(params, float(latitude))
    base = paper_climber(eq, params, speed=speed, mass=mass, accel_distance=25e3 * speed / 50.0)
    prof = ReversingSpeedProfile.flat(base.profile, harmonics, max_trip_increase=bounds.max_trip_increase)
    climber = Climber(prof, mass=mass, start_distance=base.start_distance)
    active = _active(means)
    springs = damper_springs(eq.positions, float(params.earth.geo_radius))
    sup = None
    if "anchor" in active or "dampers" in active:
        n_springs = eq.positions.shape[0]
        sup = Suppression(
            dampers=Dampers.on(n_springs, list(springs), 0.0, mass_per_coefficient=bounds.mass_per_coefficient)
            if "dampers" in active
            else None,
            anchor_motion=AnchorMotion.still(
                harmonics,
                end_time=float(prof.end_time),
                max_offset=bounds.max_anchor_offset,
                max_speed=bounds.max_anchor_speed,
            )
            if "anchor" in active
            else None,
        )
    sizes = {"profile": 2 * harmonics + 1, "anchor": 4 * harmonics, "dampers": len(springs)}
    basis, rate_basis = anchor_basis(harmonics)
    problem = ClimbProblem(
        latitude_deg=float(latitude),
        residual_time=float(residual_time),
        solver="ros2w",
        adjoint="reverse",
        max_dt=float(max_dt),
        saves=int(saves),
    ).planned(params, climber)
    return SuppressionSetup(
        params, climber, sup, basis, rate_basis, active, tuple(sizes[m] for m in active), springs, bounds, problem
    )


def _box(setup: SuppressionSetup) -> list:
    """L-BFGS-B's box of x: profile coefficients in [-1, 1], its stretch in [0, 1], anchor free, dampers >= 0."""
    box = []
    for name, size in zip(setup.means, setup.sizes, strict=True):
        if name == "profile":
            box += [(-1.0, 1.0)] * (size - 1) + [(0.0, 1.0)]
        elif name == "anchor":
            box += [(None, None)] * size
        else:
            box += [(0.0, None)] * size
    return box


def evaluate(x, setup: SuppressionSetup):
    """(residual_rms (m), its gradient in x (NumPy), the outputs) at design x, by ``jax.value_and_grad``."""
    (j, out), g = _value_and_grad(jnp.asarray(x, jnp.float64), setup)
    return float(j), np.asarray(g), out


@dataclasses.dataclass(frozen=True)
class SuppressionDesign:
    """What :func:`design_suppression` found (SI units unless a name says otherwise).

    ``climber`` and ``suppression`` are the designed ones (``suppression`` None for the profile alone);
    ``x`` the optimiser's variables; ``history`` one entry per evaluation (objective, its lateral and
    vertical parts, the gradient's norm); ``checks`` the bounds measured on the design (fine grid);
    ``setup`` the case (its last plan): ``evaluate(x, design.setup)`` re-evaluates any x.
    """

    means: str
    n_segments: int
    latitude_deg: float
    speed_m_s: float
    climber: Climber
    suppression: Suppression | None
    x: np.ndarray
    objective_initial: float
    objective_final: float
    iterations: int
    evaluations: int
    replans: int
    converged: bool
    message: str
    history: tuple
    checks: dict
    wall_s: float
    bounds: SuppressionBounds
    residual_time: float
    max_dt: float
    setup: SuppressionSetup


class _Failed(Exception):
    """An evaluation's climb failed after the start: the search stops at its best design so far."""

    def __init__(self, why: str, iterations: int):
        super().__init__(why)
        self.iterations = iterations


class _Stale(Exception):
    """The plan is stale at a trial design x: the search re-plans there (``problem``) and goes on."""

    def __init__(self, x, problem: ClimbProblem, reason: str, iterations: int):
        super().__init__(reason)
        self.x, self.problem, self.reason, self.iterations = x, problem, reason, iterations


def _stale(setup: SuppressionSetup, climber: Climber, trip_change: float):
    """(why the plan is stale at this design or None, the problem planned at it). Stale: the trip
    time moved by more than ``trip_change``, or :func:`tether_jax.simulation.rosw_traced.plan_stale`."""
    from ..simulation.rosw_traced import plan_stale

    own = dataclasses.replace(setup.problem, plan=None).planned(setup.params, climber)
    t0 = float(setup.climber.profile.end_time) if setup.plan_trip is None else setup.plan_trip
    t = float(climber.profile.end_time)
    if abs(t - t0) > trip_change * t0:
        return f"its trip time moved {100 * (t / t0 - 1):+.1f} %", own
    return plan_stale(setup.problem.plan, own.plan), own


def _minimise(setup: SuppressionSetup, x0, iterations: int, history: list, trip_change: float | None):
    """L-BFGS-B from x0; with ``trip_change`` (not None) every new x whose profile makes the plan
    stale raises :class:`_Stale` before it is evaluated. ``history`` gains one entry per evaluation."""
    from scipy.optimize import minimize

    from .optimize import evaluation_bar

    cache: dict = {}
    iters = [0]  # L-BFGS-B's iterations so far (its callback)
    bar = evaluation_bar(3 * int(iterations) + 2, f"suppress {'+'.join(setup.means)} n = {setup.params.n_segments}")

    def stop(why: str):
        """At the start: a SimulationError (the CLI: "simulation failed", exit 1); later the search
        stops at its best design so far (design_suppression), saying why."""
        from ..integrate.diagnosis import SimulationError

        bar.close()
        return SimulationError(why) if not history else _Failed(why, iters[0])

    def fun(x):
        key = np.asarray(x, float).tobytes()
        if key not in cache:
            if "profile" in setup.means:
                limit = math.inf if trip_change is None else trip_change
                reason, own = _stale(setup, design_at(jnp.asarray(x), setup)[0], limit)
                nodes = own.plan.cross_nodes
                again = sorted({k for k in nodes if nodes.count(k) > 1})
                if again:  # no plan serves it
                    raise stop(
                        f"the design at x = {np.asarray(x).tolist()} backs the climber over node(s) {again} "
                        "(crossed more than once): beyond the traced ros2w plan, which crosses each node once; "
                        "narrow the profile's box (--max-profile-coefficient) or --harmonics"
                    )
                if trip_change is not None and reason is not None:
                    bar.close()
                    raise _Stale(np.array(x, float), own, reason, iters[0])
            j, g, out = evaluate(x, setup)
            bar.update(1)
            bar.set_postfix(residual_km=f"{j / 1e3:.4g}")
            if not (bool(out.successful) and np.isfinite(j) and np.all(np.isfinite(g))):
                raise stop(
                    f"the design's climb failed at x = {np.asarray(x).tolist()} (not finite or not successful; "
                    "for one, a profile whose climber re-crosses a node backwards is beyond the traced ros2w "
                    "plan, which crosses each node once: narrow the profile's box, --harmonics or the bounds)"
                )
            lateral, vertical = float(out.residual_rms_lateral), float(out.residual_rms_vertical)
            history.append(dict(objective_m=j, lateral_m=lateral, vertical_m=vertical, x=np.array(x, float)))
            history[-1]["gradient_norm"] = float(np.linalg.norm(g))
            cache[key] = (j, g)
        return cache[key]

    j0 = fun(x0)[0]
    res = minimize(
        lambda x: tuple(v / j0 for v in fun(x)),
        x0,
        jac=True,
        method="L-BFGS-B",
        bounds=_box(setup),
        callback=lambda *_: iters.__setitem__(0, iters[0] + 1),
        options={"maxiter": int(iterations), "maxfun": 3 * int(iterations) + 2},
    )
    bar.close()
    return res


def _restart(setup: SuppressionSetup, stale: _Stale, history: list, trip_change: float):
    """Where the search goes on after re-planning at ``stale.x``: its best design so far when the new
    plan serves it too, else ``stale.x`` (on whose plan it then is)."""
    if not history:
        return stale.x
    best = min(history, key=lambda h: h["objective_m"])["x"]
    reason, _ = _stale(setup, design_at(jnp.asarray(best), setup)[0], trip_change)
    return best if reason is None else stale.x


def design_suppression(
    means: str,
    params: TetherParams,
    latitude: float = 30.0,
    speed: float = 50.0,
    *,
    bounds: SuppressionBounds | None = None,
    iterations: int = 20,
    harmonics: int = DEFAULT_HARMONICS,
    residual_time: float = 140 * HOUR,
    max_dt: float = 100.0,
    replan_trip_change: float = 0.05,
    max_replans: int = 3,
    x0=None,
) -> SuppressionDesign:
    """Minimise the residual oscillation with one means (``profile``, ``anchor``, ``dampers``) or ``all``.

    Args:
        means: one of :data:`MEANS`.
        params: the tether (its ``n_segments`` is the design's n).
        latitude, speed: the anchor latitude (deg) and the paper climber's cruise speed (m/s).
        bounds: :class:`SuppressionBounds` (default: 10 km, 2 m/s, +10 %, 1000 kg).
        iterations: L-BFGS-B's iteration cap (over all rounds; evaluations at most 3x + 2 per round).
        harmonics: K of the profile's and the anchor's series.
        residual_time: the parked window (s).
        max_dt: the ros2w engine's largest step (s).
        replan_trip_change, max_replans: the step grid is planned at x = 0; during the search, a
            design whose profile makes it stale (its trip time moved by more than this fraction, or
            :func:`tether_jax.simulation.rosw_traced.plan_stale`: other nodes crossed, 10 % more
            steps, an interval between crossings stretched 1.5x) is re-planned before it is
            evaluated, and the search goes on from the best design so far (if the new plan serves
            it), at most ``max_replans`` times; the reasons are in ``message``.
        x0: the search's start (default 0, no suppression), e.g. the ``x`` of a design found at
            another latitude or speed (the same means and harmonics); the plan is then made at x0,
            and ``objective_initial`` is the objective there.

    Returns:
        :class:`SuppressionDesign`. The objective's values are the traced climb's; re-simulate
        with :func:`resimulate_suppression` for an independent check.
    """
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"iterations = {iterations!r} is invalid: it must be an integer >= 1")
    start = time.perf_counter()
    setup = suppression_setup(
        means, params, latitude, speed, harmonics=harmonics, residual_time=residual_time, bounds=bounds, max_dt=max_dt
    )
    x = np.zeros(sum(setup.sizes))
    if x0 is not None:  # (clipped to the box; the plan made there)
        if np.shape(x0) != x.shape or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 has shape {np.shape(x0)} (finite?): this case's x has {x.size} entries")
        x = np.clip(x0, *np.array([(-np.inf if a is None else a, np.inf if b is None else b) for a, b in _box(setup)]).T)
        first = design_at(jnp.asarray(x), setup)[0]
        setup = dataclasses.replace(
            setup, problem=_stale(setup, first, 0.0)[1], plan_trip=float(first.profile.end_time)
        )
    history: list = []
    nit, replans, res, reasons = 0, 0, None, []
    while res is None and nit < iterations:
        try:
            res = _minimise(setup, x, iterations - nit, history, replan_trip_change if replans < max_replans else None)
            x, nit = np.asarray(res.x), nit + int(res.nit)
        except _Stale as stale:
            replans, nit = replans + 1, nit + stale.iterations
            reasons.append(f"re-planned at evaluation {len(history) + 1}: {stale.reason}")
            trip = float(design_at(jnp.asarray(stale.x), setup)[0].profile.end_time)
            setup = dataclasses.replace(setup, problem=stale.problem, plan_trip=trip)
            x = _restart(setup, stale, history, replan_trip_change)
        except _Failed as failed:  # keep what the search found: its best design, and why it stopped
            x, nit = min(history, key=lambda h: h["objective_m"])["x"], nit + failed.iterations
            reasons.append(f"stopped at evaluation {len(history) + 1}, the best design so far kept: {failed}")
            break
    j_final, _, out = evaluate(x, setup)
    climber, supp = design_at(jnp.asarray(x), setup)
    climber, supp = _concrete(climber, supp)
    return SuppressionDesign(
        means=means,
        n_segments=int(params.n_segments),
        latitude_deg=float(latitude),
        speed_m_s=float(speed),
        climber=climber,
        suppression=supp,
        x=x,
        objective_initial=history[0]["objective_m"],
        objective_final=j_final,
        iterations=nit,
        evaluations=len(history),
        replans=replans,
        converged=res is not None and bool(res.success),
        message="; ".join([str(res.message) if res is not None else "iteration cap reached", *reasons]),
        history=tuple({k: v for k, v in h.items() if k != "x"} for h in history),
        checks=design_checks(climber, supp, setup.bounds, setup.climber),
        wall_s=time.perf_counter() - start,
        bounds=setup.bounds,
        residual_time=float(residual_time),
        max_dt=float(max_dt),
        setup=setup,
    )


def _concrete(climber: Climber, supp: Suppression | None):
    """The design rebuilt from NumPy values by the constructors, whose checks then run (the stretch's
    bound, the anchor's D_max and V_max on their 4001-point grid, c_j >= 0)."""

    def f(x):
        return np.asarray(x)

    p = climber.profile
    profile = ReversingSpeedProfile(p.base, f(p.sine), f(p.cosine), f(p.stretch), p.max_trip_increase)
    climber = eqx.tree_at(lambda c: c.profile, climber, profile)
    if supp is None:
        return climber, None
    d, a = supp.dampers, supp.anchor_motion
    if d is not None:
        d = Dampers(f(d.coefficients), f(d.efficiency), f(d.mass_per_coefficient))
    if a is not None:
        a = AnchorMotion(
            f(a.east_sine),
            f(a.east_cosine),
            f(a.north_sine),
            f(a.north_cosine),
            f(a.start_time),
            f(a.end_time),
            max_offset=a.max_offset,
            max_speed=a.max_speed,
        )
    return climber, Suppression(dampers=d, anchor_motion=a)


def design_checks(climber: Climber, supp: Suppression | None, bounds: SuppressionBounds, nominal: Climber) -> dict:
    """The bounds measured on a design: the anchor's extremes on a 4001-point grid, the trip time, the mass."""
    trip, trip0 = float(climber.profile.travel_time), float(nominal.profile.travel_time)
    out = {
        "trip_time_h": trip / HOUR,
        "trip_time_nominal_h": trip0 / HOUR,
        "trip_increase": trip / trip0 - 1.0,
        "trip_within_bound": trip <= (1.0 + bounds.max_trip_increase) * trip0 * (1 + 1e-12),
    }
    anchor = None if supp is None else supp.anchor_motion
    offset, speed = anchor.max_offset_and_speed() if anchor is not None else (0.0, 0.0)
    mass = float(supp.dampers.total_mass) if supp is not None and supp.dampers is not None else 0.0
    out.update(
        anchor_max_offset_m=offset,
        anchor_max_speed_m_s=speed,
        anchor_within_bounds=offset <= bounds.max_anchor_offset and speed <= bounds.max_anchor_speed,
        damper_mass_kg=mass,
        damper_mass_within_bound=mass <= bounds.max_damper_mass,
    )
    return out


def resimulate_suppression(design: SuppressionDesign, params: TetherParams, *, with_design: bool = True):
    """``tj.climb`` (solver ros2w) of the paper's profile (``with_design`` False) or of the design, at
    ``params`` (the design's n, or another: :func:`rebuild_at`), parked ``design.residual_time``, the design's ros2w step ``max_dt``:
    the :class:`tether_jax.Climb`."""
    from ..equilibrium.uniform import solve_equilibrium
    from ..integrate.options import SolveOptions
    from ..simulation.climbing import climb

    climber, supp = (design.climber, design.suppression) if params.n_segments == design.n_segments else rebuild_at(
        design, params
    )
    eq = solve_equilibrium(params, design.latitude_deg)
    if not with_design:
        climber, supp = Climber(climber.profile.base, mass=climber.mass, start_distance=climber.start_distance), None
    return climb(
        params,
        eq,
        climber,
        residual_time=design.residual_time,
        solve=SolveOptions(solver="ros2w", max_dt=design.max_dt),
        suppression=supp,
    )


def rebuild_at(design: SuppressionDesign, params: TetherParams):
    """(climber, suppression) of a design at another n (``params``): its x on that n's setup.

    x means the same at any n: the profile's coefficients in units of v_c T and its stretch (the
    distance to GEO is that n's), the anchor's coefficients in metres, the dampers' coefficients
    (N s/m) on the springs at the same places (the anchor's, the one holding the GEO radius, the
    last). A damper's coefficient acts on one spring's stretching rate, so the same c_j on the
    shorter springs of a finer tether is not the same device: a re-simulation at another n checks
    the profile and the anchor exactly and the dampers only to that approximation."""
    setup = suppression_setup(
        design.means,
        params,
        design.latitude_deg,
        design.speed_m_s,
        harmonics=int(design.setup.basis.shape[1] // 2),
        residual_time=design.residual_time,
        bounds=design.bounds,
        max_dt=design.max_dt,
        mass=float(design.climber.mass),
    )
    return _concrete(*design_at(jnp.asarray(design.x), setup))
