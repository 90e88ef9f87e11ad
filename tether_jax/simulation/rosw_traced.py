"""The climb's outputs on the Rosenbrock-W engine, traced: ``climb_outputs`` with ``ClimbProblem(solver="ros2w")``.

The same engine as ``tj.climb(..., solve=SolveOptions(solver="ros2w"))``
(:func:`tether_jax.simulation.climb_rosw.advance`: the same field, step, W and
contact schedule), as one traced computation from the design to the outputs,
so that ``jax.jvp`` and ``jax.grad`` differentiate it.

A grid that moves with its events. The step grid is planned once at the
nominal inputs (:func:`nominal_plan`, NumPy: the structure, static), and
traced as a function of the inputs: its events (the node crossings the
profile predicts, found by Newton from their nominal times with the implicit
function's derivative; the ramps' ends; the arrival; the end) are traced, and
every other boundary keeps its place between its two events. So the contact
switches move with the design, and the derivative includes their motion (the
explicit path's events, :mod:`tether_jax.simulation.objective`, do the same
for its adaptive solves). W is refactored every ``problem.refresh_steps``
steps; the reverse mode checkpoints each such block (memory: one state per
block plus one block's steps).

The outputs are those of :class:`tether_jax.simulation.objective.ClimbOutputs`:
the lateral maximum and the counterweight's series are read at the step ends
and interpolated linearly to the saves (the engine's dense output).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..equilibrium.uniform import solve_equilibrium
from ..integrate.rosenbrock import GAMMA, plan_grid, sample_steps
from ..physics.climber import ClimbArgs
from ..physics.dynamics import make_reference
from .climb_rosw import advance, crossing_windows, profile_events, profile_map, ramp_dt
from .climb_w import ClimbParts
from .traced import distance_to_radius, start_state, traced_geometry

__all__ = ["NominalPlan", "distance_leaf", "nominal_plan", "plan_conflict", "plan_stale", "rosw_series"]

#: the events of every plan, before the node crossings (their order in the traced event vector)
_FIXED = ("zero", "start", "accel_end", "decel_start", "arrival", "end")


class NominalPlan(eqx.Module):
    """The static structure of a traced ros2w climb (hashable: a ``ClimbProblem``'s static field).

    ``events``: indices into the traced event vector (the fixed events of ``_FIXED``, then the
    crossings), sorted by nominal time; each boundary sits in the event interval ``interval`` at
    the fraction ``frac``; ``contacts`` per step; the saves' nominal steps."""

    cross_nodes: tuple
    cross_times: tuple
    events: tuple
    interval: tuple
    frac: tuple
    contacts: tuple
    climb_steps: tuple
    park_steps: tuple
    max_dt: float
    refresh: int

    @property
    def n_steps(self) -> int:
        return len(self.contacts)


def _ramp(prof, name):
    """The profile's ramp duration ``name`` (s), zero for a profile without it."""
    return getattr(prof, name, None) if getattr(prof, name, None) is not None else jnp.zeros(())


def distance_leaf(climber):
    """The profile's H_f leaf (a shaped or reversing profile keeps it in its base)."""
    profile = climber.profile
    return profile.base.distance if hasattr(profile, "base") else profile.distance


def _adjusted(params, climber, problem, eq):
    if problem.to_geo:
        distance = distance_to_radius(eq, params.earth.geo_radius) - climber.start_distance
        climber = eqx.tree_at(distance_leaf, climber, distance)
    return climber


def nominal_plan(params, climber, problem) -> NominalPlan:
    """The plan of a ros2w ``climb_outputs`` at these (concrete) inputs."""
    eq = solve_equilibrium(params, float(problem.latitude_deg))
    climber = _adjusted(params, climber, problem, eq)
    arc = np.asarray(traced_geometry(eq).arc)
    crossings, nodes, (t_start, arrival), ramps = profile_events(climber, arc)
    prof = climber.profile
    t_end = arrival + problem.residual_time
    ramp_a, ramp_d = (float(_ramp(prof, name)) for name in ("accel_time", "decel_time"))
    fixed = [0.0, t_start, t_start + ramp_a, arrival - ramp_d, arrival, t_end]
    times = np.concatenate([fixed, crossings])
    order = np.argsort(times, kind="stable")
    keep = [order[0]]
    for i in order[1:]:  # one event per time (the first named)
        if times[i] - times[keep[-1]] > 1e-6:
            keep.append(i)
    ev = times[keep]
    fine = [(a, b, ramp_dt(problem.max_dt)) for a, b in ramps]
    fine += crossing_windows(crossings, nodes, arc, climber, problem.max_dt, float(problem.coupling.r_min))  # tj.climb's grid, less its chunks
    starts, lengths = plan_grid(
        0.0, t_end, problem.max_dt, np.concatenate([crossings, [t_start, arrival]]), fine
    )
    bounds = np.append(starts, t_end)
    m = np.clip(np.searchsorted(ev, bounds + 1e-6, side="right") - 1, 0, len(ev) - 2)
    frac = np.clip((bounds - ev[m]) / (ev[m + 1] - ev[m]), 0.0, 1.0)
    travelled = profile_map(prof, starts + 0.5 * lengths)
    d_mid = float(climber.start_distance) + float(climber.direction) * travelled
    contacts = np.clip(np.searchsorted(arc, d_mid, side="left"), 0, arc.shape[0] - 1)
    u = np.linspace(0.0, 1.0, problem.saves)
    climb_j, _ = sample_steps(starts, lengths, u * arrival)
    park_j, _ = sample_steps(starts, lengths, arrival + u * problem.residual_time)
    return NominalPlan(
        tuple(int(x) for x in nodes),
        tuple(float(x) for x in crossings),
        tuple(int(x) for x in keep),
        tuple(int(x) for x in m),
        tuple(float(x) for x in frac),
        tuple(int(x) for x in contacts),
        tuple(int(x) for x in climb_j),
        tuple(int(x) for x in park_j),
        float(problem.max_dt),
        int(problem.refresh_steps),
    )


def plan_conflict(plan: NominalPlan, own: NominalPlan) -> str | None:
    """Why a case whose own plan is ``own`` cannot run on ``plan`` (its grid moved with its events),
    or None: it must cross the same nodes, and its events must come in the same order."""
    if own.cross_nodes != plan.cross_nodes:
        return f"it crosses nodes {list(own.cross_nodes)}, the plan {list(plan.cross_nodes)}"
    if own.events != plan.events:
        return "its events (ramp ends, node crossings, arrival) come in another order than the plan's"
    return None


#: a plan is stale for a design that stretches an interval between two node crossings by more than this
MAX_STRETCH = 1.5
#: ... or whose own plan has more than this factor of the plan's steps
MAX_GROWTH = 1.1


def plan_stale(plan: NominalPlan, own: NominalPlan, max_stretch: float = MAX_STRETCH) -> str | None:
    """Why a design whose own plan is ``own`` should not run on ``plan`` (made at another design),
    or None. :func:`plan_conflict` (it cannot), then what it can but should not: its own plan has
    more than MAX_GROWTH times the steps, or it stretches an interval between two crossings by more
    than ``max_stretch``. The moved grid keeps each interval's step count, so a stretched interval's
    steps lengthen by as much: measured, a design that stretched one 3.9x (390 s steps) read a
    traced max_lateral of 170 km against tj.climb's 98 (design climb, n = 250), one that stretched
    one 6.8x (680 s) a residual of 733 km where its neighbours read 53 km (suppress profile, n = 100).
    The designs' searches re-plan on it (:mod:`tether_jax.design.climb`, :mod:`tether_jax.design.suppression`)."""
    conflict = plan_conflict(plan, own)
    if conflict is not None:
        return conflict
    if own.n_steps > MAX_GROWTH * plan.n_steps:
        return f"its own plan has {own.n_steps} steps, the plan {plan.n_steps}"
    a, b = np.sort(np.asarray(plan.cross_times)), np.sort(np.asarray(own.cross_times))
    if a.size > 1:
        ratio = np.diff(b) / np.diff(a)
        worst = int(np.argmax(ratio))
        if ratio[worst] > max_stretch:
            return f"it stretches the interval between crossings {worst} and {worst + 1} {ratio[worst]:.2f}x"
    return None


#: bisection steps of a crossing time on [start, arrival] before its Newton steps (2^-60 of the climb)
_BISECT = 60


def _crossing_times(climber, arc, plan: NominalPlan):
    """The traced times the profile reaches the crossing nodes: bisection on [start, arrival] (the
    profile is monotone there), then Newton, the last step differentiable (the implicit function's
    derivative). Not Newton from the nominal times: a case of a batch faster than the plan's
    arrives before the plan's last crossings, where the profile is flat (Newton divided by 0)."""
    if not plan.cross_nodes:
        return jnp.zeros(0)
    prof = climber.profile
    sg = lax.stop_gradient
    nodes = jnp.asarray(plan.cross_nodes)
    target = arc[nodes]
    sign = jnp.sign(climber.direction)

    def f(t, a):
        return climber.start_distance + climber.direction * prof.travelled(t) - a

    df = jax.grad(f)

    def one(a):
        def halve(_, b):
            lo, hi = b
            mid = 0.5 * (lo + hi)
            before = sign * f(mid, a) < 0
            return jnp.where(before, mid, lo), jnp.where(before, hi, mid)

        lo, hi = lax.fori_loop(0, _BISECT, halve, (sg(prof.start_time), sg(prof.end_time)))
        t = 0.5 * (lo + hi)
        for _ in range(2):
            d = df(t, a)
            t = t - jnp.where(d != 0, f(t, a) / jnp.where(d != 0, d, 1.0), 0.0)
        t = sg(t)
        return t - f(t, a) / sg(df(t, a))

    return jax.vmap(one)(target)


def rosw_series(params, climber, problem, plan: NominalPlan, suppression=None, batch_axis=None):
    """The traced ros2w climb: (eq, adjusted climber, step ends (S + 1,), q at the step ends: a dict of
    (S + 1,) series ``max_lateral``, ``cw_lateral``, ``cw_vertical``, ok). ``batch_axis``: the
    ``jax.vmap`` axis name of a batch of climbs (:func:`tether_jax.simulation.climb_rosw.advance`)."""
    eq = solve_equilibrium(params, problem.latitude_deg, throw=False)
    system = eq.system(params) if suppression is None else suppression.apply(eq.system(params))
    climber = _adjusted(params, climber, problem, eq)
    geometry = traced_geometry(eq)
    climbers = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], climber)
    coupling = problem.coupling
    y0, _ = start_state(eq, system, climber, coupling, params.tides is not None)
    if suppression is not None:
        y0 = suppression.books(y0)
    args = ClimbArgs(system, make_reference(system, eq.positions), geometry, climbers, coupling)
    prof = climber.profile
    t_arr = prof.end_time
    fixed = jnp.stack(
        [
            jnp.zeros(()),
            prof.start_time,
            prof.start_time + _ramp(prof, "accel_time"),
            t_arr - _ramp(prof, "decel_time"),
            t_arr,
            t_arr + problem.residual_time,
        ]
    )
    events = jnp.concatenate([fixed, _crossing_times(climber, geometry.arc, plan)])[jnp.asarray(plan.events)]
    m = jnp.asarray(plan.interval)
    bounds = events[m] + jnp.asarray(plan.frac) * (events[m + 1] - events[m])
    q0 = _observe(geometry, y0.tether.displacements)
    ends, ok = _steps(args, y0, bounds, plan, batch_axis)
    q = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), q0, ends)
    return eq, climber, bounds, q, ok & eq.feasible


