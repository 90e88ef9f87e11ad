"""The integrated state pytree and its flat, component-major packing (MODEL.md section 3).

The state is the *displacement* from the equilibrium and the velocity of every
moving node (:class:`TetherDeviation`), wrapped in :class:`SimState`. The
vector field is the one of :mod:`tether_jax.physics.dynamics` (its displacement form,
which forms spring vectors as d_eq + (dx_j - dx_{j-1}) so the round-off of 1e8 m
coordinates never enters the 1 m motions).

The solvers see one flat vector (diffrax's per-stage tree_maps cost a kernel
per leaf) in component-major order: every (N, 3) leaf is stored transposed, as
(3, N), so that the vector field's loops run over contiguous rows (1.6x faster
per step at n = 1000 than the node-major order; docs/simulation.md). The
physics is the same forces/dynamics code, called with ``axis=0``.

Units: SI (m, m/s).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float

from ..equilibrium.chain import Equilibrium
from ..physics.dynamics import FreeArgs, TetherDeviation, displacement_accelerations, tidal_power

__all__ = [
    "FreeArgs",
    "SimState",
    "TetherDeviation",
    "check_field",
    "component_major_field",
    "initial_state",
    "state_field",
]


class SimState(eqx.Module):
    """The integrated state pytree of the free tether.

    Attributes:
        tether: the displacements and velocities.
        tidal_work: with tides only (else None): the work the tidal forces have
            done since t = 0, integrated alongside (J); the Jacobi integral
            changes by exactly this much (undamped).
    """

    tether: TetherDeviation
    tidal_work: Float[Array, ""] | None = None


def _derivative(t, y: SimState, system, reference, axis) -> SimState:
    # jitted (as climb_field): a solver's stages reuse one trace of the physics; XLA inlines it
    return _derivative_jit(jnp.asarray(t, dtype=float), y, system, reference, axis)


@eqx.filter_jit
def _derivative_jit(t, y: SimState, system, reference, axis) -> SimState:
    dev = y.tether
    acc = displacement_accelerations(system, reference, dev.displacements, dev.velocities, axis, t)
    work = None
    if y.tidal_work is not None:
        r = reference.positions + dev.displacements
        work = tidal_power(system, r, dev.velocities, t, axis)
    return SimState(TetherDeviation(dev.velocities, acc), work)


def state_field(t, y: SimState, args: FreeArgs) -> SimState:
    """d/dt of the state (diffrax signature); ``args``: a :class:`FreeArgs` (node-major reference)."""
    return _derivative(t, y, args.system, args.reference, -1)


# ---------------------------------------------------------------- initial conditions
def initial_state(
    equilibrium: Equilibrium,
    *,
    displacement=None,
    velocity=None,
    counterweight_offset=None,
) -> SimState:
    """The equilibrium at rest, plus an optional perturbation.

    Args:
        equilibrium: the reference configuration.
        displacement: optional (N, 3) displacement field (m), for example a mode shape.
        velocity: optional (N, 3) initial velocity field (m/s).
        counterweight_offset: optional displacement of the counterweight alone (m):
            a 3-vector in the rotating frame, or a scalar meaning that many
            metres east (+y, out of the meridian plane).
    """
    n_nodes = equilibrium.positions.shape[0]
    dx = np.zeros((n_nodes, 3))
    v = np.zeros((n_nodes, 3))
    if displacement is not None:
        dx = dx + check_field("displacement", displacement, n_nodes, "m")
    if velocity is not None:
        v = v + check_field("velocity", velocity, n_nodes, "m/s")
    if counterweight_offset is not None:
        off = np.asarray(counterweight_offset, dtype=float)
        if off.shape == ():
            off = np.array([0.0, float(off), 0.0])
        if off.shape != (3,) or not np.all(np.isfinite(off)):
            raise ValueError(
                f"counterweight_offset = {counterweight_offset!r} is invalid: it must be a finite "
                "scalar (m east) or a finite 3-vector (m)"
            )
        dx[-1] += off
    return SimState(TetherDeviation(jnp.asarray(dx), jnp.asarray(v)))


def check_field(name, value, n_nodes, unit):
    """``value`` as an (n_nodes, 3) finite float array, or a ValueError naming ``name``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n_nodes, 3):
        raise ValueError(
            f"{name} has shape {arr.shape}: it must be ({n_nodes}, 3) ({unit}), one row per node"
        )
    if not np.all(np.isfinite(arr)):
        i = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ValueError(f"{name} is not finite at node {i}: every entry must be a finite number ({unit})")
    return arr


# ---------------------------------------------------------------- component-major packing
def component_major(tree):
    """Every 2-D leaf transposed (its own inverse). State leaves must therefore be
    scalars, 1-D, or (N, 3) node-by-component arrays; a leaf of another 2-D
    shape would need its own rule here."""
    return jax.tree_util.tree_map(lambda x: x.T if jnp.ndim(x) == 2 else x, tree)


def pack(state):
    """(flat vector, unpack) for ``state``; unpack returns the component-major pytree."""
    return ravel_pytree(component_major(state))


def component_major_field(t, y: SimState, args: FreeArgs) -> SimState:
    """:func:`state_field` for a state whose (N, 3) leaves are stored as (3, N).

    ``args``: a :class:`FreeArgs` whose ``reference`` is component-major
    (``Reference.component_major()``, transposed once outside the solve rather
    than at every evaluation).
    """
    return _derivative(t, y, args.system, args.reference, 0)


def flat_rows(tree):
    """The flat vector of :func:`pack`'s layout, built from the rows of each (3, N) leaf.

    Same values and order as ``ravel_pytree``; concatenating 1-D rows keeps XLA
    from re-laying-out the (3, N) arrays (1.5x per step at n = 1000).
    """
    rows = []
    for leaf in jax.tree_util.tree_leaves(tree):
        rows.extend(list(leaf) if jnp.ndim(leaf) == 2 else [jnp.ravel(leaf)])
    return jnp.concatenate(rows)


def flat_field(unpack, field=component_major_field):
    """``field`` on the flat vector of :func:`pack` (diffrax signature).

    ``args``: a :class:`FreeArgs` with ``reference_cm`` (the field reads that one).
    """

    def flat(t, y_flat, args: FreeArgs):
        return flat_rows(field(t, unpack(y_flat), FreeArgs(args.system, args.reference_cm)))

    return flat
