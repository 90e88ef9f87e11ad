"""The climb on the Rosenbrock-W engine: ROS2 with a frozen structured W over a planned step grid.

``tj.climb(..., solve=tj.SolveOptions(solver="ros2w"))`` (``--solver ros2w``)
runs the same chunks, records, checkpoints and bounds as the explicit solvers
(:mod:`tether_jax.simulation.climbing`); only the chunk's solve differs. The
vector field is the one climb field (:func:`tether_jax.physics.climber.climb_field`);
the method (:mod:`tether_jax.integrate.rosenbrock`) and W
(:mod:`tether_jax.simulation.climb_w`) are generic numerics on it.

The step grid is planned before anything is compiled (:func:`plan_steps`):
steps of at most ``max_dt`` (default :data:`DEFAULT_DT`), a boundary at every
node crossing the speed profile predicts, at the start and the arrival (the
drive/friction switch), at every chunk end, and steps of at most
:data:`RAMP_DT` in the speed's ramps (measured: 20 s ramp steps took the energy
books' error from 1.6e-2 to 6.8e-4 of the drive's work at n = 1000; 2.5 s ramp steps resolve the PI
loop's oscillation, see RAMP_DT). Each step
has fine steps about each crossing the profile predicts; the field finds the
contact from the state (rule 22, as the explicit solvers) and W's border is
taken at the state's contact at each step's start: the climber runs ahead of
its profile by up to about 3.8 km (measured at 30 deg, 50 m/s, n = 20, 100 and
1000 alike), so the actual crossing is near, not at, the predicted one (holding the plan's contact in the field broke the energy
books at the crossings, in W it overexcited the climber's bead mode). W is
refactored at every chunk's start. Between step ends the snapshots are the
linear interpolant of the two ends' states and the track the linear
interpolant of the two ends' track quantities: second order, as the method,
and convex, so they add no energy to the node-scale waves a step does not
resolve (measured at n = 1000: the cubic Hermite interpolant with the field's
derivatives amplifies them by about h omega^2 and broke the energy books by
17 % of the drive's work; the track of the linearly interpolated state showed
spikes of 5 times the kink energy at node crossings).

Numerical damping: ROS2 is L-stable, so the node-scale waves a 100 s step
cannot resolve are damped; the energy books (drive, damping, dampers, anchor,
tides), integrated with the state, show it as the energy balance's drift
(docs/climb.md). One climber; ``max_dt`` in s.
"""

from __future__ import annotations

import dataclasses
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..integrate.methods import SOLVERS
from ..integrate.options import ROSW, auto_solver
from ..integrate.rosenbrock import GAMMA, plan_grid, ros2_step, sample_steps
from ..physics.climber import ClimbArgs, ClimbState, posed_system
from ..physics.elevator import contact_spring
from .climb_chunk import climb_solvers, final_arrays, record_keys, track_values
from .climb_setup import climb_failure, energy_balance
from .climb_w import (
    ClimbParts,
    border_columns,
    local_jacobians,
    state_field,
    step_border,
    tether_w,
    w_solve,
)

__all__ = [
    "DEFAULT_DT",
    "RAMP_DT",
    "RAMP_DT_MAX",
    "RAMP_RATIO",
    "ROSW",
    "StepPlan",
    "advance",
    "check_rosw",
    "chunk_inputs",
    "climb_engine",
    "crossing_windows",
    "padded_steps",
    "plan_steps",
    "ramp_dt",
    "profile_events",
    "profile_map",
    "rosw_chunk",
    "rosw_chunk_solver",
    "state_contact",
]

