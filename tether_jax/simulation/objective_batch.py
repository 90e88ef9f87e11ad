"""A batch of climbs on the Rosenbrock-W engine: ``jax.vmap`` of the traced ros2w
:func:`tether_jax.simulation.objective.climb_outputs` over the cases, on one shared step plan
(issue 20, "a batch of climbs"; docs/climb.md, the Rosenbrock-W section).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ..integrate.options import ROSW
from ..physics.climber import Climber
from ..physics.params import TetherParams
from .objective import ClimbOutputs, ClimbProblem, check_climber, rosw_outputs
from .rosw_traced import nominal_plan, plan_conflict

__all__ = ["climb_outputs_batch"]

_BATCH_AXIS = "climb_cases"


def climb_outputs_batch(params, climbers, problem: ClimbProblem) -> ClimbOutputs:
    """The outputs of a batch of climbs on the Rosenbrock-W engine: ``jax.vmap`` of
    :func:`climb_outputs` over the cases, compiled once, on one shared step plan.

    Args:
        params: one :class:`TetherParams` for every case, or a sequence of them (one per case,
            the same static fields: ``n_segments``, ...; their float leaves may differ, e.g. the
            counterweight's mass or the taper).
        climbers: a sequence of B :class:`Climber` (the same profile type; speeds, masses,
            ramps may differ).
        problem: a ``ClimbProblem(solver="ros2w")``. Its plan (``problem.plan``) serves every
            case: its step grid moves with each case's events (node crossings, ramp ends,
            arrival), as it does for the neighbouring designs of a derivative. Without one it is
            planned at the middle case (index B // 2).

    Returns:
        :class:`ClimbOutputs` whose every field has a leading axis of B. A case against its own
        plan (``climb_outputs`` at ``problem.planned`` of its inputs) differs by the moved grid
        against its own: about 1e-4 relative on the residual amplitudes for cruise speeds within
        +-20 % at 50 s steps (tests/test_rosw_batch.py).

    Raises:
        ValueError (one line, before anything is compiled) where a case cannot share the plan:
        it crosses other nodes (another distance, start or tether) or its events come in
        another order; or where the inputs are not a batch this function takes.

    With concrete inputs each case is planned (NumPy, about the cost of its equilibrium) to
    check it; traced inputs (under an outer ``jit``) need ``problem.plan`` and are not checked.
    """
    from .._base.validate import is_concrete

    if problem.solver != ROSW:
        raise ValueError(
            f"climb_outputs_batch: ClimbProblem.solver = {problem.solver!r} is invalid: it batches the "
            "'ros2w' engine (one step plan for every case)"
        )
    climbers = [climbers] if isinstance(climbers, Climber) else list(climbers)
    if not climbers:
        raise ValueError("climb_outputs_batch: climbers is empty: give at least one Climber")
    b = len(climbers)
    shared = isinstance(params, TetherParams)
    cases = [params] * b if shared else list(params)
    if len(cases) != b:
        raise ValueError(f"climb_outputs_batch: {len(cases)} params for {b} climbers: give one or {b}")
    for i, (p, c) in enumerate(zip(cases, climbers, strict=True)):
        if not isinstance(p, TetherParams):
            raise ValueError(f"climb_outputs_batch: params[{i}] is a {type(p).__name__}, not a TetherParams")
        check_climber(c)
    try:
        stacked_c = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *climbers)
        stacked_p = params if shared else jax.tree_util.tree_map(lambda *x: jnp.stack(x), *cases)
    except ValueError as err:
        raise ValueError(
            "climb_outputs_batch: the cases differ in structure (profile type or static fields such as "
            f"n_segments): {str(err).splitlines()[0]}"
        ) from None
    leaves = jax.tree_util.tree_leaves((stacked_p, stacked_c, problem.latitude_deg))
    if all(is_concrete(x) for x in leaves if isinstance(x, jax.Array)):
        where = "the plan given"
        if problem.plan is None:
            mid = b // 2
            problem, where = problem.planned(cases[mid], climbers[mid]), f"the plan of case {mid}"
        for i in range(b):
            why = plan_conflict(problem.plan, nominal_plan(cases[i], climbers[i], problem))
            if why is not None:
                raise ValueError(f"climb_outputs_batch: case {i} cannot share {where}: {why}")
    elif problem.plan is None:
        raise ValueError(
            "climb_outputs_batch traced needs its step plan: pass problem.planned(params, climber) of a "
            "representative case (computed at concrete inputs, outside jit)"
        )
    return _batch_outputs(stacked_p, stacked_c, problem, shared)


@eqx.filter_jit
def _batch_outputs(params, climbers, problem: ClimbProblem, shared: bool) -> ClimbOutputs:
    def one(p, c):
        return rosw_outputs(p, c, problem, batch_axis=_BATCH_AXIS)

    return jax.vmap(one, in_axes=(None if shared else 0, 0), axis_name=_BATCH_AXIS)(params, climbers)
