"""The climb's compiled chunk: one diffrax solve of the climb field with its track and snapshots saved.

Also what a chunk's record holds (:data:`TRACK_FIELDS`, :data:`FINAL_FIELDS`,
:data:`SCALAR_FIELDS`) and the state read back from it (checkpoints, batches).
Units: SI.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..integrate.methods import SOLVERS
from ..integrate.state import TetherDeviation, component_major, flat_rows, pack
from ..native.dispatch import NATIVE_CLIMB_SOLVERS, native_choice
from ..physics.climber import (
    ClimbArgs,
    Climber,
    ClimbState,
    ElevatorState,
    climb_energy,
    climb_field,
)
from ..physics.dynamics import TetherSystem
from ..physics.elevator import Coupling

__all__ = ["BOOK_FIELDS", "FEEDBACK_FIELDS", "FINAL_FIELDS", "SCALAR_FIELDS", "TRACK_FIELDS", "climb_chunk", "climb_solvers", "compiled_climb_chunk", "final_arrays", "first_track", "state_from_record", "step_controller", "track_fn", "track_values", "record_keys"]

TRACK_FIELDS = (
    "positions",
    "velocities",
    "integral",
    "drive_work",
    "contact",
    "xi",
    "distance",
    "relative_speed",
    "target_speed",
    "drive",
    "tension",
    "offset",
    "counterweight_displacement",
    "counterweight_velocity",
    "max_lateral",
    "max_lateral_node",
    "max_vertical",
    "max_vertical_node",
    "energy",
    "damping_work",
    "tidal_work",
)
#: the suppression's energy books (MODEL.md 10) and a feedback platform's offsets (e, n), in a
#: climb's track and record only when its state carries them (so that the records and checkpoints
#: of a climb without them are as before)
BOOK_FIELDS = ("damper_work", "anchor_work", "anchor_offset")
#: what the track adds for a feedback platform: its speed sqrt(e'^2 + n'^2) (m/s) at the saves
FEEDBACK_FIELDS = ("anchor_speed",)
FINAL_FIELDS = (
    "final_displacements",
    "final_velocities",
    "final_positions",
    "final_elevator_velocities",
    "final_integral",
    "final_drive_work",
    "final_damping_work",
    "final_tidal_work",
)
SCALAR_FIELDS = ("index", "t_start", "t_end", "steps", "accepted_steps", "rejected_steps", "wall_time_s")



def track_fn(unpack, args: ClimbArgs):
    """The track's save function: a pytree (the traced ``args`` its leaves), not a closure over
    them: diffrax's caches keep the function, and a closure kept the tracers alive (issue 22)."""
    return jax.tree_util.Partial(_track, unpack, args)


def _track(unpack, args, t, y_flat, _):
    return track_values(args, t, component_major(unpack(y_flat)))


def track_values(args: ClimbArgs, t, y: ClimbState) -> dict:
    """The track quantities (:data:`TRACK_FIELDS`, and the books the state carries) of the node-major
    state ``y`` at time ``t`` (s)."""
    _, terms = climb_field(t, y, args, axis=-1)
    dx, v = y.tether.displacements, y.tether.velocities
    lateral = jnp.abs(dx[:, 1])
    vertical = jnp.abs(dx @ args.geometry.vertical)
    return {
        "positions": y.elevator.positions,
        "velocities": y.elevator.velocities,
        "integral": y.elevator.integral,
        "drive_work": y.elevator.drive_work,
        "contact": terms["contact"].astype(jnp.float64),
        "xi": terms["xi"],
        "distance": terms["distance"],
        "relative_speed": terms["relative_speed"],
        "target_speed": terms["target_speed"],
        "drive": terms["drive"],
        "tension": terms["tension"],
        "offset": terms["offset"],
        "counterweight_displacement": dx[-1],
        "counterweight_velocity": v[-1],
        "max_lateral": jnp.max(lateral),
        "max_lateral_node": jnp.argmax(lateral).astype(jnp.float64),
        "max_vertical": jnp.max(vertical),
        "max_vertical_node": jnp.argmax(vertical).astype(jnp.float64),
        "energy": climb_energy(args.system, args.reference, args.geometry, args.climbers, args.coupling, y, t),
        "damping_work": y.damping_work,
        "tidal_work": jnp.zeros(()) if y.tidal_work is None else y.tidal_work,
        **{key: getattr(y, key) for key in BOOK_FIELDS if getattr(y, key) is not None},
        **({} if y.anchor_offset is None else {"anchor_speed": jnp.linalg.norm(terms["anchor_rates"])}),
    }