# ROSW, the solver's name (SolveOptions.solver, --solver), is integrate.options' (imported above)
#: the default largest step (s): every summary number within 1e-3 of Dopri8 at n = 1000 (docs/climb.md)
DEFAULT_DT = 100.0
#: the largest step in the speed ramps (s). The ramps drive the PI loop's own oscillation (the
#: paper's gains: sqrt(K_I / m_e) = 0.071 rad/s, an 89 s period, damping ratio 7e-4), which the drive's
#: power carries: the energy books' error over the 1000 s acceleration ramp at 0 deg (n = 100 and
#: 1000 alike) was 9.5e6 J (4 % of the ramp's drive work, beyond the energy check) at 20 s steps,
#: 4.3e6 at 10 s, 1.4e6 at 5 s, 3.3e5 at 2.5 s (order 2 from 5 s down: h omega = 0.18 at 2.5 s),
#: at the default max_dt; a coarser max_dt (a design's 400 s) coarsens them with it (:func:`ramp_dt`)
RAMP_DT = 2.5
#: the ramp steps are at most max_dt / RAMP_RATIO (at least RAMP_DT, at most RAMP_DT_MAX)
RAMP_RATIO = 40.0
RAMP_DT_MAX = 20.0
#: the windows about each predicted node crossing with steps of at most CROSSING_DT (s): half-width
#: CROSSING_REACH of the node's longer spring, at most CROSSING_REACH_MAX (m), at the profile's speed
#: there, and at least CROSSING_WINDOW (s) (:func:`crossing_windows`). The climber's actual crossing
#: (the state's contact, rule 22, which W's border follows) comes before the predicted one: measured
#: (Dopri8, 30 deg, 50 m/s) 3.7-3.9 km ahead at n = 20, 100 and 1000 alike, a distance of the
#: tether's along-line displacement, not a fraction of a spring. So the cap: the fraction of a spring
#: gave 2,120 s windows at n = 20 (0.07 % of their 5,300 km springs would have done) for no summary
#: number that moved by more than 2e-4 (n = 20: 18,890 -> 13,683 steps; n = 100: 18,913 -> 15,413).
#: At n = 1000 the windows (2 % of 106 km: +-42 s) do not reach the actual crossing (75 s early),
#: and every summary number of the longest case is within 5.4e-4 of Dopri8 all the same
CROSSING_WINDOW = 40.0
#: the coupling's default R_min (m), :class:`tether_jax.physics.elevator.Coupling`
DEFAULT_R_MIN = 2000.0
CROSSING_REACH = 0.02
CROSSING_REACH_MAX = 8e3
CROSSING_DT = 5.0
#: a window opens at least CROSSING_LEAD + R_min (m) before the predicted crossing, at the profile's
#: speed: the climber runs ahead of its profile by the PI loop's quasi-static offset, measured
#: (Dopri8, 30 deg, n = 1000) growing from 0 to 4.0 km over the climb at 100 m/s (3.7-3.9 km at
#: 50 m/s), and the contact's transverse stiffness T / |q|_R rises to T / R_min as it enters the
#: node's R_min sphere. A long step that enters the sphere has W at the stiffness of its start, as
#: little as half the stiffness it reaches, and ROS2 with gamma = 1 - 1/sqrt(2) amplifies a mode W
#: underestimates so (|R| about 7 at half the stiffness, h omega = 10; 0.67 with gamma = 1 + 1/sqrt(2)):
#: measured at 100 m/s, a 79 s step into the sphere broke the energy books by 1.6e-3 of the
#: drive's work for one save, and the run stopped. (The other side keeps its half-width.)
CROSSING_LEAD = 4e3
#: in the lead (before the window proper) a step moves the climber at most this fraction of R_min:
#: the step that enters the sphere then has W at no less than 1 / 1.25 of the stiffness it reaches
#: (|R| <= 1.6 for that one step, at any h omega; the steps inside the sphere have it exact)
LEAD_TRAVEL = 0.25
#: the profile's distance is sampled this often to find the node crossings (s)
_SAMPLE = 1.0


def ramp_dt(max_dt: float) -> float:
    """The largest step in the speed's ramps for steps of at most ``max_dt`` (s): max_dt / RAMP_RATIO
    within [RAMP_DT, RAMP_DT_MAX], and never above max_dt (2.5 s at the default 100 s, 10 s at 400 s)."""
    return min(float(max_dt), min(max(float(max_dt) / RAMP_RATIO, RAMP_DT), RAMP_DT_MAX))


def check_rosw(solve) -> float:
    """The largest step of a ros2w climb (s)."""
    return DEFAULT_DT if solve.max_dt is None else float(solve.max_dt)


def climb_engine(solve, n_segments: int, system, climbers, coupling):
    """The engine of a climb (``tj.climb``) or a batch of climbs (``climb_batch``):
    ``(solve with "auto" picked, solvers, native, native_reason, max_dt)``; ``max_dt`` is ros2w's
    largest step (s), None for the explicit solvers. ``climbers`` stacked; what the choice cannot
    carry is refused in one line."""
    solve = auto_solver(solve, n_segments)
    if solve.solver != ROSW:
        return (solve, *climb_solvers(solve.native, system, climbers, coupling), None)
    max_dt = check_rosw(solve)
    if solve.native:
        raise ValueError("native = True is invalid for solver = 'ros2w': the native kernel steps the explicit solvers")
    return solve, SOLVERS, False, "solver 'ros2w' is the pure-JAX Rosenbrock-W engine", max_dt


