"""What :func:`tether_jax.climb` and :func:`tether_jax.simulation.batch.climb_batch` share.

The paper's climber, the starting state, the vector-field parameters, the
solver options, the physics bounds and the failures of a climb. Units: SI.
"""

from __future__ import annotations

import math
import time

import diffrax
import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._base.validate import count, positive_float
from ..equilibrium.chain import Equilibrium
from ..integrate.diagnosis import (
    EnergyDriftError,
    MaxStepsError,
    NonFiniteError,
    SimulationError,
    StateBoundError,
)
from ..integrate.options import ROSW, SOLVER_NAMES, SaveOptions, SolveOptions
from ..integrate.state import TetherDeviation
from ..physics.climber import (
    ClimbArgs,
    Climber,
    ClimbState,
    ElevatorState,
    climb_geometry,
    distance_to_radius,
    kink_energy,
    point_at_distance,
)
from ..physics.control import SpeedProfile
from ..physics.dynamics import make_reference
from ..physics.elevator import Coupling, coupling_forces, static_offset
from ..physics.params import TetherParams
from .climb_chunk import BOOK_FIELDS, FEEDBACK_FIELDS, FINAL_FIELDS, TRACK_FIELDS, step_controller
from .climb_limits import check_climb_size
from .free import saved_nodes

__all__ = ["PAPER_RESIDUAL_TIME", "PAPER_START", "ClimbBounds", "ClimbSolveOptions", "check_climbers", "climb_stats", "plan_climb", "climb_args", "initial_climb_state", "paper_climber"]

