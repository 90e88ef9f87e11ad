"""Block-tridiagonal linear solves (generic linear algebra, no physics).

The matrix has n diagonal blocks ``diag[i]`` (b x b), ``lower[i] = A[i+1, i]``
and ``upper[i] = A[i, i+1]`` (n - 1 each). :func:`thomas_factor` /
:func:`thomas_solve`: block Gaussian elimination without pivoting across
blocks (``lax.scan``, O(n b^3) to factor, O(n b^2) per solve, sequential in n).
It needs the diagonal blocks to stay nonsingular under elimination: true for
the tether's W = I - g A (block diagonally dominant for small g, and the
mass-weighted stiffness keeps it so for large g; tests/test_rosw.py checks it
against a dense solve).
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["ThomasFactor", "thomas_factor", "thomas_solve", "tri_matvec"]


class ThomasFactor(eqx.Module):
    """inv(D'_i) and G_i = inv(D'_i) U_i of the block LU, with the lower blocks."""

    dinv: jax.Array  # (n, b, b)
    g: jax.Array  # (n-1, b, b)
    lower: jax.Array  # (n-1, b, b)


def thomas_factor(lower, diag, upper) -> ThomasFactor:
    """The block LU of the block-tridiagonal (lower (n-1, b, b), diag (n, b, b), upper (n-1, b, b))."""

    def step(g_prev, xs):
        l_prev, d, u = xs
        dinv = jnp.linalg.inv(d - l_prev @ g_prev)
        return dinv @ u, (dinv, dinv @ u)

    dinv0 = jnp.linalg.inv(diag[0])
    g0 = dinv0 @ upper[0]
    # Rows 1 .. n-2 have an upper block; row n-1 does not (padded with zeros).
    u_pad = jnp.concatenate([upper[1:], jnp.zeros_like(upper[:1])], axis=0)
    _, (dinvs, gs) = lax.scan(step, g0, (lower, diag[1:], u_pad))
    dinv = jnp.concatenate([dinv0[None], dinvs], axis=0)
    g = jnp.concatenate([g0[None], gs[:-1]], axis=0)
    return ThomasFactor(dinv, g, lower)


@jax.custom_jvp
def thomas_solve(f: ThomasFactor, rhs):
    """Solve with the factor; ``rhs`` (n, b) or (n, b, k).

    Its forward-mode derivative with a constant factor (the W-methods': W is
    ``lax.stop_gradient``) is the same solve of the right side's tangent: JAX's
    own jvp of the elimination's ``lax.scan`` costs 12.7x the solve (n = 250, 3 x 3
    blocks, measured), this one 1x. With a moving factor the jvp of the
    elimination runs, as before. Reverse mode transposes the tangent's solve.
    """
    return _solve(f, rhs)


@functools.partial(thomas_solve.defjvp, symbolic_zeros=True)
def _thomas_solve_jvp(primals, tangents):
    f, rhs = primals
    df, drhs = tangents
    zero = jax.custom_derivatives.SymbolicZero
    leaves = jax.tree_util.tree_leaves(df, is_leaf=lambda t: isinstance(t, zero))
    if any(not isinstance(t, zero) for t in leaves):  # the factor moves: differentiate the elimination
        inst = jax.tree_util.tree_map(
            lambda t, p: jnp.zeros_like(p) if isinstance(t, zero) else t, df, f, is_leaf=lambda t: isinstance(t, zero)
        )
        return jax.jvp(_solve, (f, rhs), (inst, jnp.zeros_like(rhs) if isinstance(drhs, zero) else drhs))
    x = _solve(f, rhs)
    if isinstance(drhs, zero):
        return x, jnp.zeros_like(x)
    return x, _solve(f, drhs)


def _solve(f: ThomasFactor, rhs):
    vec = rhs.ndim == 2
    r = rhs[..., None] if vec else rhs

    def fwd(y_prev, xs):
        dinv, l_prev, ri = xs
        y = dinv @ (ri - l_prev @ y_prev)
        return y, y

    y0 = f.dinv[0] @ r[0]
    _, ys = lax.scan(fwd, y0, (f.dinv[1:], f.lower, r[1:]))
    y = jnp.concatenate([y0[None], ys], axis=0)

    def bwd(x_next, xs):
        gi, yi = xs
        x = yi - gi @ x_next
        return x, x

    _, xs = lax.scan(bwd, y[-1], (f.g, y[:-1]), reverse=True)
    x = jnp.concatenate([xs, y[-1:]], axis=0)
    return x[..., 0] if vec else x


def tri_matvec(blocks, x):
    """A @ x for the block-tridiagonal ``blocks = (lower, diag, upper)`` and ``x`` (n, b)."""
    lo, di, up = blocks
    y = jnp.einsum("nab,nb->na", di, x)
    y = y.at[1:].add(jnp.einsum("nab,nb->na", lo, x[:-1]))
    return y.at[:-1].add(jnp.einsum("nab,nb->na", up, x[1:]))
