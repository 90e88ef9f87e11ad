"""Batches: one compiled computation over many cases, sharded over devices and hosts (the sweeps' engine).

:func:`run_batched` maps a function over the leading (batch) axis of a pytree
of cases with ``jax.vmap``, inside one ``jit``, with the batch split over
every device by ``jax.shard_map`` on a one-axis mesh: each device runs the
vmapped function on its own cases, with no communication between devices
during the computation (the host callbacks of the modal analysis and the
native climb kernel run per device, on that device's cases). With
``jax.distributed`` (one process per host, see ``docs/sweep.md``) the mesh
spans every device of every process; each process puts its own shards on its
devices, and the results are gathered to every process.

The batch is padded to a multiple of the device count (with copies of the
last case) and the padding is dropped from the result. Failures stay values
(``throw=False`` solvers, result codes): a sweep never stops on one bad case.

Notes measured here (JAX-NOTES): the mesh uses ``AxisType.Auto`` (the default
Explicit axis type made ``jit(vmap(diffeqsolve))`` fail); ``shard_map`` around
diffrax needs ``check_vma=False``. ``shard_map`` rather than sharding
propagation: the climb's native kernel and the modal eigen-solve are custom
calls that XLA's partitioner cannot split, so they would be replicated.
"""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

__all__ = ["batch_mesh", "map_sharded", "run_batched", "to_host"]

AXIS = "batch"


def batch_mesh(devices=None) -> jax.sharding.Mesh:
    """A one-axis ("batch") mesh over the given devices (default: every device of every process)."""
    devices = list(devices) if devices is not None else jax.devices()
    return jax.make_mesh((len(devices),), (AXIS,), axis_types=(jax.sharding.AxisType.Auto,), devices=devices)


def _global(x, sharding):
    """A global array from a host array that every process holds whole (each puts its own shards)."""
    x = np.asarray(x)
    return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])


def to_host(tree):
    """NumPy copies of a pytree of (possibly multi-process) arrays, whole on every process."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        arrays, static = eqx.partition(tree, eqx.is_array)
        gathered = multihost_utils.process_allgather(arrays, tiled=True)
        return eqx.combine(jax.tree_util.tree_map(np.asarray, gathered), static)
    return jax.tree_util.tree_map(lambda x: np.asarray(x) if eqx.is_array(x) else x, tree)


@eqx.filter_jit
def _mapped_auto(fn, mesh, batched, shared, axis_name=None):
    del mesh  # the inputs carry their shardings; XLA's partitioner splits the vmapped batch
    b_arrays, b_static = eqx.partition(batched, eqx.is_array)
    s_full = shared
    return jax.vmap(lambda one: fn(eqx.combine(one, b_static), s_full), axis_name=axis_name)(b_arrays)


@eqx.filter_jit
def _mapped(fn, mesh, batched, shared, axis_name=None):
    b_arrays, b_static = eqx.partition(batched, eqx.is_array)
    s_arrays, s_static = eqx.partition(shared, eqx.is_array)

    def local(b, s):
        s_full = eqx.combine(s, s_static)
        return jax.vmap(lambda one: fn(eqx.combine(one, b_static), s_full), axis_name=axis_name)(b)

    spec = PartitionSpec(AXIS)
    return jax.shard_map(local, mesh=mesh, in_specs=(spec, PartitionSpec()), out_specs=spec, check_vma=False)(
        b_arrays, s_arrays
    )


def batch_size(batched) -> int:
    leaves = [x for x in jax.tree_util.tree_leaves(batched) if eqx.is_array(x)]
    if not leaves:
        raise ValueError("sweep: the cases hold no arrays")
    sizes = {int(np.shape(x)[0]) for x in leaves}
    if len(sizes) != 1:
        raise ValueError(f"sweep: the cases' arrays have different leading sizes {sorted(sizes)}")
    return sizes.pop()


def run_batched(
    fn, batched, shared=None, *, devices=None, host: bool = True, partition: str = "shard_map", axis_name=None
):
    """``vmap(lambda case: fn(case, shared))(batched)`` in one compiled computation, sharded over devices.

    Args:
        fn: ``fn(case, shared) -> pytree``; a module-level function (or a
            hashable callable): equal functions reuse one compilation.
        batched: a pytree whose array leaves all have the batch as their
            leading axis (host or device arrays); other leaves are static.
        shared: a pytree given whole to every case (replicated on every device).
        devices: the mesh's devices (default: every device of every process).
        host: return NumPy arrays, gathered to every process (default); False
            returns the sharded global arrays, padding included.
        partition: "shard_map" (default): each device runs the vmapped
            function on its own cases (``jax.shard_map``), which custom calls
            and host callbacks need; "auto": ``jit`` of the vmapped function
            on the sharded batch, split by XLA's partitioner (pure JAX only:
            a custom call would be replicated). The equilibria use "auto":
            optimistix's root find inside ``shard_map`` trips equinox's
            closure-conversion check on sharding metadata (diffrax issue 765,
            equinox PR 1261, open), which plain ``jit`` does not.
        axis_name: the name of the ``vmap`` axis (for collectives in ``fn`` across the cases
            of one device, as :func:`tether_jax.simulation.climb_rosw.advance`'s); default none.

    Returns:
        The vmapped output (leading axis = the batch, padding dropped when ``host``).
    """
    size = batch_size(batched)
    mesh = batch_mesh(devices)
    pad = (-size) % mesh.devices.size

    def padded(x):
        x = np.asarray(x)
        return np.concatenate([x, np.repeat(x[-1:], pad, axis=0)]) if pad else x

    batch_sharding = NamedSharding(mesh, PartitionSpec(AXIS))
    whole = NamedSharding(mesh, PartitionSpec())
    b_arrays, b_static = eqx.partition(batched, eqx.is_array)
    s_arrays, s_static = eqx.partition(shared, eqx.is_array)
    b_arrays = jax.tree_util.tree_map(lambda x: _global(padded(x), batch_sharding), b_arrays)
    s_arrays = jax.tree_util.tree_map(lambda x: _global(x, whole), s_arrays)
    if partition not in ("shard_map", "auto"):
        raise ValueError(f"partition = {partition!r} is invalid: valid values are 'shard_map', 'auto'")
    mapped = _mapped if partition == "shard_map" else _mapped_auto
    out = mapped(fn, mesh, eqx.combine(b_arrays, b_static), eqx.combine(s_arrays, s_static), axis_name)
    if not host:
        return out
    return jax.tree_util.tree_map(lambda x: x[:size] if isinstance(x, np.ndarray) else x, to_host(out))


def _call(fn, case, shared):
    del shared
    return fn(case)


def map_sharded(fn, cases, *, devices=None):
    """``vmap(fn)(cases)`` in one compiled computation, sharded over devices; NumPy results.

    The batch is padded to a multiple of the device count (with copies of the
    last case) and the padding is dropped from the result.
    """
    import functools

    return run_batched(functools.partial(_call, fn), cases, None, devices=devices)