@eqx.filter_jit
def _profile_at(profile, times, speed: bool):
    return jax.vmap(jax.grad(profile.travelled) if speed else profile.travelled)(times)


def profile_map(profile, times, speed: bool = False) -> np.ndarray:
    """``profile.travelled`` (``speed``: its derivative) at the NumPy ``times``, compiled once per
    power-of-two length (an eager ``vmap`` dispatched each primitive anew for every new length:
    seconds per climb to plan, what a batch of climbs pays per case)."""
    times = np.asarray(times, float)
    n = times.shape[0]
    size = 1 << max(4, (n - 1).bit_length())
    padded = np.concatenate([times, np.full(size - n, times[-1] if n else 0.0)])
    return np.asarray(_profile_at(profile, jnp.asarray(padded), speed))[:n]


def _distance(climber, times):
    travelled = profile_map(climber.profile, times)
    return float(climber.start_distance) + float(climber.direction) * travelled


def profile_events(climber, arc):
    """(node crossing times, their nodes, (start, arrival), the ramps as (a, b)) of one climber's
    profile over the node distances ``arc`` (NumPy, concrete values)."""
    prof = climber.profile
    t_start, arrival = float(prof.start_time), float(prof.end_time)
    tt = np.append(np.arange(t_start, arrival, _SAMPLE), arrival)
    dist = _distance(climber, tt)
    side = np.searchsorted(arc, dist, side="left")
    moved = np.nonzero(np.diff(side))[0]
    crossings, nodes = [], []
    for i in moved:  # the distance passes one node or more between samples i and i + 1
        lo, hi = sorted((side[i], side[i + 1]))
        for node in range(lo, hi):
            d0, d1 = dist[i] - arc[node], dist[i + 1] - arc[node]
            crossings.append(tt[i] + (tt[i + 1] - tt[i]) * d0 / (d0 - d1) if d0 != d1 else tt[i])
            nodes.append(node)
    ramps = []
    for a, b in (("accel_time", None), (None, "decel_time")):
        dur = getattr(prof, a or b, None)
        if dur is not None and float(dur) > 0:
            ramps.append((t_start, t_start + float(dur)) if a else (arrival - float(dur), arrival))
    return np.asarray(crossings), np.asarray(nodes, np.int64), (t_start, arrival), ramps


def crossing_windows(crossings, nodes, arc, climber, max_dt: float, r_min: float = DEFAULT_R_MIN) -> list:
    """The fine windows ``(a, b, dt)`` about the predicted crossings (merged where they overlap).

    Half-width: CROSSING_REACH of the longer of the node's two springs, at most CROSSING_REACH_MAX
    (m), at the profile's speed there (at least CROSSING_WINDOW s); before the crossing at least
    CROSSING_LEAD + ``r_min`` (m, the coupling's R_min): the climber's actual crossing is up to
    about 4 km ahead of the predicted one, and its approach into the node's R_min sphere is where
    the contact stiffens (see CROSSING_LEAD)."""
    if len(crossings) == 0:
        return []
    dt = min(CROSSING_DT, max_dt)
    arc0 = np.concatenate([[0.0], np.asarray(arc)])
    springs = np.diff(arc0)
    speed = np.abs(profile_map(climber.profile, crossings, speed=True))
    out, leads = [], []
    for c, node, v in sorted(zip(crossings, nodes, speed, strict=True)):
        v = max(v, 1.0)
        longer = max(springs[node], springs[min(node + 1, len(springs) - 1)])
        half = max(CROSSING_WINDOW, min(CROSSING_REACH * longer, CROSSING_REACH_MAX) / v)
        a, b = c - half, c + half
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], b, dt)
        else:
            out.append((a, b, dt))
        lead = (CROSSING_LEAD + r_min) / v
        if lead > half:  # the lead: steps that move the climber at most LEAD_TRAVEL R_min each
            leads.append((c - lead, a, min(max_dt, max(dt, LEAD_TRAVEL * r_min / v))))
    return out + leads


class StepPlan(eqx.Module):
    """The planned steps of a ros2w climb: starts, lengths (s), contact springs, chunk slices."""

    starts: np.ndarray
    lengths: np.ndarray
    contacts: np.ndarray
    chunks: tuple  # (first, stop) step index of each chunk
    per_chunk: int  # the compiled steps per chunk (the longest chunk's)
    crossings: int
    max_dt: float


