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
:data:`RAMP_DT` in the speed's ramps (measured: 20 s ramp steps take the energy
books' error from 1.6e-2 to 6.8e-4 of the drive's work at n = 1000). Each step
holds the contact spring of its middle (the profile's distance). W is
refactored at every chunk's start. The track and snapshots between step ends
are the linear interpolant of the two ends' states: second order, as the
method, and a convex combination, so it adds no energy to the node-scale waves
a step does not resolve (measured: the cubic Hermite interpolant with the
field's derivatives amplifies them by about h omega^2 and broke the energy
books by 17 % of the drive's work at n = 1000).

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

from ..integrate.rosenbrock import GAMMA, plan_grid, ros2_step, sample_steps
from ..physics.climber import ClimbArgs, ClimbState, posed_system
from .climb_chunk import final_arrays, record_keys, track_values
from .climb_setup import climb_failure, energy_balance
from .climb_w import (
    ClimbParts,
    border_columns,
    fixed_contact_field,
    local_jacobian,
    step_border,
    tether_w,
    w_solve,
)

__all__ = [
    "DEFAULT_DT",
    "RAMP_DT",
    "ROSW",
    "StepPlan",
    "check_rosw",
    "plan_steps",
    "rosw_chunk",
    "rosw_chunk_solver",
]

#: the solver's name (SolveOptions.solver, --solver)
ROSW = "ros2w"
#: the default largest step (s): every summary number within 1e-3 of Dopri8 at n = 1000 (docs/climb.md)
DEFAULT_DT = 100.0
#: the largest step in the speed ramps (s)
RAMP_DT = 20.0
#: the profile's distance is sampled this often to find the node crossings (s)
_SAMPLE = 1.0


def check_rosw(climbers, solve) -> float:
    """The largest step of a ros2w climb (s), or the one-line ValueError of what it does not carry."""
    k = int(np.size(np.asarray(climbers.mass)))
    if k != 1:
        raise ValueError(f"solver = 'ros2w' carries one climber, got {k}: use solver='dopri8' for several")
    return DEFAULT_DT if solve.max_dt is None else float(solve.max_dt)


def _distance(climber, times):
    prof = climber.profile
    travelled = np.asarray(jax.vmap(prof.travelled)(jnp.asarray(times)))
    return float(climber.start_distance) + float(climber.direction) * travelled


def _events(climber, arc):
    """(node crossing times, the start and arrival, the ramps as (a, b)) of one climber's profile."""
    prof = climber.profile
    t_start, arrival = float(prof.start_time), float(prof.end_time)
    tt = np.append(np.arange(t_start, arrival, _SAMPLE), arrival)
    dist = _distance(climber, tt)
    side = np.searchsorted(arc, dist, side="left")
    moved = np.nonzero(np.diff(side))[0]
    crossings = []
    for i in moved:  # the distance passes one node or more between samples i and i + 1
        lo, hi = sorted((side[i], side[i + 1]))
        for node in range(lo, hi):
            d0, d1 = dist[i] - arc[node], dist[i + 1] - arc[node]
            crossings.append(tt[i] + _SAMPLE * d0 / (d0 - d1) if d0 != d1 else tt[i])
    ramps = []
    for a, b in (("accel_time", None), (None, "decel_time")):
        dur = getattr(prof, a or b, None)
        if dur is not None and float(dur) > 0:
            ramps.append((t_start, t_start + float(dur)) if a else (arrival - float(dur), arrival))
    return np.asarray(crossings), (t_start, arrival), ramps


class StepPlan(eqx.Module):
    """The planned steps of a ros2w climb: starts, lengths (s), contact springs, chunk slices."""

    starts: np.ndarray
    lengths: np.ndarray
    contacts: np.ndarray
    chunks: tuple  # (first, stop) step index of each chunk
    per_chunk: int  # the compiled steps per chunk (the longest chunk's)
    crossings: int
    max_dt: float


def plan_steps(climber, arc, t1: float, n_chunks: int, chunk_len: float, max_dt: float) -> StepPlan:
    """The step grid on [0, t1] of one (unstacked) climber over the equilibrium's node ``arc`` (m)."""
    arc = np.asarray(arc)
    crossings, (t_start, arrival), ramps = _events(climber, arc)
    bounds = [k * chunk_len for k in range(1, n_chunks)]
    events = np.concatenate([crossings, [t_start, arrival], bounds])
    fine = [(a, b, min(RAMP_DT, max_dt)) for a, b in ramps]
    starts, lengths = plan_grid(0.0, t1, max_dt, events, fine)
    d_mid = _distance(climber, starts + 0.5 * lengths)
    contacts = np.clip(np.searchsorted(arc, d_mid, side="left"), 0, arc.shape[0] - 1).astype(np.int32)
    edges = np.searchsorted(starts, [k * chunk_len - 1e-6 for k in range(n_chunks)] + [t1], side="left")
    chunks = tuple((int(edges[k]), int(edges[k + 1])) for k in range(n_chunks))
    per_chunk = max(b - a for a, b in chunks)
    return StepPlan(starts, lengths, contacts, chunks, per_chunk, len(crossings), float(max_dt))


@eqx.filter_jit
def rosw_chunk(y: ClimbState, steps, saves, snaps, snap_nodes, args: ClimbArgs, g):
    """One chunk: (track at the saves, snapshots, final state, all finite) of ``y`` advanced over
    ``steps = (starts, lengths, contacts)``; ``saves``/``snaps`` = (step index, theta, time)."""
    starts, lengths, contacts = steps
    parts = ClimbParts.of(y)
    y0 = parts.split(y)
    # a feedback anchor placed at the state (W's tether and climber parts read the posed system)
    posed = lambda yy, t: dataclasses.replace(  # noqa: E731
        args, system=posed_system(args.system, parts.join(*yy), args.geometry, t)
    )
    tw = tether_w(posed(y0, starts[0]), y0[0], starts[0], g)

    def body(carry, xs):
        y, k_prev, z_prev = carry
        t, h, k = xs
        f = fixed_contact_field(parts, args, k)
        # W's border columns change only at a node crossing (a W-method may keep them; here exact)
        z = lax.cond(k == k_prev, lambda: z_prev, lambda: border_columns(tw, k))
        border = step_border(tw, g, local_jacobian(posed(y, t), t, y[0], y[1], k), k, jnp.minimum(GAMMA * h, g), z)
        y1, _ = ros2_step(f, lambda r: w_solve(tw, g, border, k, r), t, h, y)
        return (y1, k, z), y

    k0 = contacts[0]
    (y_end, _, _), ys = lax.scan(body, (y0, k0, border_columns(tw, k0)), (starts, lengths, contacts))
    tm = jax.tree_util.tree_map
    ends = tm(lambda a, e: jnp.concatenate([a[1:], e[None]]), ys, y_end)

    def at(j, theta):
        return tm(lambda a, b: (1.0 - theta) * a[j] + theta * b[j], ys, ends)

    track = jax.vmap(lambda j, th, t: track_values(args, t, parts.join(*at(j, th))))(*saves)
    snapshots = jax.vmap(lambda j, th: at(j, th)[0][snap_nodes, :3])(*snaps[:2])
    ok = jnp.all(jnp.isfinite(y_end[0])) & jnp.all(jnp.isfinite(y_end[1]))
    return track, snapshots, parts.join(*y_end), ok


def _padded(plan: StepPlan, k: int, tb: float):
    a, b = plan.chunks[k]
    pad = plan.per_chunk - (b - a)
    starts = np.concatenate([plan.starts[a:b], np.full(pad, tb)])
    lengths = np.concatenate([plan.lengths[a:b], np.zeros(pad)])
    contacts = np.concatenate([plan.contacts[a:b], np.full(pad, plan.contacts[b - 1])]).astype(np.int32)
    return a, b, (jnp.asarray(starts), jnp.asarray(lengths), jnp.asarray(contacts))


def rosw_chunk_solver(plan: StepPlan, times, args, snap_nodes, energy0, first: int, timing: dict):
    """``solve_chunk(k, y) -> (record, final state, failure or None)`` of a ros2w climb for
    :func:`tether_jax.integrate.chunks.run_chunks`; ``times(k) = (ta, tb, ts, snap_ts)``."""
    g = jnp.asarray(GAMMA * plan.max_dt)
    nodes_j = jnp.asarray(snap_nodes)

    def solve_chunk(k, y):
        ta, tb, ts, snap_ts = times(k)
        a, b, steps = _padded(plan, k, tb)
        real = (plan.starts[a:b], plan.lengths[a:b])
        saves = (*map(jnp.asarray, sample_steps(*real, ts)), jnp.asarray(ts))
        snaps = (*map(jnp.asarray, sample_steps(*real, snap_ts)), jnp.asarray(snap_ts))
        call = (y, steps, saves, snaps, nodes_j, args, g)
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
            steps=b - a, accepted_steps=b - a, rejected_steps=0, wall_time_s=time.perf_counter() - c0
        )
        record["energy_balance"] = energy_balance(record, energy0)
        if bool(ok) and all(np.all(np.isfinite(record[key])) for key in track_keys + final_keys):
            return record, y_end, None
        return record, y_end, climb_failure(record, False, b - a, ROSW, tb)

    return solve_chunk
