"""Why a chunk of a solve failed: when, where (which node, which stage) and the cause.

A failed chunk becomes one :class:`SimulationError` whose message names the
time, the chunk and the nodes involved; the simulators raise it (or return it
as their ``result`` with ``throw=False``).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .integrate import SOLVERS
from .state import SimState, TetherDeviation, state_field

__all__ = ["MaxStepsError", "NonFiniteError", "SimulationError", "diagnose"]


class SimulationError(RuntimeError):
    """A solve did not reach its end time; the message says when and why."""


class MaxStepsError(SimulationError):
    """The step limit was hit before the end of a chunk."""


class NonFiniteError(SimulationError):
    """The state or its derivative became NaN or inf."""


def bad_nodes(arr):
    """Indices of the nodes (rows) of an (N, 3) array with a non-finite entry."""
    return np.nonzero(~np.all(np.isfinite(arr), axis=-1))[0]


def _nodes_text(nodes, n_nodes):
    span = f"node {int(nodes[0])}" if nodes.size == 1 else f"nodes {int(nodes[0])}-{int(nodes[-1])}"
    return f"{span} of {n_nodes} (the counterweight is node {n_nodes - 1})"


def _field_np(system, reference, y: SimState):
    return np.asarray(state_field(0.0, y, (system, reference)).tether.velocities)


def _state_from_record(record) -> SimState:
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
    y = _state_from_record(record)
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