def plan_steps(
    climber, arc, t1: float, n_chunks: int, chunk_len: float, max_dt: float, r_min: float = DEFAULT_R_MIN
) -> StepPlan:
    """The step grid on [0, t1] of the K (stacked) climbers ``climber`` (every climber's events and
    fine windows) over the equilibrium's node ``arc`` (m), ``r_min`` the coupling's R_min (m).
    ``contacts`` are the first climber's."""
    arc = np.asarray(arc)
    each = [jax.tree_util.tree_map(lambda x, i=i: x[i], climber) for i in range(np.size(climber.mass))]
    events, fine, n_cross = [[k * chunk_len for k in range(1, n_chunks)]], [], 0
    for one in each:
        crossings, nodes, (t_start, arrival), ramps = profile_events(one, arc)
        events += [crossings, [t_start, arrival]]
        fine += [(a, b, ramp_dt(max_dt)) for a, b in ramps]
        fine += crossing_windows(crossings, nodes, arc, one, max_dt, r_min)
        n_cross += len(crossings)
    starts, lengths = plan_grid(0.0, t1, max_dt, np.concatenate(events), fine)
    climber = each[0]
    d_mid = _distance(climber, starts + 0.5 * lengths)
    contacts = np.clip(np.searchsorted(arc, d_mid, side="left"), 0, arc.shape[0] - 1).astype(np.int32)
    edges = np.searchsorted(starts, [k * chunk_len - 1e-6 for k in range(n_chunks)] + [t1], side="left")
    chunks = tuple((int(edges[k]), int(edges[k + 1])) for k in range(n_chunks))
    per_chunk = max(b - a for a, b in chunks)
    return StepPlan(starts, lengths, contacts, chunks, per_chunk, n_cross, float(max_dt))


def state_contact(args: ClimbArgs, parts: ClimbParts, y):
    """The climbers' contact springs (K,) in the state ``y = (yt, z)`` (rule 22)."""
    st = parts.join(*y)
    r = args.reference.positions + st.tether.displacements
    return jax.vmap(lambda r_e: contact_spring(r_e, r[:-1], args.geometry.tangents))(st.elevator.positions)


