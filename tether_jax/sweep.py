"""Sweeps: one compiled computation over many cases, sharded over devices.

``sweep(fn, cases)`` maps ``fn`` over the leading axis of the ``cases`` pytree
with ``jax.vmap`` inside one ``jit``, the batch sharded over every local
device (CPU devices forced with ``XLA_FLAGS=--xla_force_host_platform_device_count=K``,
or GPUs). The mesh uses ``AxisType.Auto``: with the default Explicit axis type
``jit(vmap(...))`` of the solvers failed here (JAX-NOTES). Failures stay values
(``throw=False`` solvers, result codes): a sweep never stops on one bad case.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from .equilibrium import solve_equilibrium
from .params import TetherParams

__all__ = ["sweep", "equilibrium_sweep", "batch_mesh"]


def batch_mesh(devices=None) -> jax.sharding.Mesh:
    """A one-axis ("batch") mesh over the given devices (default: all)."""
    devices = list(devices) if devices is not None else jax.devices()
    return jax.make_mesh(
        (len(devices),), ("batch",), axis_types=(jax.sharding.AxisType.Auto,), devices=devices
    )


def sweep(fn, cases, *, devices=None):
    """``vmap(fn)(cases)`` in one compiled computation, sharded over devices.

    The batch is padded to a multiple of the device count (with copies of the
    last case) and the padding is dropped from the result.
    """
    leaves = jax.tree_util.tree_leaves(cases)
    if not leaves:
        raise ValueError("sweep: cases has no arrays")
    size = int(np.shape(leaves[0])[0])
    mesh = batch_mesh(devices)
    n_dev = mesh.devices.size
    pad = (-size) % n_dev

    def padded(x):
        x = jnp.asarray(x)
        return jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]) if pad else x

    sharding = NamedSharding(mesh, PartitionSpec("batch"))
    cases = jax.tree_util.tree_map(lambda x: jax.device_put(padded(x), sharding), cases)
    out = eqx.filter_jit(jax.vmap(fn))(cases)
    return jax.tree_util.tree_map(lambda x: x[:size], out)


def equilibrium_sweep(params: TetherParams, latitudes_deg, *, devices=None):
    """Equilibria at many latitudes (deg); read ``feasible`` and ``status`` per case."""
    lats = jnp.asarray(latitudes_deg, dtype=jnp.float64)
    if lats.ndim != 1:
        raise ValueError(f"latitudes_deg must be one-dimensional, got shape {lats.shape}")
    from ._validate import check_range

    check_range("latitudes_deg", np.asarray(lats), -90.0, 90.0, "deg")
    return sweep(lambda lat: solve_equilibrium(params, lat, throw=False), lats, devices=devices)
