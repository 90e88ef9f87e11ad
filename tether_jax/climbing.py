"""A climbing elevator on the tether: :func:`climb` (MODEL.md sections 6-8, paper IV).

The state (:mod:`tether_jax.climb_dynamics`) is the tether's displacement from
its equilibrium and velocity, the elevators' positions, velocities, PI
integrals and drive work, and the damping's work. It is advanced by the same
jit-compiled diffrax solvers as the free tether (:mod:`tether_jax.integrate`),
chunk by chunk (:mod:`tether_jax.chunks`), each chunk checkpointed
(:mod:`tether_jax.checkpoints`) so an interrupted climb resumes where it
stopped. Every ``save_interval`` the elevators' track, the counterweight, the
largest lateral and vertical node deflections and the energy are saved; every
``snapshot_interval`` the shape of the tether (every k-th node).

Units: SI (s, m, m/s, N, J).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._validate import count, positive_float
from .checkpoints import Checkpoints, fingerprint
from .chunks import run_chunks
from .climb_dynamics import (
    Climber,
    ClimbState,
    ElevatorState,
    climb_energy,
    climb_field,
    climb_geometry,
    distance_to_radius,
    kink_energy,
    point_at_distance,
    stack_climbers,
)
from .climb_limits import DEFAULT_MAX_CHUNKS, DEFAULT_MAX_MEMORY_BYTES, check_climb_size
from .climb_result import Climb
from .control import SpeedProfile
from .diagnosis import EnergyDriftError, MaxStepsError, NonFiniteError, SimulationError, StateBoundError
from .dynamics import make_reference
from .elevator import Coupling, check_r_min, coupling_forces, static_offset
from .equilibrium import Equilibrium, ensure_feasible
from .integrate import SOLVERS
from .params import TetherParams
from .simulation import chunk_times, saved_nodes
from .state import TetherDeviation, component_major, flat_rows, pack

__all__ = ["CLIMB_FORMAT", "climb", "initial_climb_state", "paper_climber"]

CLIMB_FORMAT = "tether_jax.climb/1"
PAPER_START = 100.0  # m along the tether: the paper's 0.1 km
PAPER_RESIDUAL_TIME = 140 * 3600.0  # s parked after arrival

_TRACK = (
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
_FINAL = (
    "final_displacements",
    "final_velocities",
    "final_positions",
    "final_elevator_velocities",
    "final_integral",
    "final_drive_work",
    "final_damping_work",
    "final_tidal_work",
)
_SCALARS = ("index", "t_start", "t_end", "steps", "accepted_steps", "rejected_steps", "wall_time_s")


def paper_climber(
    equilibrium: Equilibrium,
    params: TetherParams,
    *,
    speed: float = 50.0,
    mass: float = 1000.0,
    start_distance: float = PAPER_START,
    accel_distance: float = 25e3,
    decel_time: float = 1000.0,
    start_time: float = 0.0,
) -> Climber:
    """The paper's climber: from 0.1 km up the tether to where it reaches the GEO radius (MODEL.md 8).

    H_f is the distance along the equilibrium tether from the start to the
    point at the GEO radius r_GEO = (mu / omega^2)^(1/3).
    """
    to_geo = distance_to_radius(equilibrium, float(params.earth.geo_radius))
    profile = SpeedProfile(
        distance=to_geo - start_distance,
        cruise_speed=speed,
        accel_distance=accel_distance,
        decel_time=decel_time,
        start_time=start_time,
    )
    return Climber(profile=profile, mass=mass, start_distance=start_distance)


def initial_climb_state(
    params: TetherParams,
    equilibrium: Equilibrium,
    climbers: Climber,
    coupling: Coupling,
    *,
    settle: bool = True,
) -> ClimbState:
    """The tether at equilibrium and the climbers at rest at their start points.

    ``settle``: place each climber at the transverse offset from its chord where
    the normal force balances its static load across the tether (its weight and
    the centrifugal force), so it starts at rest in its local equilibrium;
    False starts it on the straight tether (the paper's "begins from rest"),
    which sets off a transverse bead oscillation of metres.
    """
    system = equilibrium.system(params)
    pos, k_list = [], []
    for s0, m in zip(np.atleast_1d(climbers.start_distance), np.atleast_1d(climbers.mass), strict=True):
        k, r0 = point_at_distance(equilibrium, float(s0))
        pts = np.vstack([np.asarray(equilibrium.anchor)[None], np.asarray(equilibrium.positions)])
        if settle:
            ra, rb = pts[k], pts[k + 1]
            cf = coupling_forces(
                jnp.asarray(r0),
                jnp.asarray(ra),
                jnp.asarray(rb),
                system.stiffness[k],
                system.rest_lengths[k],
                coupling.r_min,
                0.0,
            )
            from . import forces

            load = float(m) * forces.specific_force(jnp.asarray(r0), system.earth)
            r0 = r0 + np.asarray(
                static_offset(
                    jnp.asarray(r0), jnp.asarray(ra), jnp.asarray(rb), cf["tension"], coupling.r_min, load
                )
            )
        pos.append(r0)
        k_list.append(k)
    n_nodes, n_cl = equilibrium.positions.shape[0], len(pos)
    zeros = jnp.zeros((n_nodes, 3))
    elevator = ElevatorState(
        jnp.asarray(np.array(pos)), jnp.zeros((n_cl, 3)), jnp.zeros(n_cl), jnp.zeros(n_cl)
    )
    tides = jnp.zeros(()) if params.tides is not None else None
    return ClimbState(TetherDeviation(zeros, zeros), elevator, jnp.zeros(()), tides)


# ---------------------------------------------------------------- compiled chunk
def _track_fn(unpack, args):
    """The track's save function: a pytree (the traced ``args`` its leaves), not a closure over
    them: diffrax's caches keep the function, and a closure kept the tracers alive (issue 22)."""
    return jax.tree_util.Partial(_track, unpack, args)


def _track(unpack, args, t, y_flat, _):
    y = component_major(unpack(y_flat))
    _, terms = climb_field(t, y, args, axis=-1)
    dx, v = y.tether.displacements, y.tether.velocities
    system, reference, geometry, climbers, coupling = args
    lateral = jnp.abs(dx[:, 1])
    vertical = jnp.abs(dx @ geometry.vertical)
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
        "energy": climb_energy(system, reference, geometry, climbers, coupling, y),
        "damping_work": y.damping_work,
        "tidal_work": jnp.zeros(()) if y.tidal_work is None else y.tidal_work,
    }