def _observe(geometry, dx):
    return {
        "max_lateral": jnp.max(jnp.abs(dx[:, 1])),
        "cw_lateral": dx[-1, 1],
        "cw_vertical": jnp.dot(dx[-1], geometry.vertical),
    }


def _steps(args, y0, bounds, plan: NominalPlan, batch_axis=None):
    """The step ends' observations (S,) and whether the state stayed finite."""
    parts = ClimbParts.of(y0)
    s, r = plan.n_steps, plan.refresh
    blocks = max(1, math.ceil(s / r))
    pad = blocks * r - s
    starts = jnp.concatenate([bounds[:-1], jnp.full(pad, bounds[-1])]).reshape(blocks, r)
    lengths = jnp.concatenate([jnp.diff(bounds), jnp.zeros(pad)]).reshape(blocks, r)
    contacts = np.asarray(plan.contacts + (plan.contacts[-1],) * pad, np.int32).reshape(blocks, r)
    # W's frozen factor at the longest step: the grid moves with the design's events, and a step
    # longer than W's own h0 is ROS2 with the Jacobian underestimated, which gamma = 1 - 1/sqrt(2)
    # does not survive (A-stable only for gamma h0 / h >= 1/4; measured: a case 20 % slower than
    # its batch's plan went to NaN at n = 40). Shorter steps see it overestimated: damped, stable.
    g = GAMMA * lax.stop_gradient(jnp.max(jnp.diff(bounds)))

    def observe(_, y1):
        return _observe(args.geometry, y1[0][:, :3])

    @jax.checkpoint
    def block(y, xs):
        y_end, q = advance(args, parts, g, y, xs, observe, batch_axis)
        return y_end, q

    y_end, q = lax.scan(block, parts.split(y0), (starts, lengths, jnp.asarray(contacts)))
    q = jax.tree_util.tree_map(lambda a: a.reshape(-1)[:s], q)
    ok = jnp.all(jnp.isfinite(y_end[0])) & jnp.all(jnp.isfinite(y_end[1]))
    return q, ok
