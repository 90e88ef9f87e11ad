"""Why a chunk of a solve failed: when, where (which node, which stage) and the cause.

A failed chunk becomes one :class:`SimulationError` whose message names the
time, the chunk and the nodes involved; the simulators raise it (or return it
as their ``result`` with ``throw=False``).

Every solved chunk is also checked against physics (:class:`PhysicsBounds`):
the Jacobi integral must stay conserved (undamped, undriven) or must not rise
(damped), and every node must stay within a stated distance of its
equilibrium and outside the Earth. A chunk that breaks one is a
:class:`PhysicsError`: not an answer, however finite. The checks are plain
functions of arrays (:func:`energy_failure`, :func:`state_failure`), so every
simulator can call them on its own records; an energy check is chosen per
caller ("conserved", "dissipative", or None with a drive).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..physics.dynamics import FreeArgs
from .methods import SOLVERS
from .state import SimState, TetherDeviation, state_field

__all__ = [
    "ENERGY_CHECKS",
    "EnergyDriftError",
    "MaxStepsError",
    "NonFiniteError",
    "PhysicsBounds",
    "PhysicsError",
    "SimulationError",
    "StateBoundError",
    "diagnose",
    "energy_failure",
    "state_failure",
]


class SimulationError(RuntimeError):
    """A solve did not reach its end time; the message says when and why."""


class MaxStepsError(SimulationError):
    """The step limit was hit before the end of a chunk."""


class NonFiniteError(SimulationError):
    """The state or its derivative became NaN or inf."""


class PhysicsError(SimulationError):
    """The solution broke a physical bound; finite or not, it is not an answer.

    Attributes:
        time: the first time (s) at which the bound was found broken.
    """

    def __init__(self, message: str, time: float = float("nan")):
        super().__init__(message)
        self.time = time


class EnergyDriftError(PhysicsError):
    """The Jacobi integral drifted (undamped) or rose (damped) beyond the stated bound."""


class StateBoundError(PhysicsError):
    """A node ran away from its equilibrium beyond the stated bound, or went inside the Earth."""


#: The energy checks a caller may choose (None: no energy check, e.g. with a drive).
ENERGY_CHECKS = ("conserved", "dissipative")


def _where(record) -> str:
    return f"in chunk {record['index']} ([{record['t_start']:.6g}, {record['t_end']:.6g}] s)"


def energy_failure(ts, energy, e0, check, tolerance, floor, where="", scale=None) -> EnergyDriftError | None:
    """The error for the first save time whose energy breaks the bound, or None.

    Args:
        ts: (T,) save times (s); energy: (T,) H(t) - H_eq there (J); e0: H(0) - H_eq (J).
        check: "conserved" bounds |H - H(0)|; "dissipative" bounds H - H(0) (a
            damped system only loses energy); None checks nothing.
        tolerance: the bound as a fraction of |e0|, the perturbation energy.
        floor: added to the bound (J): a start at rest has e0 = 0.
        scale: the energy the tolerance is a fraction of (J); default |e0|.
    """
    if check is None:
        return None
    energy = np.asarray(energy, float)
    change = energy - e0
    excess = np.abs(change) if check == "conserved" else change
    scale = abs(e0) if scale is None else scale
    bound = tolerance * scale + floor
    bad = ~(excess <= bound)  # NaN counts as bad
    if not np.any(bad):
        return None
    i = int(np.argmax(bad))
    verb = "drifted by" if check == "conserved" else "rose by"
    why = "undamped, it must be conserved" if check == "conserved" else "damping can only remove energy"
    return EnergyDriftError(
        f"the Jacobi integral {verb} {change[i]:.3g} J by t = {float(ts[i]):.6g} s {where} ({why}): beyond "
        f"energy_tolerance = {tolerance:.3g} of the energy scale {scale:.3g} J (the perturbation energy, or the tides' work) plus {floor:.3g} J; "
        "the solution is not an answer: the step is unstable or inaccurate (lower fixed_dt, or rtol and "
        "atol), or change energy_tolerance",
        float(ts[i]),
    )


def state_failure(ts, displacements, reference, max_displacement, min_radius, where="", nodes=None):
    """The error for the first save time at which a node breaks the state bounds, or None.

    Args:
        ts: (T,) times (s); displacements: (T, K, 3) displacements of K nodes (m);
        reference: (K, 3) their equilibrium positions (m).
        max_displacement: the largest allowed |displacement| (m).
        min_radius: a node closer to the Earth's centre is inside the Earth (m).
        nodes: (K,) the nodes' indices, for the message (default 0..K-1).
    """
    dx = np.asarray(displacements, float)
    ref = np.asarray(reference, float)
    dist = np.linalg.norm(dx, axis=-1)
    radius = np.linalg.norm(ref[None] + dx, axis=-1)
    away = ~(dist <= max_displacement)
    inside = radius < min_radius
    bad = away | inside
    if not np.any(bad):
        return None
    i, j = (int(a[0]) for a in np.nonzero(bad))
    node = int(nodes[j]) if nodes is not None else j
    t = float(np.asarray(ts)[i])
    if away[i, j]:
        return StateBoundError(
            f"node {node} moved {dist[i, j]:.3g} m from its equilibrium by t = {t:.6g} s {where}, beyond "
            f"max_displacement = {max_displacement:.3g} m: the solution ran away (an unstable step, or a "
            "perturbation beyond the model); raise max_displacement only if that motion is meant",
            t,
        )
    return StateBoundError(
        f"node {node} is inside the Earth at t = {t:.6g} s {where} (|r| = {radius[i, j] / 1e3:.6g} km < "
        f"{min_radius / 1e3:.6g} km): the tether hit the ground, which the model does not describe",
        t,
    )


@dataclasses.dataclass(frozen=True)
class PhysicsBounds:
    """The physical bounds every chunk of a free-tether run must keep.

    Attributes:
        e0: H(0) - H_eq, the perturbation energy at the start (J).
        energy_check: "conserved", "dissipative" or None (see :func:`energy_failure`).
        energy_tolerance: allowed energy change, as a fraction of |e0|.
        energy_floor: added to the energy bound (J).
        max_displacement: largest |displacement| of any node from its equilibrium (m).
        min_radius: the Earth's radius (m): no node may be closer to its centre.
        saved_reference: (K, 3) equilibrium positions of the saved nodes (m).
        saved_nodes: (K,) their indices.
        reference: (N, 3) equilibrium positions of all nodes (m).
    """

    e0: float
    energy_check: str | None
    energy_tolerance: float
    energy_floor: float
    max_displacement: float
    min_radius: float
    saved_reference: np.ndarray
    saved_nodes: np.ndarray
    reference: np.ndarray

    def check_initial(self, displacements) -> None:
        """Raise ValueError when the initial state already breaks the state bounds."""
        dx = np.asarray(displacements, float)
        dist = np.linalg.norm(dx, axis=-1)
        radius = np.linalg.norm(self.reference + dx, axis=-1)
        if not np.all(dist <= self.max_displacement):
            j = int(np.argmax(~(dist <= self.max_displacement)))
            raise ValueError(
                f"the initial displacement of node {j} is {dist[j]:.3g} m, beyond max_displacement = "
                f"{self.max_displacement:.3g} m: start closer to the equilibrium, or raise max_displacement "
                "if that motion is meant"
            )
        if np.any(radius < self.min_radius):
            j = int(np.argmax(radius < self.min_radius))
            raise ValueError(
                f"the initial state puts node {j} inside the Earth (|r| = {radius[j] / 1e3:.6g} km < "
                f"{self.min_radius / 1e3:.6g} km)"
            )

    def __call__(self, record) -> PhysicsError | None:
        """The chunk's physics check (for :func:`tether_jax.integrate.chunks.run_chunks`)."""
        where = _where(record)
        energy, scale = record["energy"], None
        if "tidal_work" in record:
            # The tides do work: H(t) - W_tide(t) is what is conserved (undamped), and the
            # tolerance is relative to the larger of the start's energy and that work.
            work = np.asarray(record["tidal_work"], float)
            energy = np.asarray(energy, float) - work
            scale = max(abs(self.e0), float(np.max(np.abs(work))))
        failure = energy_failure(
            record["ts"],
            energy,
            self.e0,
            self.energy_check,
            self.energy_tolerance,
            self.energy_floor,
            where,
            scale=scale,
        )
        state = state_failure(
            record["ts"],
            record["displacements"],
            self.saved_reference,
            self.max_displacement,
            self.min_radius,
            where,
            self.saved_nodes,
        )
        if state is None:
            state = state_failure(
                [record["t_end"]],
                np.asarray(record["final_displacements"])[None],
                self.reference,
                self.max_displacement,
                self.min_radius,
                where,
            )
        # Both broken: the earlier one is the cause.
        if failure is None or (state is not None and state.time < failure.time):
            failure = state
        return failure