@eqx.filter_jit
def _first_track(y0, args):
    """The track quantities of the initial state (the first row of a Climb's track)."""
    flat, unpack = pack(y0)
    return _track_fn(unpack, args)(0.0, flat, None)


def _flat_state(t, y_flat, args):
    del t, args
    return y_flat


def _snapshot(unpack, nodes, t, y_flat, _):
    del t
    return component_major(unpack(y_flat)).tether.displacements[nodes]


def _snapshot_fn(unpack, nodes):
    """The snapshots' save function, a pytree like :func:`_track_fn`'s."""
    return jax.tree_util.Partial(_snapshot, unpack, nodes)


@eqx.filter_jit
def _solve_chunk(y0, t0, t1, ts, snap_ts, dt0, args, snap_nodes, solver, controller, max_steps):
    return _chunk(y0, t0, t1, ts, snap_ts, dt0, args, snap_nodes, solver, controller, max_steps, track=True)


def _chunk(y0, t0, t1, ts, snap_ts, dt0, args, snap_nodes, solver, controller, max_steps, *, track: bool):
    """One chunk's solve: (track or states, snapshots, t_end, y_end, ok, hit_max, stats).

    ``track``: save the track quantities at ``ts`` (evaluated inside the
    solve's save loop, :func:`climb`'s way); False saves the flat state at
    ``ts`` instead, for the caller to evaluate the track after the solve
    (:mod:`tether_jax.climb_batch`: under ``vmap`` that compiles 5x faster).
    """
    y0_flat, unpack = pack(y0)
    system, reference, geometry, climbers, coupling = args
    args_cm = (system, reference.component_major(), geometry.component_major(), climbers, coupling)

    def field(t, y_flat, a):
        return flat_rows(climb_field(t, unpack(y_flat), a, axis=0)[0])

    saveat = diffrax.SaveAt(
        subs=[
            diffrax.SubSaveAt(ts=ts, fn=_track_fn(unpack, args) if track else _flat_state),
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


def _climb_solvers(native, params: TetherParams, climbers: Climber | None = None):
    """(solver table, native) for the climb's ``native`` option.

    The kernel has the half-sine :class:`SpeedProfile` built in: climbers with
    another profile (:class:`tether_jax.control.ShapedSpeedProfile`) use the
    pure-JAX solvers.
    """
    from . import native as _native
    from .integrate import NATIVE_CLIMB_SOLVERS

    if native not in (None, True, False):
        raise ValueError(f"native = {native!r} is invalid: valid values are None, True, False")
    tides = getattr(params, "tides", None) is not None
    if native and tides:
        raise ValueError(
            "native = True is invalid with tides: the climb kernel has none; use native=None or False"
        )
    other = climbers is not None and type(climbers.profile) is not SpeedProfile
    if native and other:
        raise ValueError(
            f"native = True is invalid with a {type(climbers.profile).__name__}: the climb kernel has only "
            "the half-sine SpeedProfile built in; use native=None or False"
        )
    if other:
        return SOLVERS, False
    if native and not _native.available():
        raise ValueError(
            f"native = True, but the native kernel is unavailable: {_native.unavailable_reason()}"
        )
    use = bool(native) or (native is None and not tides and _native.available())
    return (NATIVE_CLIMB_SOLVERS if use else SOLVERS), use


class _SplitNorm(eqx.Module):
    """max(RMS of the first ``n_tether`` entries, max |x| of the rest): the climb's error norm.

    A module (hashable, equal for equal sizes) so that equal configurations
    share one compilation.
    """

    n_tether: int = eqx.field(static=True)

    def __call__(self, x):
        tether = jnp.sqrt(jnp.mean(x[: self.n_tether] ** 2))
        return jnp.maximum(tether, jnp.max(jnp.abs(x[self.n_tether :])))


def _controller(y0, n_nodes, rtol, atol, velocity_atol, work_atol, jump_ts):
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
    )
    rtol_tree = ClimbState(
        TetherDeviation(full(rtol, (n_nodes, 3)), full(rtol, (n_nodes, 3))),
        ElevatorState(full(0.0, (k, 3)), full(rtol, (k, 3)), full(rtol, (k,)), full(rtol, (k,))),
        jnp.asarray(rtol),
        None if y0.tidal_work is None else jnp.asarray(rtol),
    )
    pid = diffrax.PIDController(
        rtol=pack(rtol_tree)[0], atol=pack(atol_tree)[0], norm=_SplitNorm(6 * n_nodes)
    )
    if jump_ts:
        return diffrax.ClipStepSizeController(pid, jump_ts=jnp.asarray(sorted(jump_ts)))
    return pid


# ---------------------------------------------------------------- shared by climb and climb_batch
def climb_args(params: TetherParams, equilibrium: Equilibrium, climbers: Climber, coupling: Coupling):
    """The vector field's ``args``: (system, reference, geometry, climbers, coupling), node-major."""
    system = equilibrium.system(params)
    return (
        system,
        make_reference(system, equilibrium.positions),
        climb_geometry(equilibrium),
        climbers,
        coupling,
    )


def jump_times(climbers: Climber, coupling: Coupling) -> list[float]:
    """Times where the force law jumps: every start and arrival with friction parking (else none)."""
    if coupling.parking != "friction":
        return []
    # The force law changes (drive <-> friction) at every start and arrival.
    ends = np.atleast_1d(np.asarray(climbers.profile.end_time))
    starts = np.atleast_1d(np.asarray(climbers.profile.start_time))
    return [float(x) for x in np.concatenate([starts, ends])]


def snapshot_nodes(n_nodes: int, node_stride: int | None) -> np.ndarray:
    """The snapshot nodes: every ``node_stride``-th (None: about 200 nodes) and the counterweight."""
    if node_stride is None:
        node_stride = max(1, math.ceil((n_nodes - 1) / 200))
    return saved_nodes(n_nodes, node_stride)


def energy_balance(record: dict, energy0) -> np.ndarray:
    """E(t) - E(0) less the drives' and the damping's work, per track save (J)."""
    work = np.sum(record["drive_work"], axis=-1) + record["damping_work"] + record["tidal_work"]
    return record["energy"] - np.asarray(energy0)[..., None] - work


def _residual_time(residual_time) -> float:
    try:
        residual_time = float(residual_time)
    except (TypeError, ValueError):
        raise ValueError(
            f"residual_time = {residual_time!r} is not a number (valid range is [0, inf) s)"
        ) from None
    if not (math.isfinite(residual_time) and residual_time >= 0):
        raise ValueError(f"residual_time = {residual_time} is invalid: valid range is [0, inf) s")
    return residual_time


class _SolveOptions(eqx.Module):
    """The validated solver options of a climb (shared by :func:`climb` and the batched climb)."""

    solver: str
    rtol: float
    atol: float
    velocity_atol: float
    chunk_duration: float
    save_interval: float
    snapshot_interval: float
    max_steps: int
    solver_obj: object
    dt0: object
    adaptive: bool

    @classmethod
    def make(
        cls,
        params,
        solvers,
        *,
        solver,
        rtol,
        atol,
        velocity_atol,
        dt0,
        fixed_dt,
        chunk_duration,
        save_interval,
        snapshot_interval,
        max_steps,
    ):
        if solver not in SOLVERS:
            raise ValueError(f"solver = {solver!r} is invalid: valid choices are {', '.join(SOLVERS)}")
        adaptive = solver != "rk4_fixed"
        rtol = positive_float("rtol", rtol, "")
        atol = positive_float("atol", atol, "m")
        velocity_atol = positive_float(
            "velocity_atol",
            atol * float(params.earth.omega) if velocity_atol is None else velocity_atol,
            "m/s",
        )
        chunk_duration = positive_float("chunk_duration", chunk_duration, "s")
        if max_steps is None:
            max_steps = min(max(16_384, math.ceil(chunk_duration / 1e-3)), 2**31 - 1)
        if adaptive:
            solver_obj = solvers[solver]()
            dt0_arr = None if dt0 is None else jnp.asarray(positive_float("dt0", dt0, "s"))
        else:
            solver_obj = solvers["rk4_fixed"]()
            dt0_arr = jnp.asarray(positive_float("fixed_dt", fixed_dt, "s"))
        return cls(
            solver=solver,
            rtol=rtol,
            atol=atol,
            velocity_atol=velocity_atol,
            chunk_duration=chunk_duration,
            save_interval=positive_float("save_interval", save_interval, "s"),
            snapshot_interval=positive_float("snapshot_interval", snapshot_interval, "s"),
            max_steps=count("max_steps", max_steps, 1, 2**31 - 1),
            solver_obj=solver_obj,
            dt0=dt0_arr,
            adaptive=adaptive,
        )

    def chunks(self, t1: float):
        """(n_chunks, chunk length (s), saves per chunk, snapshots per chunk) of a run to ``t1``.

        The counts follow chunk_duration (not t1), so climbs with equal options
        share one compilation (the arrays' shapes are static).
        """
        n_chunks = max(1, math.ceil(t1 / self.chunk_duration - 1e-9))
        saves = max(1, math.ceil(self.chunk_duration / self.save_interval - 1e-9))
        snaps = max(1, math.ceil(self.chunk_duration / self.snapshot_interval - 1e-9))
        return n_chunks, t1 / n_chunks, saves, snaps

    def controller(self, y0, n_nodes, jumps):
        if not self.adaptive:
            return diffrax.ConstantStepSize()
        work_atol = 1.0  # J
        return _controller(y0, n_nodes, self.rtol, self.atol, self.velocity_atol, work_atol, jumps)


# ---------------------------------------------------------------- climb
def climb(
    params: TetherParams,
    equilibrium: Equilibrium,
    climbers: Climber | Sequence[Climber] | None = None,
    *,
    speed: float = 50.0,
    mass: float = 1000.0,
    coupling: Coupling | None = None,
    settle: bool = True,
    residual_time: float = PAPER_RESIDUAL_TIME,
    t1: float | None = None,
    solver: str = "dopri8",
    rtol: float = 1e-8,
    atol: float = 1.0,
    velocity_atol: float | None = None,
    dt0: float | None = None,
    fixed_dt: float = 0.05,
    chunk_duration: float = 4 * 3600.0,
    save_interval: float = 120.0,
    snapshot_interval: float = 3600.0,
    node_stride: int | None = None,
    max_steps: int | None = None,
    checkpoint_dir: str | os.PathLike | None = None,
    progress: bool | None = None,
    on_chunk: Callable[[int, dict], None] | None = None,
    throw: bool = True,
    native: bool | None = None,
    energy_tolerance: float | None = 1e-3,
    max_displacement: float | None = None,
    max_chunks: int = DEFAULT_MAX_CHUNKS,
    max_memory_bytes: float = DEFAULT_MAX_MEMORY_BYTES,
) -> Climb:
    """Simulate elevators climbing (or descending) the tether from its equilibrium (MODEL.md 6-8).

    Args:
        params: the tether.
        equilibrium: ``solve_equilibrium(params, latitude)``.
        climbers: one :class:`Climber`, a list (K climbers), or None for the
            paper's climber (:func:`paper_climber`: ``speed`` m/s, ``mass`` kg,
            from 0.1 km to the GEO radius).
        coupling: the contact model (:class:`tether_jax.elevator.Coupling`):
            R_min, the drive's reaction on the tether, parking.
        settle: start each climber at rest in its local static equilibrium
            (see :func:`initial_climb_state`).
        residual_time: time simulated after the last arrival (s); the paper's 140 h.
        t1: end time (s); default: the last arrival plus ``residual_time``.
        solver, rtol, atol, velocity_atol, dt0, fixed_dt: as :func:`tether_jax.simulate`;
            ``atol`` (m) also bounds the elevators' positions and the PI
            integral, ``velocity_atol`` (default ``atol * omega_E``) all
            velocities. At the default atol of 1 m the studies' answers agree
            with a 100x tighter solve to 1e-5 (benchmarks/RESULTS.md); the
            step is then bound by stability, not accuracy.
        chunk_duration: one compiled solve, progress tick and checkpoint per chunk (s).
        save_interval: spacing of the track saves (s).
        snapshot_interval: spacing of the tether-shape snapshots (s).
        node_stride: snapshot every k-th node (and the counterweight); None: about 200 nodes.
        max_steps: step limit per chunk; None allows a mean step of 1 ms.
        checkpoint_dir: write each chunk there and resume from it.
        progress, on_chunk, throw: as :func:`tether_jax.simulate`.
        native: step with the native climb kernel of :mod:`tether_jax.native`
            (the same tableau, tether field and climber terms in C++, tested
            equal to the JAX ones stage by stage; several times faster per step
            at n = 1000). None: when it is available and there are no tides;
            True: require it; False: the pure-JAX solvers (the reference, and
            the derivatives either way). ``stats["native"]`` says which ran.
        energy_tolerance: stop when the energy balance (the Jacobi integral's
            change less the work of the drives and the damping) exceeds this
            fraction of the drives' work plus ten times the climbers' kink
            energy (:func:`tether_jax.climb_dynamics.kink_energy`, at least 1e6
            J); None: no check. The coupling law leaves a balance of the
            order of the kink energy (docs/climb.md).
        max_displacement: stop when a node moves farther than this from its
            equilibrium (m); default 0.1 L. A climber farther from its chord
            than a segment's length stops the run too.
        max_chunks: the most chunks a run may have (t1 / chunk_duration).
        max_memory_bytes: the most memory the saved output may take (estimated
            up front by :func:`tether_jax.climb_limits.climb_memory`; default 2 GiB).
            Both are checked before anything is compiled (ValueError).

    Returns:
        A :class:`tether_jax.climb_result.Climb`.
    """
    coupling = Coupling() if coupling is None else coupling
    if not isinstance(coupling, Coupling):
        raise ValueError(f"coupling must be a tether_jax.elevator.Coupling, got {type(coupling).__name__}")
    if climbers is None:
        climbers = paper_climber(equilibrium, params, speed=speed, mass=mass)
    ensure_feasible(params, equilibrium, "climb")
    check_r_min(coupling, params)
    climbers = stack_climbers(climbers)
    solvers, native = _climb_solvers(native, params, climbers)
    _check_climbers(params, equilibrium, climbers)
    residual_time = _residual_time(residual_time)
    arrival = float(np.max(np.asarray(climbers.profile.end_time)))
    t1 = positive_float("t1", arrival + residual_time if t1 is None else t1, "s")
    opts = _SolveOptions.make(
        params,
        solvers,
        solver=solver,
        rtol=rtol,
        atol=atol,
        velocity_atol=velocity_atol,
        dt0=dt0,
        fixed_dt=fixed_dt,
        chunk_duration=chunk_duration,
        save_interval=save_interval,
        snapshot_interval=snapshot_interval,
        max_steps=max_steps,
    )
    n_nodes = equilibrium.positions.shape[0]
    snap_nodes = snapshot_nodes(n_nodes, node_stride)
    check_climb_size(
        t1, opts.chunk_duration, opts.save_interval, opts.snapshot_interval, n_nodes, len(snap_nodes),
        int(np.size(climbers.mass)), max_chunks, max_memory_bytes,
    )  # fmt: skip
    n_chunks = opts.chunks(t1)[0]

    y0 = initial_climb_state(params, equilibrium, climbers, coupling, settle=settle)
    args = climb_args(params, equilibrium, climbers, coupling)
    controller = opts.controller(y0, n_nodes, jump_times(climbers, coupling))

    choices = (settle, native, solver, dt0, fixed_dt)
    fp = _fingerprint(params, equilibrium, climbers, coupling, y0, choices, opts, t1, snap_nodes)
    store = _store(checkpoint_dir, n_chunks, fp)
    records = store.load() if store is not None else []
    timing = {"compile": 0.0}
    energy0 = float(_first_track(y0, args)["energy"])  # the Jacobi integral at t = 0
    solve_chunk = _chunk_solver(
        opts, t1, solver, y0, args, controller, snap_nodes, energy0, len(records), timing
    )
    y_start = y0 if not records else _state_from_record(records[-1], y0.tidal_work is not None)
    start = time.perf_counter()
    bounds = ClimbBounds.make(params, equilibrium, climbers, energy_tolerance, max_displacement)
    records, failure = run_chunks(
        solve_chunk,
        y_start,
        records,
        n_chunks,
        store=store,
        progress=progress,
        check=bounds.check,
        desc=f"climb {t1 / 3600:.4g} h",
        on_chunk=on_chunk,
    )
    if failure is not None and throw:
        raise failure
    stats = {
        "steps": sum(r["steps"] for r in records),
        "accepted_steps": sum(r["accepted_steps"] for r in records),
        "rejected_steps": sum(r["rejected_steps"] for r in records),
        "chunks": n_chunks,
        "chunks_done": len(records),
        "wall_time_s": time.perf_counter() - start,
        "compile_time_s": timing["compile"],
        "solve_time_s": sum(r["wall_time_s"] for r in records),
        "solver": solver,
        "rtol": opts.rtol,
        "atol": opts.atol,
        "native": native,
    }
    return Climb.from_records(
        records,
        y0,
        args,
        snap_nodes,
        equilibrium,
        climbers,
        coupling,
        stats,
        "successful" if failure is None else str(failure),
    )


def _fingerprint(params, equilibrium, climbers, coupling, y0, choices, opts, t1, snap_nodes):
    """What a checkpointed climb chunk depends on (not max_steps or the physics bounds);
    ``choices`` = (settle, native, solver, dt0, fixed_dt) as given."""
    settle, native, solver, dt0, fixed_dt = choices
    n_chunks, _, saves, snaps = opts.chunks(t1)
    return fingerprint(
        CLIMB_FORMAT,
        [params.n_segments, coupling.parking, settle, native],
        (params, equilibrium.positions, equilibrium.masses, climbers, coupling, y0),
        t1,
        solver,
        opts.rtol,
        opts.atol,
        opts.velocity_atol,
        dt0,
        fixed_dt,
        n_chunks,
        saves,
        snaps,
        snap_nodes,
    )


def _store(checkpoint_dir, n_chunks: int, fp: str) -> Checkpoints | None:
    if checkpoint_dir is None:
        return None
    return Checkpoints(
        checkpoint_dir,
        fp,
        n_chunks,
        fmt=CLIMB_FORMAT,
        array_keys=("ts", "snapshot_ts", "snapshots") + _TRACK + _FINAL,
        scalar_keys=_SCALARS,
        units=_UNITS,
    )


def _chunk_solver(opts, t1, solver, y0, args, controller, snap_nodes, energy0, first: int, timing: dict):
    """``solve_chunk(k, y) -> (record, final state, failure or None)`` for :func:`run_chunks`;
    the first chunk solved here also records the compile time in ``timing``."""
    n_chunks, chunk_len, saves, snaps = opts.chunks(t1)
    nodes_j = jnp.asarray(snap_nodes)

    def solve_chunk(k, y):
        ta, tb, ts = chunk_times(k, n_chunks, chunk_len, t1, saves)
        _, _, snap_ts = chunk_times(k, n_chunks, chunk_len, t1, snaps)
        call = (y, jnp.asarray(ta), jnp.asarray(tb), jnp.asarray(ts), jnp.asarray(snap_ts), opts.dt0, args)
        call = (*call, nodes_j, opts.solver_obj, controller, opts.max_steps)
        if k == first:
            c0 = time.perf_counter()
            _solve_chunk.lower(*call).compile()
            timing["compile"] = time.perf_counter() - c0
        c0 = time.perf_counter()
        track, snap, t_end, y_end, ok, hit_max, stats = jax.block_until_ready(_solve_chunk(*call))
        record = {
            "index": k,
            "t_start": ta,
            "t_end": float(t_end),
            "ts": ts,
            "snapshot_ts": snap_ts,
            "snapshots": np.asarray(snap),
        }
        record.update({key: np.asarray(track[key]) for key in _TRACK})
        record.update(_final_arrays(y_end))
        record.update(
            steps=int(stats["num_steps"]),
            accepted_steps=int(stats["num_accepted_steps"]),
            rejected_steps=int(stats["num_rejected_steps"]),
            wall_time_s=time.perf_counter() - c0,
        )
        record["energy_balance"] = energy_balance(record, energy0)
        if bool(ok) and all(np.all(np.isfinite(record[key])) for key in _TRACK + _FINAL):
            return record, y_end, None
        return record, y_end, _failure(record, bool(hit_max), opts.max_steps, solver, tb)

    return solve_chunk


_UNITS = {
    "ts": "s",
    "positions": "m",
    "velocities": "m/s",
    "integral": "m",
    "drive_work": "J",
    "distance": "m",
    "relative_speed": "m/s",
    "target_speed": "m/s",
    "drive": "N",
    "tension": "N",
    "energy": "J",
    "max_lateral": "m",
    "max_vertical": "m",
    "snapshots": "m",
}


class ClimbBounds(eqx.Module):
    """The physical bounds every chunk of a climb must keep (checked before it is stored)."""

    energy_tolerance: float | None
    energy_floor: float
    max_displacement: float
    max_offset: float
    surface: float = 0.0  # the Earth's radius (m)
    anchor: np.ndarray | None = None  # (3,) m
    bottom_tangent: np.ndarray | None = None  # (3,) the equilibrium's first chord, anchor upward
    top: np.ndarray | None = None  # (3,) the counterweight at equilibrium (m)
    top_tangent: np.ndarray | None = None  # (3,) the equilibrium's last chord, upward

    @classmethod
    def make(cls, params, equilibrium, climbers, energy_tolerance, max_displacement) -> ClimbBounds:
        """The bounds of :func:`climb`'s ``energy_tolerance`` and ``max_displacement`` for one tether."""
        return cls(
            energy_tolerance=None
            if energy_tolerance is None
            else positive_float("energy_tolerance", energy_tolerance, ""),
            max_displacement=positive_float(
                "max_displacement",
                0.1 * float(params.length) if max_displacement is None else max_displacement,
                "m",
            ),
            max_offset=float(np.max(np.asarray(params.segment_lengths))),
            energy_floor=max(1e6, 10.0 * kink_energy(params, equilibrium, climbers)),
            **_extent(params, equilibrium),
        )

    def check(self, record) -> Exception | None:
        where = f"in chunk {record['index']} ([{record['t_start']:.6g}, {record['t_end']:.6g}] s)"
        ts = record["ts"]
        # First the climbers' place (a clamped distance along the tether would hide it), whatever
        # the energy tolerance.
        off = self._off_tether(record, where)
        if off is not None:
            return off
        if self.energy_tolerance is not None:
            balance = record["energy_balance"]
            work = (
                np.abs(record["drive_work"]).sum(axis=-1)
                + np.abs(record["damping_work"])
                + np.abs(record["tidal_work"])
            )
            bound = self.energy_tolerance * work + self.energy_floor
            bad = ~(np.abs(balance) <= bound)
            if np.any(bad):
                i = int(np.argmax(bad))
                return EnergyDriftError(
                    f"the climb's energy balance (Jacobi integral change less the drives' and damping's work) "
                    f"reached {balance[i]:.3g} J by t = {ts[i]:.6g} s {where}: beyond energy_tolerance = "
                    f"{self.energy_tolerance:.3g} of the work {work[i]:.3g} J plus {self.energy_floor:.3g} J (ten "
                    "times the climbers' kink energy, at least 1e6 J); the step is unstable or "
                    "inaccurate (tighten rtol and atol), or change energy_tolerance",
                    float(ts[i]),
                )
        worst = np.maximum(record["max_lateral"], record["max_vertical"])
        worst = np.maximum(worst, np.linalg.norm(record["counterweight_displacement"], axis=-1))
        offset = np.max(record["offset"], axis=-1)
        for values, limit, what in (
            (worst, self.max_displacement, "a node moved"),
            (offset, self.max_offset, "a climber moved off its chord by"),
        ):
            bad = ~(values <= limit)
            if np.any(bad):
                i = int(np.argmax(bad))
                name = "max_displacement" if limit == self.max_displacement else "the segment length"
                return StateBoundError(
                    f"{what} {values[i]:.4g} m by t = {ts[i]:.6g} s {where}, beyond {name} = {limit:.4g} m: the "
                    "solution is not physical (an unstable step, or a load the tether cannot carry)",
                    float(ts[i]),
                )
        return None

    def _off_tether(self, record, where) -> Exception | None:
        """A climber below the Earth's surface, below the anchor along the tether, or beyond the counterweight."""
        if self.anchor is None:
            return None
        pos = np.asarray(record["positions"], float)  # (T, K, 3)
        ts = record["ts"]
        top = self.top + np.asarray(record["counterweight_displacement"], float)[:, None, :]
        for values, what in (
            (
                self.surface - np.linalg.norm(pos, axis=-1),
                "below the Earth's surface (Earth.radius = {surface:.6g} m)",
            ),
            ((self.anchor - pos) @ self.bottom_tangent, "below the anchor along the tether, off its extent"),
            ((pos - top) @ self.top_tangent, "beyond the counterweight along the tether, off its extent"),
        ):
            bad = ~(values <= 0.0)
            if np.any(bad):
                i, k = np.unravel_index(int(np.argmax(bad)), bad.shape)
                label = f"climber {k}" if bad.shape[1] > 1 else "the climber"
                return StateBoundError(
                    f"{label} went {values[i, k]:.4g} m {what.format(surface=self.surface)} by t = {ts[i]:.6g} s "
                    f"{where}: the solution is not physical (its profile or its controller took it off the "
                    "tether); shorten its distance or start it farther from the ends",
                    float(ts[i]),
                )
        return None


def _extent(params, equilibrium) -> dict:
    """The ends of the tether for :meth:`ClimbBounds.check`: the surface, the anchor and the counterweight."""
    anchor = np.asarray(equilibrium.anchor, float)
    nodes = np.asarray(equilibrium.positions, float)
    pts = np.vstack([anchor[None], nodes])
    first, last = pts[1] - pts[0], pts[-1] - pts[-2]
    return {
        "surface": float(params.earth.radius),
        "anchor": anchor,
        "bottom_tangent": first / np.linalg.norm(first),
        "top": nodes[-1],
        "top_tangent": last / np.linalg.norm(last),
    }


def _final_arrays(y: ClimbState) -> dict:
    return {
        "final_displacements": np.asarray(y.tether.displacements),
        "final_velocities": np.asarray(y.tether.velocities),
        "final_positions": np.asarray(y.elevator.positions),
        "final_elevator_velocities": np.asarray(y.elevator.velocities),
        "final_integral": np.asarray(y.elevator.integral),
        "final_drive_work": np.asarray(y.elevator.drive_work),
        "final_damping_work": np.asarray(y.damping_work),
        "final_tidal_work": np.asarray(0.0 if y.tidal_work is None else y.tidal_work),
    }


def _state_from_record(r: dict, tides: bool = False) -> ClimbState:
    """The state at the end of a chunk's record (``tides``: the state carries the tides' work)."""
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
    )


