"""Block-tridiagonal linear solves in JAX, and the bordered system of the climb's Newton matrix.

The matrix has n diagonal blocks ``diag[i]`` (b x b), ``lower[i] = A[i+1, i]``
and ``upper[i] = A[i, i+1]`` (n - 1 each). Two methods:

* :func:`thomas_factor` / :func:`thomas_solve`: block Gaussian elimination
  without pivoting across blocks (``lax.scan``, O(n b^3), sequential in n);
* :func:`cr_solve`: block cyclic reduction (log2 n levels, each a batched
  b x b operation over the remaining blocks: vectorises on CPU and GPU).

Both need the diagonal blocks to stay nonsingular under elimination (true for
I - h gamma J of the tether: block diagonally dominant for small h, and the
mass-weighted stiffness keeps it so for large h; checked against the dense
solve in the tests). :func:`bordered_factor` / :func:`bordered_solve` add m
dense border rows and columns (the climbers' unknowns) by a Schur complement.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from tether_jax.integrate.blocktri import ThomasFactor, thomas_factor, thomas_solve  # noqa: F401

# The block Thomas factor and solve are the package's (tether_jax.integrate.blocktri).


def cr_solve(lower, diag, upper, rhs):
    """Block cyclic reduction: the same solve in ceil(log2 n) vectorised levels; ``rhs`` (n, b)."""
    n, b = diag.shape[0], diag.shape[1]
    size = 1
    while size < n:
        size *= 2
    pad = size - n
    eye = jnp.broadcast_to(jnp.eye(b, dtype=diag.dtype), (pad, b, b))
    # Row i: a_i x_{i-1} + d_i x_i + c_i x_{i+1} = r_i, with a_0 = c_{n-1} = 0; padded rows are identity.
    a = jnp.concatenate([jnp.zeros((1, b, b), diag.dtype), lower, jnp.zeros((pad, b, b), diag.dtype)])
    c = jnp.concatenate([upper, jnp.zeros((1 + pad, b, b), diag.dtype)])
    d = jnp.concatenate([diag, eye])
    r = jnp.concatenate([rhs, jnp.zeros((pad, b), rhs.dtype)])
    return _cr(a, d, c, r)[:n]


def _cr(a, d, c, r):
    m = d.shape[0]
    if m == 1:
        return jnp.linalg.solve(d, r[..., None])[..., 0]
    # Eliminate the odd rows' neighbours from the even... here: keep odd rows (1, 3, ...), eliminate even.
    de, ae, ce, re = d[0::2], a[0::2], c[0::2], r[0::2]
    do, ao, co, ro = d[1::2], a[1::2], c[1::2], r[1::2]
    dinv = jnp.linalg.inv(de)  # (m/2, b, b)
    # Odd row j = 2i+1 couples to even rows 2i (via ao) and 2i+2 (via co).
    alpha = ao @ dinv  # uses even row 2i
    dinv_next = jnp.concatenate([dinv[1:], jnp.zeros_like(dinv[:1])])
    ae_next = jnp.concatenate([ae[1:], jnp.zeros_like(ae[:1])])
    ce_next = jnp.concatenate([ce[1:], jnp.zeros_like(ce[:1])])
    re_next = jnp.concatenate([re[1:], jnp.zeros_like(re[:1])])
    beta = co @ dinv_next  # uses even row 2i+2
    d2 = do - alpha @ ce - beta @ ae_next
    a2 = -alpha @ ae
    c2 = -beta @ ce_next
    r2 = ro - (alpha @ re[..., None])[..., 0] - (beta @ re_next[..., None])[..., 0]
    xo = _cr(a2, d2, c2, r2)
    # Back-substitute the even rows: x_{2i} = dinv (r - a x_{2i-1} - c x_{2i+1}).
    xo_prev = jnp.concatenate([jnp.zeros_like(xo[:1]), xo[:-1]])
    xe = (dinv @ (re - (ae @ xo_prev[..., None])[..., 0] - (ce @ xo[..., None])[..., 0])[..., None])[..., 0]
    return jnp.stack([xe, xo], axis=1).reshape(m, -1)


class BorderedFactor(eqx.Module):
    """[[T, B], [C, D]] with T block-tridiagonal: T's factor, T^-1 B and the Schur complement's inverse."""

    tf: ThomasFactor
    tinv_b: jax.Array  # (n, b, m)
    c: jax.Array  # (m, n, b)
    s_inv: jax.Array  # (m, m)


def bordered_factor(lower, diag, upper, bcols, crows, dcorner) -> BorderedFactor:
    """``bcols`` (n, b, m), ``crows`` (m, n, b), ``dcorner`` (m, m)."""
    tf = thomas_factor(lower, diag, upper)
    tinv_b = thomas_solve(tf, bcols)
    s = dcorner - jnp.einsum("mnb,nbk->mk", crows, tinv_b)
    return BorderedFactor(tf, tinv_b, crows, jnp.linalg.inv(s))


def bordered_solve(f: BorderedFactor, r_t, r_z):
    """Solve [[T, B], [C, D]] [x; z] = [r_t; r_z]; ``r_t`` (n, b), ``r_z`` (m,)."""
    xr = thomas_solve(f.tf, r_t)
    z = f.s_inv @ (r_z - jnp.einsum("mnb,nb->m", f.c, xr))
    x = xr - jnp.einsum("nbm,m->nb", f.tinv_b, z)
    return x, z