@eqx.filter_jit
def first_track(y0, args):
    """The track quantities of the initial state (the first row of a Climb's track)."""
    flat, unpack = pack(y0)
    return track_fn(unpack, args)(0.0, flat, None)


def _flat_state(t, y_flat, args):
    del t, args
    return y_flat


def _snapshot(unpack, nodes, t, y_flat, _):
    del t
    return component_major(unpack(y_flat)).tether.displacements[nodes]


def _snapshot_fn(unpack, nodes):
    """The snapshots' save function, a pytree like :func:`track_fn`'s."""
    return jax.tree_util.Partial(_snapshot, unpack, nodes)


@eqx.filter_jit
def compiled_climb_chunk(y0, t0, t1, ts, snap_ts, dt0, args, snap_nodes, solver, controller, max_steps):
    return climb_chunk(y0, t0, t1, ts, snap_ts, dt0, args, snap_nodes, solver, controller, max_steps, track=True)


def climb_chunk(y0, t0, t1, ts, snap_ts, dt0, args, snap_nodes, solver, controller, max_steps, *, track: bool):
    """One chunk's solve: (track or states, snapshots, t_end, y_end, ok, hit_max, stats).

    ``track``: save the track quantities at ``ts`` (evaluated inside the
    solve's save loop, :func:`climb`'s way); False saves the flat state at
    ``ts`` instead, for the caller to evaluate the track after the solve
    (:mod:`tether_jax.simulation.batch`: under ``vmap`` that compiles 5x faster).
    """
    y0_flat, unpack = pack(y0)
    args_cm = args.component_major()

    def field(t, y_flat, a):
        return flat_rows(climb_field(t, unpack(y_flat), a, axis=0)[0])

    saveat = diffrax.SaveAt(
        subs=[
            diffrax.SubSaveAt(ts=ts, fn=track_fn(unpack, args) if track else _flat_state),
            diffrax.SubSaveAt(ts=snap_ts, fn=_snapshot_fn(unpack, snap_nodes)),
            diffrax.SubSaveAt(t1=True),
        ]
    )
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field),
        solver,
        t0,
        t1,
        dt0,
        y0_flat,
        args=args_cm,
        saveat=saveat,
        stepsize_controller=controller,
        max_steps=max_steps,
        adjoint=diffrax.ForwardMode(),
        throw=False,
    )
    saved, snaps, last = sol.ys
    stats = {k: sol.stats[k] for k in ("num_steps", "num_accepted_steps", "num_rejected_steps")}
    ok = sol.result == diffrax.RESULTS.successful
    hit_max = sol.result == diffrax.RESULTS.max_steps_reached
    return saved, snaps, sol.ts[2][0], component_major(unpack(last[0])), ok, hit_max, stats


def climb_solvers(native, system: TetherSystem, climbers: Climber, coupling: Coupling):
    """(solver table, native, reason) for the climb's ``native`` option.

    The kernel's contract (:func:`tether_jax.native.contract.supports`) decides:
    it has no tides, and only the half-sine :class:`SpeedProfile` built in
    (climbers with a :class:`tether_jax.physics.control.ShapedSpeedProfile` use
    the pure-JAX solvers). ``reason``: why the pure-JAX solvers run (None when
    the kernel does); ``native = True`` with a refused input is a ValueError.
    """
    use, reason = native_choice(native, system, climbers, coupling)
    return (NATIVE_CLIMB_SOLVERS if use else SOLVERS), use, reason


class _SplitNorm(eqx.Module):
    """max(RMS of the first ``n_tether`` entries, max |x| of the rest): the climb's error norm.

    A module (hashable, equal for equal sizes) so that equal configurations
    share one compilation.
    """

    n_tether: int = eqx.field(static=True)

    def __call__(self, x):
        tether = jnp.sqrt(jnp.mean(x[: self.n_tether] ** 2))
        return jnp.maximum(tether, jnp.max(jnp.abs(x[self.n_tether :])))


