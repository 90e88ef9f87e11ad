"""The climb's structured W = I - g A for the Rosenbrock-W engine (:mod:`tether_jax.simulation.climb_rosw`).

No physics is written here: A approximates the Jacobian of the one climb vector
field (:func:`tether_jax.physics.climber.climb_field`) from JAX derivatives of
the physics functions, and a W-method keeps its order with any A
(:mod:`tether_jax.integrate.rosenbrock`). The state is split into the tether,
node by node (dx_i, v_i): an (N, 6) array, and the border z (the climbers'
positions, velocities and PI integrals, then their drives' work and the energy books, which feed nothing
back, and a feedback platform's offsets (e, n): W's rows for them are the identity).

* The free tether: its 3 x 3 block-tridiagonal Kx = d a / d x and Kv = d a / d v
  from 18 compressed JVPs (colours node % 3), frozen per chunk. The reduced solve
  of (I - g A) on (x, v) is (I - g Kv - g^2 Kx) dv = rv + g Kx rx, dx = rx + g dv:
  T = I - g Kv - g^2 Kx is factored once per chunk (block Thomas, 3 x 3).
* Each climber's coupling, per step: ``jax.jacfwd`` of its coupling terms as a
  function of its 7 unknowns and the border nodes k - 2 .. k + 1 about its
  contact spring k (x, v): the contact spring's two nodes, and their outer
  neighbours, whose springs enter the two nodes' free forces, which a parked
  climber's friction hold reads (31 directions through O(1) work, on a window of
  4 nodes). Its rows are the two contact nodes' and the climber's: a border of 12
  node unknowns and the climber's 7, a 19 K x 19 K Schur complement for K
  climbers (block-diagonal but for T^-1, through which the climbers couple).

With these, A is the field's Jacobian on the tether's and the climbers' unknowns
(tested against ``jax.jacfwd`` of the whole field: one climber climbing and
parked, two at once) but for
what is dropped (the W-method tolerates it, the order holds): the moving anchor's
and the tides' time dependence, the feedback platform's coupling (its law's
dependence on the counterweight, spring 0's on its offsets: the anchor is placed
at each step's state); the tether part is frozen per chunk and the climber's
part per step.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..integrate.blocktri import ThomasFactor, thomas_factor, thomas_solve, tri_matvec
from ..integrate.state import TetherDeviation
from ..physics.climber import ClimbArgs, ClimbState, climb_field, climb_terms
from ..physics.dampers import spring_damping
from ..physics.dynamics import displacement_accelerations, spring_and_node_forces
from ..physics.forces import chain_differences, gravity, spring_forces

__all__ = [
    "NB",
    "NC",
    "ClimbParts",
    "StepBorder",
    "TetherW",
    "border_nodes",
    "climber_unknowns",
    "local_jacobians",
    "state_field",
    "local_jacobian",
    "step_border",
    "tether_w",
    "w_solve",
]

#: the climber's unknowns in the border: r_e (3), v_e (3), PI integral (1)
NC = 7


class ClimbParts(eqx.Module):
    """Split a node-major :class:`ClimbState` into (tether (N, 6), border z) and back."""

    unravel: object = eqx.field(static=True)
    m: int = eqx.field(static=True)

    @classmethod
    def of(cls, y0: ClimbState) -> ClimbParts:
        z0, unravel = ravel_pytree(_rest(y0))
        return cls(unravel, int(z0.shape[0]))

    def split(self, y: ClimbState):
        return jnp.concatenate([y.tether.displacements, y.tether.velocities], axis=1), ravel_pytree(_rest(y))[
            0
        ]

    def join(self, yt, z) -> ClimbState:
        el, dw, tw, daw, aw, ao = self.unravel(z)
        return ClimbState(TetherDeviation(yt[:, :3], yt[:, 3:]), el, dw, tw, daw, aw, ao)


def _rest(y: ClimbState):
    """The border z after the climber: the books and a feedback platform's offsets (W's rows for
    them are the identity: the platform's coupling to the tether is dropped from A)."""
    return (y.elevator, y.damping_work, y.tidal_work, y.damper_work, y.anchor_work, y.anchor_offset)