def advance(args: ClimbArgs, parts: ClimbParts, g, y0, steps, observe, batch_axis=None, padded=False, count=None):
    """``y0 = (yt, z)`` advanced over ``steps = (starts, lengths, contacts)`` by ROS2 with W frozen at
    ``y0`` (its tether part; the climber's part per step): ``(y_end, observe(y, y1) per step)``.

    The one stepping loop of the engine: :func:`rosw_chunk` (``tj.climb``) and the traced climb
    outputs (:mod:`tether_jax.simulation.rosw_traced`) both call it.

    ``batch_axis``: the name of the ``jax.vmap`` axis this runs under, if any (a batch of climbs:
    :func:`tether_jax.simulation.objective_batch.climb_outputs_batch`). Under ``vmap`` the crossing test
    of W's border columns is batched and ``lax.cond`` would run both branches at every step (a
    6-column block solve per step and case); with the axis named, the test is made across the
    batch (any case crossing), so the columns are solved only at the steps where some case crosses,
    and each case keeps its own columns elsewhere: the same numbers. ``padded`` (under a named
    axis): the cases' steps end in padding (length 0; a batch of climbs, each on its own plan,
    :mod:`tether_jax.simulation.batch_rosw`): a step is skipped where every case of the batch pads,
    and a case that pads beside one that steps takes a step of length 0, the identity.

    ``count`` (unbatched: ``tj.climb``'s chunks, padded to the longest chunk's steps): the number of
    real steps; a ``lax.while_loop`` takes those alone, and the observations of the padding are
    zeros but the first, ``observe`` of the final state. (Before, every step ran under a
    ``lax.cond`` on h > 0: measured at n = 1000, about 100 us of a 650 us step.) Without it and
    unbatched (the traced outputs, whose plans pad less than one W block), every step runs: a step
    of length 0 is the identity."""
    starts, lengths, contacts = steps

    def posed(yy, t):  # a feedback anchor placed at the state (W's tether and climber parts read it)
        return dataclasses.replace(args, system=posed_system(args.system, parts.join(*yy), args.geometry, t))

    # W enters the derivatives as a constant (lax.stop_gradient): the derivative is then ROS2 with
    # the same W applied to the sensitivity equations (a W-method for them too: order 2 with any
    # matrix), and not the derivative of W's own construction (second derivatives of the field and
    # of the block factorisation, measured at 15x the forward solve for one jvp direction)
    tw = lax.stop_gradient(tether_w(posed(y0, starts[0]), y0[0], starts[0], g))
    field = state_field(parts, args)

    def body(carry, xs):
        y, k_prev, z_prev = carry
        t, h, _ = xs

        def live():
            # W's border at the climber's contact spring now (the state's, rule 22): a border at the
            # plan's spring while the climber is still on its neighbour makes W - J as large as the
            # contact's stiffness (measured: a 13x too large bead oscillation after a crossing at n = 40)
            k = state_contact(args, parts, y)
            f = field  # the physics' own contact rule (22): a crossing the plan misses by the climber's lag
            # W's border columns change only at a node crossing
            same = jnp.all(k == k_prev)
            if batch_axis is None:
                z = lax.cond(same, lambda: z_prev, lambda: border_columns(tw, k))
            else:  # an unbatched predicate: some case of the batch crosses here
                some = lax.pmax((~same).astype(jnp.int32), batch_axis) > 0
                z = lax.cond(some, lambda: jnp.where(same, z_prev, border_columns(tw, k)), lambda: z_prev)
            jl = local_jacobians(posed(lax.stop_gradient(y), t), t, *lax.stop_gradient(y), k)
            gc = lax.stop_gradient(jnp.minimum(GAMMA * h, g))
            border = step_border(tw, g, lax.stop_gradient(jl), k, gc, z)
            y1, _ = ros2_step(f, lambda r: w_solve(tw, g, border, k, r), t, h, y)
            return y1, k, z

        if batch_axis is None:
            y1, k, z = live()
        elif padded:  # an unbatched predicate again: some case of the batch steps here
            some = lax.pmax((h > 0).astype(jnp.int32), batch_axis) > 0
            y1, k, z = lax.cond(some, live, lambda: (y, k_prev, z_prev))
        else:  # (vmapped, a cond would run both branches; the traced plans have no padding)
            y1, k, z = live()
        return (y1, k, z), observe(y, y1)

    k0 = state_contact(args, parts, y0)
    carry0 = (y0, k0, border_columns(tw, k0))
    if count is None:
        (y_end, _, _), out = lax.scan(body, carry0, (starts, lengths, contacts))
        return y_end, out
    # a chunk's padding (steps of length 0 up to the longest chunk's count) costs nothing: measured,
    # the 2.5 s ramp steps of chunk 0 padded every chunk and doubled the solve
    tm = jax.tree_util.tree_map
    size = starts.shape[0]
    buf0 = tm(lambda v: jnp.zeros((size, *v.shape), v.dtype), observe(y0, y0))

    def step(c):
        i, carry, buf = c
        carry, o = body(carry, (starts[i], lengths[i], contacts[i]))
        return i + 1, carry, tm(lambda b, v: b.at[i].set(v), buf, o)

    _, (y_end, _, _), out = lax.while_loop(lambda c: c[0] < count, step, (0, carry0, buf0))
    # the observation after the last real step is the final state's (rosw_chunk's step ends)
    out = tm(lambda b, v: b.at[count].set(v, mode="drop"), out, observe(y_end, y_end))
    return y_end, out


@eqx.filter_jit
def rosw_chunk(y: ClimbState, steps, saves, snaps, snap_nodes, args: ClimbArgs, g, batch_axis=None, count=None):
    """One chunk: (track at the saves, snapshots, final state, all finite) of ``y`` advanced over
    ``steps = (starts, lengths, contacts)``; ``saves``/``snaps`` = (step index, theta, time).
    ``batch_axis``: the name of the ``vmap`` axis of a batch of climbs (padded plans); ``count``
    (unbatched): the number of real steps, the rest padding."""
    parts = ClimbParts.of(y)
    padded = batch_axis is not None
    y_end, ys = advance(
        args, parts, g, parts.split(y), steps, lambda y, y1: y, batch_axis=batch_axis, padded=padded, count=count
    )
    tm = jax.tree_util.tree_map
    ends = tm(lambda a, e: jnp.concatenate([a[1:], e[None]]), ys, y_end)

    t_start, h = steps[0], steps[1]

    def at(j, theta):
        return tm(lambda a, b: (1.0 - theta) * a[j] + theta * b[j], ys, ends)

    def track(j, theta, _):
        # The track's quantities at the step's two ends, interpolated linearly (the index-valued ones
        # from the nearer end): not those of the interpolated state, whose tether nodes and climber
        # across a node crossing make a kink the series spring counts as a spike of energy.
        a = track_values(args, t_start[j], parts.join(*tm(lambda x: x[j], ys)))
        b = track_values(args, t_start[j] + h[j], parts.join(*tm(lambda x: x[j], ends)))
        return {key: _mix(key, a[key], b[key], theta) for key in a}

    track = jax.vmap(track)(*saves)
    snapshots = jax.vmap(lambda j, th: at(j, th)[0][snap_nodes, :3])(*snaps[:2])
    ok = jnp.all(jnp.isfinite(y_end[0])) & jnp.all(jnp.isfinite(y_end[1]))
    return track, snapshots, parts.join(*y_end), ok


