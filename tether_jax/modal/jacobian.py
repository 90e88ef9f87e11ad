"""The Jacobian of the vector field at rest (MODEL.md section 5): dense, and in 3 x 3 blocks.

The linearisation is the exact Jacobian of :func:`tether_jax.physics.dynamics.vector_field`
at the equilibrium with zero velocity, ``J = [[0, I], [K_p, K_v]]`` with
block-tridiagonal ``K_p`` and ``K_v`` (see :mod:`tether_jax.modal.analysis`).
:func:`jacobian_dense` is plain ``jax.jacfwd`` (the reference);
:func:`jacobian_blocks` is 18 compressed JVPs with the node colouring
``colour = 3 * (node % 3) + component``, decompressed exactly into the three
block diagonals (:class:`BlockJacobian`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
from jaxtyping import Array, Float

from ..physics.dynamics import TetherState, TetherSystem, vector_field

__all__ = ["BlockJacobian", "flat_vector_field", "jacobian_blocks", "jacobian_dense"]


def flat_vector_field(x: Float[Array, " 6N"], system: TetherSystem) -> Float[Array, " 6N"]:
    """:func:`vector_field` on the flat state ``(positions.ravel(), velocities.ravel())``."""
    n = system.n_nodes
    state = TetherState(x[: 3 * n].reshape(n, 3), x[3 * n :].reshape(n, 3))
    out = vector_field(0.0, state, system)
    return jnp.concatenate([out.positions.ravel(), out.velocities.ravel()])


def equilibrium_state(positions: Float[Array, "N 3"]) -> Float[Array, " 6N"]:
    """Flat state at rest at the given positions."""
    return jnp.concatenate([positions.ravel(), jnp.zeros(positions.size, positions.dtype)])


@jax.jit
def jacobian_dense(system: TetherSystem, positions: Float[Array, "N 3"]) -> Float[Array, "6N 6N"]:
    """Reference Jacobian of the flat vector field by ``jax.jacfwd`` (dense)."""
    return jax.jacfwd(flat_vector_field)(equilibrium_state(positions), system)


class BlockJacobian(eqx.Module):
    """The Jacobian ``[[0, I], [K_p, K_v]]`` as the block diagonals of K_p and K_v.

    ``*_diag[i] = d acc_i / d x_i`` (N, 3, 3); ``*_lower[i] = d acc_{i+1} / d x_i``
    and ``*_upper[i] = d acc_i / d x_{i+1}`` (N - 1, 3, 3). Units 1/s^2 (p), 1/s (v).
    """

    kp_diag: Float[Array, "N 3 3"]
    kp_lower: Float[Array, "N-1 3 3"]
    kp_upper: Float[Array, "N-1 3 3"]
    kv_diag: Float[Array, "N 3 3"]
    kv_lower: Float[Array, "N-1 3 3"]
    kv_upper: Float[Array, "N-1 3 3"]

    @property
    def n_nodes(self) -> int:
        return self.kp_diag.shape[0]

    def to_scipy(self) -> scipy.sparse.csr_matrix:
        """The 6N x 6N Jacobian as a SciPy CSR matrix (float64)."""
        n = self.n_nodes
        rows, cols, vals = [], [], []
        b, a = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")  # block row b, column a
        for col_off, diag, lower, upper in (
            (0, self.kp_diag, self.kp_lower, self.kp_upper),
            (3 * n, self.kv_diag, self.kv_lower, self.kv_upper),
        ):
            for blocks, ri, ci in (
                (diag, np.arange(n), np.arange(n)),
                (lower, np.arange(1, n), np.arange(n - 1)),
                (upper, np.arange(n - 1), np.arange(1, n)),
            ):
                blocks = np.asarray(blocks)
                rows.append((3 * n + 3 * ri[:, None, None] + b[None]).ravel())
                cols.append((col_off + 3 * ci[:, None, None] + a[None]).ravel())
                vals.append(blocks.ravel())
        rows.append(np.arange(3 * n))
        cols.append(3 * n + np.arange(3 * n))
        vals.append(np.ones(3 * n))
        mat = scipy.sparse.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(6 * n, 6 * n)
        )
        return mat.tocsr()

    def to_dense(self) -> np.ndarray:
        return self.to_scipy().toarray()


def _colour_seeds(n: int, dtype) -> Float[Array, "9 N 3"]:
    """Seed c marks component c % 3 of every node with node % 3 == c // 3."""
    node = np.arange(n)
    seeds = np.zeros((9, n, 3))
    for c in range(9):
        seeds[c, node[node % 3 == c // 3], c % 3] = 1.0
    return jnp.asarray(seeds, dtype)


def _decompress(out: Float[Array, "9 N 3"]):
    """Recover the three block diagonals from the 9 compressed products.

    ``out[c, i, b] = sum_j J[(i, b), (j, c % 3)]`` over the j in {i-1, i, i+1}
    with ``j % 3 == c // 3``: exactly one such j, so each entry is one term.
    """
    n = out.shape[1]
    i = jnp.arange(n)
    comp = jnp.arange(3)

    def blocks(j_of_i, rows):
        colour = 3 * (j_of_i[:, None] % 3) + comp[None, :]  # (rows, 3): colour of column (j, a)
        # block[r, b, a] = out[colour[r, a], rows[r], b]
        return out[colour[:, None, :], rows[:, None, None], comp[None, :, None]]

    diag = blocks(i, i)
    lower = blocks(i[:-1], i[1:])  # d acc_{i+1} / d x_i
    upper = blocks(i[1:], i[:-1])  # d acc_i / d x_{i+1}
    return diag, lower, upper


@jax.jit
def jacobian_blocks(system: TetherSystem, positions: Float[Array, "N 3"]) -> BlockJacobian:
    """The Jacobian at rest at ``positions`` from 18 compressed JVPs (exact)."""
    n = positions.shape[0]
    x0 = equilibrium_state(positions)
    seeds = _colour_seeds(n, positions.dtype).reshape(9, 3 * n)
    zeros = jnp.zeros_like(seeds)
    tangents = jnp.concatenate(
        [jnp.concatenate([seeds, zeros], axis=1), jnp.concatenate([zeros, seeds], axis=1)], axis=0
    )
    f = lambda x: flat_vector_field(x, system)
    products = jax.vmap(lambda t: jax.jvp(f, (x0,), (t,))[1])(tangents)  # (18, 6N)
    acc = products[:, 3 * n :].reshape(18, n, 3)
    kp = _decompress(acc[:9])
    kv = _decompress(acc[9:])
    return BlockJacobian(*kp, *kv)