def step_controller(y0, n_nodes, rtol, atol, velocity_atol, work_atol, jump_ts):
    """PID control with one tolerance per state component and a norm that weighs the elevators.

    The error norm is max(RMS over the tether's 6N components, max over the
    elevators' and the works' components): with an RMS over everything, a
    climber's few components would count 1/(6N) each and go unchecked at n = 1000.
    The elevators' absolute positions (1e7 m) get no relative tolerance.
    """
    k = y0.elevator.integral.shape[0]
    full = lambda v, shape: jnp.full(shape, v, jnp.float64)  # noqa: E731
    atol_tree = ClimbState(
        TetherDeviation(full(atol, (n_nodes, 3)), full(velocity_atol, (n_nodes, 3))),
        ElevatorState(
            full(atol, (k, 3)), full(velocity_atol, (k, 3)), full(atol, (k,)), full(work_atol, (k,))
        ),
        jnp.asarray(work_atol),
        None if y0.tidal_work is None else jnp.asarray(work_atol),
        None if y0.damper_work is None else jnp.asarray(work_atol),
        None if y0.anchor_work is None else jnp.asarray(work_atol),
        None if y0.anchor_offset is None else full(atol, (2,)),
    )
    rtol_tree = ClimbState(
        TetherDeviation(full(rtol, (n_nodes, 3)), full(rtol, (n_nodes, 3))),
        ElevatorState(full(0.0, (k, 3)), full(rtol, (k, 3)), full(rtol, (k,)), full(rtol, (k,))),
        jnp.asarray(rtol),
        None if y0.tidal_work is None else jnp.asarray(rtol),
        None if y0.damper_work is None else jnp.asarray(rtol),
        None if y0.anchor_work is None else jnp.asarray(rtol),
        None if y0.anchor_offset is None else full(rtol, (2,)),
    )
    pid = diffrax.PIDController(
        rtol=pack(rtol_tree)[0], atol=pack(atol_tree)[0], norm=_SplitNorm(6 * n_nodes)
    )
    if jump_ts:
        return diffrax.ClipStepSizeController(pid, jump_ts=jnp.asarray(sorted(jump_ts)))
    return pid



def final_arrays(y: ClimbState) -> dict:
    return {
        "final_displacements": np.asarray(y.tether.displacements),
        "final_velocities": np.asarray(y.tether.velocities),
        "final_positions": np.asarray(y.elevator.positions),
        "final_elevator_velocities": np.asarray(y.elevator.velocities),
        "final_integral": np.asarray(y.elevator.integral),
        "final_drive_work": np.asarray(y.elevator.drive_work),
        "final_damping_work": np.asarray(y.damping_work),
        "final_tidal_work": np.asarray(0.0 if y.tidal_work is None else y.tidal_work),
        **{f"final_{key}": np.asarray(getattr(y, key)) for key in BOOK_FIELDS if getattr(y, key) is not None},
    }


def record_keys(y0: ClimbState) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(track keys, final keys) of a climb from ``y0``: the books it carries added to the fields of before."""
    books = tuple(key for key in BOOK_FIELDS if getattr(y0, key) is not None)
    feedback = FEEDBACK_FIELDS if y0.anchor_offset is not None else ()
    return TRACK_FIELDS + books + feedback, FINAL_FIELDS + tuple(f"final_{key}" for key in books)


def state_from_record(r: dict, tides: bool = False, like: ClimbState | None = None) -> ClimbState:
    """The state at the end of a chunk's record (``tides``: the state carries the tides' work;
    ``like``: the damper and anchor books and the feedback platform's offsets are carried where
    this state has them)."""
    dampers = like is not None and like.damper_work is not None
    anchor = like is not None and like.anchor_work is not None
    platform = like is not None and like.anchor_offset is not None
    j = jnp.asarray
    return ClimbState(
        TetherDeviation(j(r["final_displacements"]), j(r["final_velocities"])),
        ElevatorState(
            j(r["final_positions"]),
            j(r["final_elevator_velocities"]),
            j(r["final_integral"]),
            j(r["final_drive_work"]),
        ),
        j(r["final_damping_work"]),
        j(r["final_tidal_work"]) if tides else None,
        j(r["final_damper_work"]) if dampers else None,
        j(r["final_anchor_work"]) if anchor else None,
        j(r["final_anchor_offset"]) if platform else None,
    )