PAPER_START = 100.0  # m along the tether: the paper's 0.1 km
PAPER_RESIDUAL_TIME = 140 * 3600.0  # s parked after arrival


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
    suppression=None,
) -> ClimbState:
    """The tether at equilibrium and the climbers at rest at their start points.

    ``settle``: place each climber at the transverse offset from its chord where
    the normal force balances its static load across the tether (its weight and
    the centrifugal force), so it starts at rest in its local equilibrium;
    False starts it on the straight tether (the paper's "begins from rest"),
    which sets off a transverse bead oscillation of metres.
    ``suppression``: a :class:`tether_jax.physics.suppression.Suppression` (or None):
    the books of its means (damper and anchor work) start at zero, and a feedback
    platform's offsets (``ClimbState.anchor_offset``) at zero (the anchor at rest).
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
            from ..physics import forces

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
    y0 = ClimbState(TetherDeviation(zeros, zeros), elevator, jnp.zeros(()), tides)
    return y0 if suppression is None else suppression.books(y0)


def climb_args(
    params: TetherParams, equilibrium: Equilibrium, climbers: Climber, coupling: Coupling, suppression=None
):
    """The vector field's ``args``: a :class:`ClimbArgs`, node-major (``suppression`` put on the tether)."""
    system = equilibrium.system(params)
    if suppression is not None:
        system = suppression.apply(system)
    return ClimbArgs(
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
    work = work + record.get("damper_work", 0.0) + record.get("anchor_work", 0.0)
    return record["energy"] - np.asarray(energy0)[..., None] - work


def choose_residual_time(residual_time) -> float:
    try:
        residual_time = float(residual_time)
    except (TypeError, ValueError):
        raise ValueError(
            f"residual_time = {residual_time!r} is not a number (valid range is [0, inf) s)"
        ) from None
    if not (math.isfinite(residual_time) and residual_time >= 0):
        raise ValueError(f"residual_time = {residual_time} is invalid: valid range is [0, inf) s")
    return residual_time


class ClimbSolveOptions(eqx.Module):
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
    def make(cls, params, solvers, solve: SolveOptions, save: SaveOptions) -> ClimbSolveOptions:
        """The options of ``solve`` and ``save`` (resolved for a climb), checked, with the solver built."""
        solver, rtol, atol, velocity_atol = solve.solver, solve.rtol, solve.atol, solve.velocity_atol
        dt0, fixed_dt, max_steps = solve.dt0, solve.fixed_dt, solve.max_steps
        chunk_duration, save_interval, snapshot_interval = (
            save.chunk_duration, save.save_interval, save.snapshot_interval,
        )  # fmt: skip
        if solver not in SOLVER_NAMES:
            raise ValueError(f"solver = {solver!r} is invalid: valid choices are {', '.join(SOLVER_NAMES)}")
        adaptive = solver not in ("rk4_fixed", ROSW)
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
        elif solver == ROSW:  # the Rosenbrock-W engine (climb_rosw) steps without a diffrax solver
            solver_obj, dt0_arr = None, None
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
        return step_controller(y0, n_nodes, self.rtol, self.atol, self.velocity_atol, work_atol, jumps)


def plan_climb(
    params, n_nodes: int, n_climbers: int, t_run: float, solvers, solve, save, run, cases: int = 1
) -> tuple[ClimbSolveOptions, np.ndarray]:
    """(solver options, snapshot nodes) of a climb (or a batch of ``cases``) to ``t_run``; its
    chunks and memory checked against ``run``'s limits, all before anything is compiled."""
    opts = ClimbSolveOptions.make(params, solvers, solve, save)
    snap_nodes = snapshot_nodes(n_nodes, save.node_stride)
    check_climb_size(
        t_run, opts.chunk_duration, opts.save_interval, opts.snapshot_interval, n_nodes, len(snap_nodes),
        n_climbers, run.max_chunks, run.max_memory_bytes, cases=cases,
    )  # fmt: skip
    return opts, snap_nodes


def climb_stats(
    records, n_chunks: int, start: float, opts, native: bool, compile_s=None, first_s=None, native_reason=None
) -> dict:
    """The statistics a climb (``compile_s``) and a batch of climbs (``first_s``) share, in their
    order of before (``start``: the run's perf_counter)."""
    stats = {"chunks": n_chunks, "chunks_done": len(records), "wall_time_s": time.perf_counter() - start}
    if compile_s is not None:
        stats["compile_time_s"] = compile_s
    stats["solve_time_s"] = sum(r["wall_time_s"] for r in records)
    if first_s is not None:
        stats["first_chunk_s"] = first_s
    stats.update(solver=opts.solver, rtol=opts.rtol, atol=opts.atol, native=native, native_reason=native_reason)
    return stats


FIELD_UNITS = {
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
                + np.abs(record.get("damper_work", 0.0))
                + np.abs(record.get("anchor_work", 0.0))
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


def climb_failure(record, hit_max, max_steps, solver, t_goal) -> SimulationError:
    k, ta, t_stop = record["index"], record["t_start"], record["t_end"]
    where = f"in chunk {k} ([{ta:.6g}, {t_goal:.6g}] s)"
    if hit_max:
        from ..integrate.diagnosis import max_steps_error

        return max_steps_error(record, max_steps, solver, where, t_goal)
    books = BOOK_FIELDS + FEEDBACK_FIELDS + tuple(f"final_{key}" for key in BOOK_FIELDS)
    keys = TRACK_FIELDS + FINAL_FIELDS + tuple(key for key in books if key in record)
    bad = [key for key in keys if not np.all(np.isfinite(record[key]))]
    if bad:
        return NonFiniteError(
            f"the climb's state became non-finite (NaN/inf) by t = {t_stop:.6g} s {where} ({', '.join(bad[:4])}); "
            f"the solve stopped there; no result for t > {t_stop:.6g} s exists"
        )
    return MaxStepsError(
        f"the climb's solve failed at t = {t_stop:.6g} s {where} (diffrax result not successful)"
    )


def check_climbers(params: TetherParams, equilibrium: Equilibrium, climbers: Climber) -> None:
    """Refuse climbers that would leave the tether (before anything is compiled)."""
    if equilibrium.positions.shape != (params.n_segments + 1, 3):
        raise ValueError(
            f"equilibrium has {equilibrium.positions.shape[0]} nodes but params.n_segments = {params.n_segments} "
            f"needs {params.n_segments + 1}: solve the equilibrium with these params"
        )
    from ..physics.climber import arc_positions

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