def bad_nodes(arr):
    """Indices of the nodes (rows) of an (N, 3) array with a non-finite entry."""
    return np.nonzero(~np.all(np.isfinite(arr), axis=-1))[0]


def _nodes_text(nodes, n_nodes):
    span = f"node {int(nodes[0])}" if nodes.size == 1 else f"nodes {int(nodes[0])}-{int(nodes[-1])}"
    return f"{span} of {n_nodes} (the counterweight is node {n_nodes - 1})"


def _field_np(system, reference, y: SimState):
    return np.asarray(state_field(0.0, y, FreeArgs(system, reference)).tether.velocities)


def state_from_record(record) -> SimState:
    work = record.get("final_tidal_work")
    return SimState(
        TetherDeviation(jnp.asarray(record["final_displacements"]), jnp.asarray(record["final_velocities"])),
        None if work is None else jnp.asarray(work),
    )


def _locate_in_step(system, reference, y: SimState, dt, solver):
    """The first RK stage of one step from finite ``y`` whose acceleration is non-finite, and where."""
    tab = SOLVERS[solver].tableau
    x0 = np.asarray(y.tether.displacements)
    v0 = np.asarray(y.tether.velocities)
    ks = []
    for stage, a_row in enumerate([np.zeros(0)] + [np.asarray(a) for a in tab.a_lower]):
        x = x0 + dt * sum((a * kv for a, (kv, _) in zip(a_row, ks, strict=True)), np.zeros_like(x0))
        v = v0 + dt * sum((a * ka for a, (_, ka) in zip(a_row, ks, strict=True)), np.zeros_like(v0))
        for name, arr in (("displacement", x), ("velocity", v)):
            nodes = bad_nodes(arr)
            if nodes.size:
                return f"the {name} of stage {stage + 1}", nodes
        acc = _field_np(system, reference, SimState(TetherDeviation(jnp.asarray(x), jnp.asarray(v))))
        nodes = bad_nodes(acc)
        if nodes.size:
            return f"the acceleration (gravity, springs) of stage {stage + 1}", nodes
        ks.append((v, acc))
    return None, np.zeros(0, int)