def _failure(record, hit_max, max_steps, solver, t_goal) -> SimulationError:
    k, ta, t_stop = record["index"], record["t_start"], record["t_end"]
    where = f"in chunk {k} ([{ta:.6g}, {t_goal:.6g}] s)"
    if hit_max:
        from .diagnosis import max_steps_error

        return max_steps_error(record, max_steps, solver, where, t_goal)
    bad = [key for key in _TRACK + _FINAL if not np.all(np.isfinite(record[key]))]
    if bad:
        return NonFiniteError(
            f"the climb's state became non-finite (NaN/inf) by t = {t_stop:.6g} s {where} ({', '.join(bad[:4])}); "
            f"the solve stopped there; no result for t > {t_stop:.6g} s exists"
        )
    return MaxStepsError(
        f"the climb's solve failed at t = {t_stop:.6g} s {where} (diffrax result not successful)"
    )


def _check_climbers(params: TetherParams, equilibrium: Equilibrium, climbers: Climber) -> None:
    """Refuse climbers that would leave the tether (before anything is compiled)."""
    if equilibrium.positions.shape != (params.n_segments + 1, 3):
        raise ValueError(
            f"equilibrium has {equilibrium.positions.shape[0]} nodes but params.n_segments = {params.n_segments} "
            f"needs {params.n_segments + 1}: solve the equilibrium with these params"
        )
    from .climb_dynamics import arc_positions

    top = float(arc_positions(equilibrium)[-1])
    starts = np.atleast_1d(np.asarray(climbers.start_distance, dtype=float))
    ends = np.atleast_1d(np.asarray(climbers.end_distance, dtype=float))
    for i, (s, e) in enumerate(zip(starts, ends, strict=True)):
        label = f"climber {i}" if starts.size > 1 else "the climber"
        if not 0 < s < top:
            raise ValueError(
                f"Climber.start_distance = {s} m is invalid for {label}: valid range is (0, {top:.6g}) m along the "
                "tether (the anchor to the counterweight)"
            )
        if not 0 < e < top:
            raise ValueError(
                f"the profile of {label} ends at {e:.6g} m along the tether, off the tether: its start "
                f"({s:.6g} m) plus direction x distance must lie in (0, {top:.6g}) m (the anchor to the counterweight)"
            )