def state_field(parts: ClimbParts, args: ClimbArgs):
    """``f(t, (yt, z)) -> (dyt, dz)``: the climb field, each climber's contact from the state (rule 22)."""

    def f(t, y):
        dy, _ = climb_field(t, parts.join(*y), args, axis=-1)
        return parts.split(dy)

    return f


# --- the frozen tether blocks ---------------------------------------------------------------------


class TetherW(eqx.Module):
    """T = I - g Kv - g^2 Kx factored, and Kx's blocks for the right side."""

    factor: ThomasFactor
    kx: tuple


def _seeds3(n):
    s = np.zeros((18, n, 6))
    node = np.arange(n)
    for c in range(18):
        s[c, node[node % 3 == c // 6], c % 6] = 1.0
    return jnp.asarray(s)


def tether_blocks(args: ClimbArgs, yt, t):
    """(lower, diag, upper) of d a / d (x, v) of the free tether, blocks (., 3, 6) [row comp, col comp]."""
    system, reference = args.system, args.reference
    n = yt.shape[0]

    def acc(u):
        return displacement_accelerations(system, reference, u[:, :3], u[:, 3:], -1, t=t)

    out = jax.vmap(lambda s: jax.jvp(acc, (yt,), (s,))[1])(_seeds3(n))  # (18, n, 3)
    i = jnp.arange(n)
    comp = jnp.arange(6)

    def blocks(j_of_i, rows):
        colour = 6 * (j_of_i[:, None] % 3) + comp[None, :]
        return out[colour[:, None, :], rows[:, None, None], jnp.arange(3)[None, :, None]]  # [r, b, a]

    return blocks(i[:-1], i[1:]), blocks(i, i), blocks(i[1:], i[:-1])


def tether_w(args: ClimbArgs, yt, t, g) -> TetherW:
    """The chunk's frozen tether part of W at the state ``yt`` (time ``t``), ``g = gamma h0``."""
    lower, diag, upper = tether_blocks(args, yt, t)

    def red(b):
        return -g * b[..., 3:] - g * g * b[..., :3]

    tf = thomas_factor(red(lower), jnp.eye(3) + red(diag), red(upper))
    return TetherW(tf, (lower[..., :3], diag[..., :3], upper[..., :3]))


# --- the climber's local coupling -----------------------------------------------------------------


#: the border's tether nodes: k - 2 .. k + 1 about the contact spring k (the two contact nodes and
#: their outer neighbours, whose springs enter the contact nodes' free forces)
NB = 4


def border_nodes(k, n):
    """(indices clipped to [0, n), valid) of the border's nodes k - 2 .. k + 1 (``NB`` of them):
    (NB,) for a contact spring ``k``, (K, NB) for K of them."""
    idx = jnp.asarray(k)[..., None] - 2 + jnp.arange(NB)
    return jnp.clip(idx, 0, n - 1), (idx >= 0) & (idx < n)


def climber_unknowns(n_climbers: int) -> np.ndarray:
    """(K, NC) indices into the border z of each climber's unknowns: r_e (3), v_e (3), PI integral
    (z ravels the elevators' positions (K, 3), velocities (K, 3), integrals (K), then the rest)."""
    i = np.arange(n_climbers)[:, None]
    return np.concatenate([3 * i + np.arange(3), 3 * n_climbers + 3 * i + np.arange(3), 6 * n_climbers + i], axis=1)


def local_jacobians(args: ClimbArgs, t, yt, z, ks):
    """:func:`local_jacobian` of every climber, ``ks`` (K,) their contact springs: (K, 10, 31).
    Each climber's terms read the free tether (not the other climbers' loads), so the climbers
    couple in W through the tether's part alone, as in the field."""
    return jax.vmap(lambda k, i: local_jacobian(args, t, yt, z, k, i))(ks, jnp.arange(ks.shape[0]))


def local_jacobian(args: ClimbArgs, t, yt, z, k, i=0):
    """d (node a, node b accelerations, climber's a_e, d integral) / d (x_C, v_C, c): (10, 31).

    Node a is k - 1 (absent at k = 0: its rows are zero), node b is k; the columns' nodes C are
    k - 2 .. k + 1 (:func:`border_nodes`; a node off the chain has zero columns). Climber ``i``
    (its 7 unknowns from z by :func:`climber_unknowns`).

    The climber's terms read the free tether's forces at nodes a and b (a parked climber's friction
    hold makes its acceleration the contact point's), and those forces depend on the springs
    k - 1, k and k + 1: all three are recomputed from the local nodes, with the two nodes' gravity.
    (Without the outer nodes' columns, W misses that the parked climber's mass loads the contact
    nodes: measured, gamma = 1 - 1/sqrt(2) then drove a climber parked 24 h at n = 1000 off the
    tether.) The terms are evaluated on a window of NB nodes about k (the system's per-node
    arrays sliced, the contact index shifted), so the 31 directions cost O(1), not O(n): at
    n = 1000 the whole-chain version was a third of a step.
    """
    system, reference, geometry, coupling = args.system, args.reference, args.geometry, args.coupling
    climber = jax.tree_util.tree_map(lambda x: x[i], args.climbers)
    unknowns = jnp.asarray(climber_unknowns(int(np.size(args.climbers.mass))))[i]
    n = yt.shape[0]
    if n < NB:
        raise ValueError(f"the climb's W border needs at least {NB} tether nodes, got {n}")
    # the window w = s0 .. s0 + NB - 1 holds every node the terms read: k - 2 .. k + 1 (shifted at the ends)
    s0 = jnp.clip(k - 2, 0, n - NB)
    w = s0 + jnp.arange(NB)
    kl, kal = k - s0, jnp.maximum(k - 1, 0) - s0  # kl > 0 exactly when k > 0: node a is the anchor the same
    cn, valid = border_nodes(k, n)
    d0, v0 = yt[:, :3], yt[:, 3:]
    zero = jnp.zeros(3, yt.dtype)
    fs0, f0 = spring_and_node_forces(
        system,
        reference.positions + d0,
        reference.differences + chain_differences(zero, d0),
        chain_differences(zero, v0),
    )
    damping = spring_damping(system)
    local = dataclasses.replace(
        system,
        masses=system.masses[w],
        stiffness=system.stiffness[w],
        rest_lengths=system.rest_lengths[w],
        damping=damping[w],
        dampers=None,  # their coefficients are in the sliced damping
    )
    geo = dataclasses.replace(geometry, arc=geometry.arc[w])
    ref_w = reference.positions[w]
    r0, vel0, fs_w0, f_w0 = ref_w + d0[w], v0[w], fs0[w], f0[w]
    has_a = (k > 0).astype(yt.dtype)
    m_a, m_b = local.masses[kal], local.masses[kl]
    earth = system.earth
    li = cn - s0  # the border nodes' window indices (valid ones)

    def terms(u):
        xl, vl, c = u[: 3 * NB].reshape(NB, 3), u[3 * NB : 6 * NB].reshape(NB, 3), u[6 * NB :]
        r, vel = r0, vel0
        for j in range(NB):  # an invalid node keeps the value (and derivative) already there
            r = r.at[li[j]].set(jnp.where(valid[j], ref_w[li[j]] + xl[j], r[li[j]]))
            vel = vel.at[li[j]].set(jnp.where(valid[j], vl[j], vel[li[j]]))
        # the springs k - 1, k, k + 1 from the local nodes (spring j joins node j - 1, or the
        # anchor, to node j; it pulls its lower node with fs[j] and its upper one with -fs[j])
        fs, f = fs_w0, f_w0
        for sh in (-1, 0, 1):
            j = k + sh
            ok = ((j >= 0) & (j < n)).astype(yt.dtype)
            # their window indices (in the window whenever ok; unused, but in range, otherwise)
            jj, lo = jnp.clip(j - s0, 0, NB - 1), jnp.clip(j - 1 - s0, 0, NB - 1)
            r_lo = jnp.where(j > 0, r[lo], system.anchor)
            v_lo = jnp.where(j > 0, vel[lo], 0.0)
            fj = spring_forces(
                (r[jj] - r_lo)[None],
                (vel[jj] - v_lo)[None],
                local.stiffness[jj][None],
                local.rest_lengths[jj][None],
                local.damping[jj][None],
            )[0]
            dfj = ok * (fj - fs_w0[jj])
            fs = fs.at[jj].add(dfj)
            f = f.at[lo].add(jnp.where(j > 0, dfj, 0.0)).at[jj].add(-dfj)
        for i, m in ((kal, has_a * m_a), (kl, m_b)):  # the contact nodes' gravity at their local positions
            f = f.at[i].add(m * (gravity(r[i], earth) - gravity(r0[i], earth)))
        o = climb_terms(t, local, geo, climber, coupling, r, vel, fs, f, c[:3], c[3:6], c[6], -1, kl)
        return jnp.concatenate(
            [has_a * o["node_a"] / m_a, o["node_b"] / m_b, o["acceleration"], o["d_integral"][None]]
        )

    u0 = jnp.concatenate([d0[cn].ravel(), v0[cn].ravel(), z[unknowns]])
    return jax.jacfwd(terms)(u0)


class StepBorder(eqx.Module):
    """One step's border of W for K climbers: Z = T^-1 P^T (n, 3, 6K), Bl (6K, 19K), S^-1 (19K, 19K),
    gc Lx (6K, 12K), gc Gx (7K, 12K) (block-diagonal over the climbers)."""

    z: jax.Array
    bl: jax.Array
    s_inv: jax.Array
    lx: jax.Array
    gx: jax.Array


def _contacts(k):
    """The contact springs as (K,) (a scalar: one climber)."""
    return jnp.atleast_1d(jnp.asarray(k))


def border_columns(tw: TetherW, k):
    """Z = T^-1 P^T (n, 3, 6K): T's solve of the unit columns at each climber's contact spring's two
    nodes' velocities (k - 1 and k). It changes only with the k and T, so a chunk's steps reuse it."""
    ks = _contacts(k)
    n_c = ks.shape[0]
    kas = jnp.maximum(ks - 1, 0)
    n = tw.factor.dinv.shape[0]
    unit = jnp.zeros((n, 3, 6 * n_c))
    for c in range(n_c):
        unit = unit.at[kas[c], :, 6 * c : 6 * c + 3].set(jnp.eye(3)).at[ks[c], :, 6 * c + 3 : 6 * c + 6].add(jnp.eye(3))
    return thomas_solve(tw.factor, unit)


def _block_diag(blocks):
    return jax.scipy.linalg.block_diag(*blocks)


def step_border(tw: TetherW, g, jl, k, gc=None, z=None) -> StepBorder:
    """The border of W for the contact springs ``k`` ((K,), or a scalar for one climber) and the local
    Jacobians ``jl`` ((K, 10, 31), or (10, 31)).

    ``g = gamma h0`` is the frozen tether part's, ``gc = gamma h`` (default ``g``) the step's own for
    the climbers' coupling: W = I - g A_tether - gc A_climber, one matrix (a W-method takes any),
    whose climber part follows the step, so that short steps (the ramps) resolve the controller.
    ``z``: :func:`border_columns` of ``k``, if known.

    The coupling's rows are each climber's contact nodes' (P: k - 1 and k), its columns the border
    nodes' (Q: k - 2 .. k + 1) and the climber's own: the Schur complement's unknowns are Q dv (12 a
    climber) and the climbers' 7 each. Two climbers near the same nodes share rows: their terms add."""
    gc = g if gc is None else gc
    ks = _contacts(k)
    jl = jl.reshape(-1, 10, 2 * 3 * NB + NC)
    n_c, nb = ks.shape[0], 3 * NB
    n = tw.factor.dinv.shape[0]
    lx, lv, lc = jl[:, :6, :nb], jl[:, :6, nb : 2 * nb], jl[:, :6, 2 * nb :]
    ax, av, ac = jl[:, 6:, :nb], jl[:, 6:, nb : 2 * nb], jl[:, 6:, 2 * nb :]  # rows v_e' (3), integral' (1)
    # each climber's rows of A over (x_C, v_C, c): r_e' = v_e; v_e', I' from its local Jacobian
    zeros3 = jnp.zeros((n_c, 3, nb))
    gx, gv = jnp.concatenate([zeros3, ax], axis=1), jnp.concatenate([zeros3, av], axis=1)
    ident = jnp.broadcast_to(jnp.zeros((3, NC)).at[:, 3:6].set(jnp.eye(3)), (n_c, 3, NC))
    gcc = jnp.concatenate([ident, ac], axis=1)
    # the x rows are eliminated with the tether's g (dx = rx + g dv): the coupling's x columns carry gc g
    bl = jnp.concatenate(
        [_block_diag(list(-(gc * lv + gc * g * lx))), _block_diag(list(-gc * lc))], axis=1
    )  # (6K, 19K)
    z = border_columns(tw, ks) if z is None else z  # (n, 3, 6K)
    cn = border_nodes(ks, n)[0].ravel()
    qz = z[cn].reshape(nb * n_c, 6 * n_c)  # Q Z
    d = jnp.block(
        [
            [jnp.eye(nb * n_c), jnp.zeros((nb * n_c, NC * n_c))],
            [_block_diag(list(-(gc * gv + gc * g * gx))), jnp.eye(NC * n_c) - _block_diag(list(gc * gcc))],
        ]
    )
    s = d.at[: nb * n_c].add(qz @ bl)
    return StepBorder(z, bl, jnp.linalg.inv(s), _block_diag(list(gc * lx)), _block_diag(list(gc * gx)))


def w_solve(tw: TetherW, g, border: StepBorder, k, r):
    """W^-1 r for ``r = (rt (n, 6) = (rx, rv) per node, rz (m,) = the climbers' unknowns, then the
    books)``, ``k`` the contact springs as for :func:`step_border`."""
    rt, rz = r
    ks = _contacts(k)
    n_c, nb = ks.shape[0], 3 * NB
    n = rt.shape[0]
    kas = jnp.maximum(ks - 1, 0)
    cn = border_nodes(ks, n)[0].ravel()
    unknowns = jnp.asarray(climber_unknowns(n_c).ravel())
    rx, rv = rt[:, :3], rt[:, 3:]
    rxc = rx[cn].ravel()
    corr = (border.lx @ rxc).reshape(n_c, 2, 3)  # (gc lx) rx_C: the coupling's x columns on dx = rx + ...
    rhs_t = rv + g * tri_matvec(tw.kx, rx)
    rhs_t = rhs_t.at[kas].add(corr[:, 0]).at[ks].add(corr[:, 1])
    u = thomas_solve(tw.factor, rhs_t)
    rhs_b = jnp.concatenate([u[cn].ravel(), rz[unknowns] + border.gx @ rxc])
    beta = border.s_inv @ rhs_b
    dv = u - jnp.einsum("nas,s->na", border.z, border.bl @ beta)
    dx = rx + g * dv
    return jnp.concatenate([dx, dv], axis=1), rz.at[unknowns].set(beta[nb * n_c :])