#: the track's index-valued fields (taken from the nearer step end, not interpolated)
_INDEX_FIELDS = ("contact", "max_lateral_node", "max_vertical_node")


def _mix(key, a, b, theta):
    if key in _INDEX_FIELDS:
        return jnp.where(theta < 0.5, a, b)
    return (1.0 - theta) * a + theta * b


def padded_steps(plan: StepPlan, k: int, tb: float, size: int | None = None):
    """(first, stop, (starts, lengths, contacts)) of chunk ``k``'s steps, padded with steps of length 0
    at ``tb`` to ``size`` steps (default: the plan's longest chunk); NumPy."""
    a, b = plan.chunks[k]
    pad = (plan.per_chunk if size is None else size) - (b - a)
    starts = np.concatenate([plan.starts[a:b], np.full(pad, tb)])
    lengths = np.concatenate([plan.lengths[a:b], np.zeros(pad)])
    contacts = np.concatenate([plan.contacts[a:b], np.full(pad, plan.contacts[b - 1])]).astype(np.int32)
    return a, b, (starts, lengths, contacts)


def chunk_inputs(plan: StepPlan, k: int, tb: float, ts, snap_ts, size: int | None = None):
    """(number of real steps, steps, saves, snaps) of chunk ``k`` for :func:`rosw_chunk`, NumPy: the
    steps padded as :func:`padded_steps`, the saves and snapshots (step index, theta, time) placed
    in the chunk's real steps."""
    a, b, steps = padded_steps(plan, k, tb, size)
    real = (plan.starts[a:b], plan.lengths[a:b])
    saves = (*sample_steps(*real, ts), np.asarray(ts))
    snaps = (*sample_steps(*real, snap_ts), np.asarray(snap_ts))
    return b - a, steps, saves, snaps


def rosw_chunk_solver(plan: StepPlan, times, args, snap_nodes, energy0, first: int, timing: dict):
    """``solve_chunk(k, y) -> (record, final state, failure or None)`` of a ros2w climb for
    :func:`tether_jax.integrate.chunks.run_chunks`; ``times(k) = (ta, tb, ts, snap_ts)``."""
    g = jnp.asarray(GAMMA * float(np.max(plan.lengths)))  # the longest step (a sliver merge makes 1.1 max_dt)
    nodes_j = jnp.asarray(snap_nodes)

    def solve_chunk(k, y):
        ta, tb, ts, snap_ts = times(k)
        count, *inputs = chunk_inputs(plan, k, tb, ts, snap_ts)
        steps, saves, snaps = (tuple(map(jnp.asarray, x)) for x in inputs)
        call = (y, steps, saves, snaps, nodes_j, args, g, None, jnp.asarray(count, jnp.int32))
        if k == first:
            c0 = time.perf_counter()
            rosw_chunk.lower(*call).compile()
            timing["compile"] = time.perf_counter() - c0
        c0 = time.perf_counter()
        track, snap, y_end, ok = jax.block_until_ready(rosw_chunk(*call))
        record = {"index": k, "t_start": ta, "t_end": float(tb), "ts": ts, "snapshot_ts": snap_ts}
        record["snapshots"] = np.asarray(snap)
        track_keys, final_keys = record_keys(y)
        record.update({key: np.asarray(track[key]) for key in track_keys})
        record.update(final_arrays(y_end))
        record.update(
            steps=count, accepted_steps=count, rejected_steps=0, wall_time_s=time.perf_counter() - c0
        )
        record["energy_balance"] = energy_balance(record, energy0)
        if bool(ok) and all(np.all(np.isfinite(record[key])) for key in track_keys + final_keys):
            return record, y_end, None
        return record, y_end, climb_failure(record, False, count, ROSW, tb)

    return solve_chunk