def diagnose(record, hit_max, system, reference, solver, max_steps, t_goal, fixed_dt, rerun):
    """A SimulationError that says when, where and why the chunk of ``record`` failed.

    ``rerun(t)`` re-solves the chunk from its start to ``t`` and returns the state there.
    """
    k, ta, t_stop = record["index"], record["t_start"], record["t_end"]
    where_chunk = f"in chunk {k} ([{ta:.6g}, {t_goal:.6g}] s)"
    tail = f"the solve stopped there; no result for t > {t_stop:.6g} s exists"
    n_nodes = record["final_displacements"].shape[0]
    final_bad = np.union1d(bad_nodes(record["final_displacements"]), bad_nodes(record["final_velocities"]))
    if final_bad.size:
        # Constant step: the solve stopped at the first non-finite state. Re-run
        # to the step before and replay that step stage by stage to find where
        # it began (a NaN spreads one node per stage).
        t_prev = t_stop - fixed_dt if solver == "rk4_fixed" else None
        if t_prev is not None and t_prev >= ta:
            y_prev = rerun(t_prev) if t_prev > ta else record["initial_state"]
            what, nodes = _locate_in_step(system, reference, y_prev, fixed_dt, solver)
            if nodes.size:
                return NonFiniteError(
                    f"{what} became non-finite (NaN/inf) in the step from t = {t_prev:.6g} s to "
                    f"t = {t_stop:.6g} s {where_chunk}, at {_nodes_text(nodes, n_nodes)}; {tail}"
                )
        return NonFiniteError(
            f"the state became non-finite (NaN/inf) by t = {t_stop:.6g} s {where_chunk}, at "
            f"{_nodes_text(final_bad, n_nodes)}; {tail}"
        )
    y = state_from_record(record)
    nodes = bad_nodes(_field_np(system, reference, y))
    if nodes.size:
        return NonFiniteError(
            f"the acceleration (gravity, springs) is non-finite (NaN/inf) at t = {t_stop:.6g} s "
            f"{where_chunk}, at {_nodes_text(nodes, n_nodes)}: every step from there was rejected until "
            f"max_steps = {max_steps} ran out; {tail}"
        )
    if hit_max:
        return max_steps_error(record, max_steps, solver, where_chunk, t_goal)
    for name in ("displacements", "velocities", "energy"):
        arr = record[name]
        if not np.all(np.isfinite(arr)):
            row = int(np.argmax(~np.isfinite(arr.reshape(arr.shape[0], -1)).any(axis=1)))
            return NonFiniteError(
                f"the saved {name} are non-finite from t = {record['ts'][row]:.6g} s {where_chunk}"
            )
    return SimulationError(
        f"the solve failed at t = {t_stop:.6g} s {where_chunk} (diffrax result not successful)"
    )


def max_steps_error(record, max_steps, solver, where_chunk, t_goal) -> MaxStepsError:
    """The error of a chunk that ran out of steps at ``record["t_end"]``."""
    ta, t_stop, steps = record["t_start"], record["t_end"], record["steps"]
    mean_dt = (t_stop - ta) / max(steps, 1)
    return MaxStepsError(
        f"max_steps = {max_steps} reached at t = {t_stop:.6g} s {where_chunk} with solver {solver!r} "
        f"(mean step {mean_dt:.3g} s, {record['rejected_steps']} rejected): the solve stopped before "
        f"t = {t_goal:.6g} s; raise max_steps or loosen rtol/atol"
    )
