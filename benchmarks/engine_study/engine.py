"""A fixed-step implicit (SDIRK / implicit midpoint) climb engine with a structured Newton solve.

The state is split into the tether's part, node by node (dx_i, v_i): an
(N, 6) array whose Jacobian is block-tridiagonal with 6 x 6 blocks, and the
border z (the climbers' positions, velocities, PI integrals, drive work and
the damping's work: 9 numbers for one climber), whose rows and columns are
dense. The Jacobian comes from JAX:

* the tridiagonal blocks from 24 compressed JVPs (colour = 6 (node % 4) +
  component: a parked climber's friction force couples nodes two apart, so
  the mod-3 colouring of the free tether would mix columns; mod 4 keeps the
  three block diagonals exact and drops those two extra blocks from the
  Newton matrix, which simplified Newton tolerates);
* the border columns from m JVPs, its rows from m VJPs.

Each stage solves k = f(t + c h, y0 + h sum a_ij k_j + h gamma k) by
simplified Newton with the matrix I - h gamma J at the step's start
(:mod:`blocktri`'s bordered block-Thomas). Between track saves the tether is
interpolated by cubic Hermite (x' = v is part of the state), so the track is
sampled at the reference's save times.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.flatten_util import ravel_pytree

from . import _internals as I
from . import blocktri as bt

G2 = 1.0 - 1.0 / math.sqrt(2.0)
G3 = 0.43586652150845899941601945
TABLEAUS = {
    # (A (lower triangular, gamma on the diagonal), b, c)
    "midpoint": (np.array([[0.5]]), np.array([1.0]), np.array([0.5])),
    "sdirk2": (np.array([[G2, 0.0], [1 - G2, G2]]), np.array([1 - G2, G2]), np.array([G2, 1.0])),
    "sdirk3": (
        np.array(
            [
                [G3, 0.0, 0.0],
                [(1 - G3) / 2, G3, 0.0],
                [(-6 * G3**2 + 16 * G3 - 1) / 4, (6 * G3**2 - 20 * G3 + 5) / 4, G3],
            ]
        ),
        np.array([(-6 * G3**2 + 16 * G3 - 1) / 4, (6 * G3**2 - 20 * G3 + 5) / 4, G3]),
        np.array([G3, (1 + G3) / 2, 1.0]),
    ),
}
COLOURS = 4


class Parts:
    """Split a node-major ClimbState into (tether (N, 6), border (m,)) and back."""

    def __init__(self, y0):
        self.n = y0.tether.displacements.shape[0]
        rest = (y0.elevator, y0.damping_work, y0.tidal_work)
        z0, self.unravel = ravel_pytree(rest)
        self.m = z0.shape[0]

    def split(self, y):
        yt = jnp.concatenate([y.tether.displacements, y.tether.velocities], axis=1)
        z, _ = ravel_pytree((y.elevator, y.damping_work, y.tidal_work))
        return yt, z

    def join(self, yt, z):
        el, dw, tw = self.unravel(z)
        return I.ClimbState(I.TetherDeviation(yt[:, :3], yt[:, 3:]), el, dw, tw)


def make_field(parts: Parts, args):
    """field(t, yt, z, contact) with the climbers' contact springs held fixed, and contact(t, yt, z)."""
    geometry = args.geometry

    def field(t, yt, z, contact):
        geo = type(geometry)(geometry.tangents, geometry.arc, geometry.vertical, contact)
        dy, _ = I.climb_field(t, parts.join(yt, z), eqx.tree_at(lambda a: a.geometry, args, geo), axis=-1)
        return parts.split(dy)

    def terms(t, yt, z, contact=None):
        geo = type(geometry)(geometry.tangents, geometry.arc, geometry.vertical, contact)
        return I.climb_field(t, parts.join(yt, z), eqx.tree_at(lambda a: a.geometry, args, geo), axis=-1)[1]

    return field, terms


def _seeds(n):
    s = np.zeros((6 * COLOURS, n, 6))
    node = np.arange(n)
    for c in range(6 * COLOURS):
        s[c, node[node % COLOURS == c // 6], c % 6] = 1.0
    return jnp.asarray(s)


def jacobian(field, t, yt, z, seeds, contact=None):
    """(lower, diag, upper, B, C, D) of the Jacobian at (t, yt, z); blocks (., 6, 6) [row comp, col comp]."""
    n, m = yt.shape[0], z.shape[0]
    f_t = lambda u: field(t, u, z)  # noqa: E731
    out_t, _ = jax.vmap(lambda s: jax.jvp(f_t, (yt,), (s,))[1])(seeds)  # (24, n, 6)
    i = jnp.arange(n)
    comp = jnp.arange(6)

    def blocks(j_of_i, rows):
        colour = 6 * (j_of_i[:, None] % COLOURS) + comp[None, :]  # (rows, 6) colour of column (j, a)
        return out_t[colour[:, None, :], rows[:, None, None], comp[None, :, None]]  # [r, b, a]

    diag = blocks(i, i)
    lower = blocks(i[:-1], i[1:])  # d f_{i+1} / d y_i
    upper = blocks(i[1:], i[:-1])  # d f_i / d y_{i+1}
    f_z = lambda w: field(t, yt, w)  # noqa: E731
    eye = jnp.eye(m)
    bt_cols, dz_cols = jax.vmap(lambda e: jax.jvp(f_z, (z,), (e,))[1])(eye)  # (m, n, 6), (m, m)
    _, vjp = jax.vjp(lambda u: field(t, u, z)[1], yt)
    crows = jax.vmap(lambda e: vjp(e)[0])(eye)  # (m, n, 6)
    extras = None
    if contact is not None:
        # Friction parking couples node rows k-1 and k to nodes k+1 and k-2 (two apart); under
        # the mod-4 colouring those blocks are exact in the same products: row r, column j.
        def block(r, j):
            ok = (j >= 0) & (j < n) & (r >= 0)
            jc, rc = jnp.clip(j, 0, n - 1), jnp.clip(r, 0, n - 1)
            colour = 6 * (jc % COLOURS) + comp  # (6,) colour of column (j, a)
            blk = out_t[colour[None, :], rc, comp[:, None]]  # [b, a]
            return jnp.where(ok, blk, 0.0), rc, jc

        ex = []
        for q in range(contact.shape[0]):
            k = contact[q]
            ex.append(block(k - 1, k + 1))
            ex.append(block(k, k - 2))
        extras = ex
    return lower, diag, upper, jnp.moveaxis(bt_cols, 0, -1), crows, dz_cols.T, extras


def newton_factor(jac, hg):
    """The bordered factor of I - hg J; with the extra blocks, each is a border of 6 copy unknowns
    u = y_j (row r of the tether gets -hg X u; the copy's row is u - y_j = 0)."""
    lower, diag, upper, bcols, crows, dz, extras = jac
    e6 = jnp.eye(6)
    n, m = diag.shape[0], dz.shape[0]
    bc, cr, dd = -hg * bcols, -hg * crows, jnp.eye(m) - hg * dz
    if extras:
        cols, rows = [], []
        for blk, r, j in extras:
            col = jnp.zeros((n, 6, 6)).at[r].set(-hg * blk)  # (n, 6 rows, 6 copy unknowns)
            row = jnp.zeros((6, n, 6)).at[:, j, :].set(-e6)  # copy row: -y_j
            cols.append(col)
            rows.append(row)
        e = 6 * len(extras)
        bc = jnp.concatenate([bc] + cols, axis=-1)
        cr = jnp.concatenate([cr] + rows, axis=0)
        dd = jnp.block([[dd, jnp.zeros((m, e))], [jnp.zeros((e, m)), jnp.eye(e)]])
    return bt.bordered_factor(-hg * lower, e6 - hg * diag, -hg * upper, bc, cr, dd)


def solve(fac, rt, rz):
    """bordered_solve with the copy unknowns' zero right-hand side appended and dropped."""
    e = fac.s_inv.shape[0] - rz.shape[0]
    xt, xz = bt.bordered_solve(fac, rt, jnp.concatenate([rz, jnp.zeros(e)]))
    return xt, xz[: rz.shape[0]]


def dense_newton_matrix(field, t, yt, z, hg):
    """I - hg J, dense, by jax.jacfwd (the check of the structured one), in (tether ravel, z) order."""
    n = yt.shape[0]

    def flat(x):
        f_t, f_z = field(t, x[: 6 * n].reshape(n, 6), x[6 * n :])
        return jnp.concatenate([f_t.ravel(), f_z])

    x0 = jnp.concatenate([yt.ravel(), z])
    return jnp.eye(x0.size) - hg * jax.jacfwd(flat)(x0)


def make_stepper(
    field,
    terms,
    arc,
    method: str,
    weights_t,
    weights_z,
    newton_iters: int,
    newton_tol: float,
    seeds,
    refresh_ratio: float = 0.3,
    reuse: bool = False,
    extras: bool = False,
):
    """step(t, h, yt, z, memo) -> (yt1, z1, max scaled Newton correction, Newton its + 1000 x Jacobians,
    crossed, memo).

    ``memo`` = (Newton factor, its h gamma, its contact): with ``reuse`` the factor is kept across
    steps while h and the contact are unchanged (refreshed when Newton contracts slowly).

    The contact springs are held fixed over a step (the ones at its start). When
    a climber has crossed a node by the step's end, the step is redone as two:
    to the crossing (located by the distance along the tether, linear in the
    step) on the old contact, and from it on the new one.
    """
    a, b, c = TABLEAUS[method]
    s = len(b)
    gamma = float(a[0, 0])
    xc = (lambda k: k) if extras else (lambda k: None)  # noqa: E731
    inner = (
        1.0 - 1e-9
    )  # stage times inside the step: a law that switches at a step boundary is not sampled there

    def scaled(dt_, dz_):
        return jnp.maximum(jnp.max(jnp.abs(dt_) * weights_t), jnp.max(jnp.abs(dz_) * weights_z))

    def fixed(t, h, yt, z, contact, memo):
        f = lambda tt, u, w: field(tt, u, w, contact)  # noqa: E731
        fac_in, hg_in, k_in = memo
        valid = reuse & (hg_in == h * gamma) & jnp.all(k_in == contact)
        fac = lax.cond(
            valid,
            lambda _: fac_in,
            lambda _: newton_factor(
                jacobian(f, t + 1e-9 * h + c[0] * h * inner, yt, z, seeds, xc(contact)), h * gamma
            ),
            None,
        )
        ks_t, ks_z = [], []
        k_t, k_z = f(t + 1e-9 * h, yt, z)  # first guess of every stage: f at the step's start
        worst = jnp.zeros(())
        iters = jnp.zeros((), jnp.int32)
        refreshes = 1 - valid.astype(jnp.int32)
        for i in range(s):
            base_t = yt + h * sum(a[i, j] * ks_t[j] for j in range(i)) if i else yt
            base_z = z + h * sum(a[i, j] * ks_z[j] for j in range(i)) if i else z
            tc = t + 1e-9 * h + c[i] * h * inner

            def body(carry, base_t=base_t, base_z=base_z, tc=tc):
                kt, kz, corr_prev, it, fac_, nref = carry
                ut, uz = base_t + h * gamma * kt, base_z + h * gamma * kz
                ft, fz = f(tc, ut, uz)
                dt_, dz_ = solve(fac_, ft - kt, fz - kz)
                corr = scaled(h * gamma * dt_, h * gamma * dz_)
                # Simplified Newton contracts slowly (or diverges) where the Jacobian changes within the
                # step (the bead's stiffness T / max(|q|, R_min) near a node): refactor at the new iterate.
                slow = (corr > refresh_ratio * corr_prev) & (it >= 1) & (corr > newton_tol)
                fac_ = lax.cond(
                    slow,
                    lambda _: newton_factor(
                        jacobian(f, tc, ut + h * gamma * dt_, uz + h * gamma * dz_, seeds, xc(contact)),
                        h * gamma,
                    ),
                    lambda _: fac_,
                    None,
                )
                return kt + dt_, kz + dz_, corr, it + 1, fac_, nref + slow.astype(jnp.int32)

            def cond(carry):
                return (carry[2] > newton_tol) & (carry[3] < newton_iters)

            init = (k_t, k_z, jnp.asarray(jnp.inf), jnp.zeros((), jnp.int32), fac, jnp.zeros((), jnp.int32))
            k_t, k_z, corr, it, fac, nref = lax.while_loop(cond, body, init)
            refreshes = refreshes + nref
            worst = jnp.maximum(worst, corr)
            iters = iters + it
            ks_t.append(k_t)
            ks_z.append(k_z)
        yt1 = yt + h * sum(b[i] * ks_t[i] for i in range(s))
        z1 = z + h * sum(b[i] * ks_z[i] for i in range(s))
        return yt1, z1, worst, iters + 1000 * refreshes, (fac, h * gamma, contact)

    def step(t, h, yt, z, memo):
        k0 = terms(t + 1e-9 * h, yt, z)["contact"]
        d0 = terms(t + 1e-9 * h, yt, z, k0)["distance"]
        yt1, z1, worst, iters, memo1 = fixed(t, h, yt, z, k0, memo)
        after = terms(t + h * inner, yt1, z1)
        k1 = after["contact"]
        crossed = jnp.any(k1 != k0)

        def split(_):
            # The node between the springs k0 and k1 (up: node k0, arc[k0]; down: node k1).
            node_arc = jnp.where(k1 > k0, arc[k0], arc[k1])
            frac = (node_arc - d0) / jnp.where(after["distance"] != d0, after["distance"] - d0, 1.0)
            theta = jnp.clip(jnp.min(jnp.where(k1 != k0, frac, 1.0)), 0.02, 0.98)
            ya, za, wa, ia, ma = fixed(t, theta * h, yt, z, k0, memo1)
            yb, zb, wb, ib, mb = fixed(t + theta * h, (1 - theta) * h, ya, za, k1, ma)
            return yb, zb, jnp.maximum(wa, wb), ia + ib + iters, mb

        def keep(_):
            return yt1, z1, worst, iters, memo1

        yt1, z1, worst, iters, memo1 = lax.cond(crossed, split, keep, None)
        return yt1, z1, worst, iters, crossed, memo1

    return step


def step_grid(t_arrival: float, t1: float, dt: float):
    """Step start times and lengths: equal steps of at most dt on [0, arrival] and [arrival, t1]."""
    n1 = max(1, math.ceil(t_arrival / dt - 1e-9))
    n2 = max(1, math.ceil((t1 - t_arrival) / dt - 1e-9))
    h = np.concatenate([np.full(n1, t_arrival / n1), np.full(n2, (t1 - t_arrival) / n2)])
    t = np.concatenate([[0.0], np.cumsum(h)[:-1]])
    return t, h


def sample_table(t_steps, h_steps, save_ts):
    """(theta (steps, q), mask) placing each save time (> 0) inside its step."""
    save_ts = np.asarray(save_ts)[1:]
    k = np.clip(np.searchsorted(t_steps + h_steps, save_ts - 1e-6, side="left"), 0, len(t_steps) - 1)
    q = int(np.max(np.bincount(k))) if k.size else 1
    theta = np.ones((len(t_steps), q))
    mask = np.zeros((len(t_steps), q), bool)
    fill = np.zeros(len(t_steps), int)
    for kk, s in zip(k, save_ts, strict=True):
        theta[kk, fill[kk]] = (s - t_steps[kk]) / h_steps[kk]
        mask[kk, fill[kk]] = True
        fill[kk] += 1
    return theta, mask


def run(
    params,
    eq,
    climber,
    residual_time,
    dt,
    method="sdirk2",
    save_ts=None,
    newton_iters=10,
    newton_tol=1e-3,
    chunk_steps=2000,
    reuse=False,
    coupling=None,
    extras=None,
):
    """Integrate the climb with the implicit engine. Returns a dict of numpy arrays and stats."""
    import time

    coupling = I.Coupling() if coupling is None else coupling
    extras = coupling.parking == "friction" if extras is None else extras
    climber = I.stack_climbers(climber)
    y0 = I.initial_climb_state(params, eq, climber, coupling)
    args = I.climb_args(params, eq, climber, coupling)
    parts = Parts(y0)
    field, terms = make_field(parts, args)
    arrival = float(np.max(np.asarray(climber.profile.end_time)))
    t1 = arrival + residual_time
    ts, hs = step_grid(arrival, t1, dt)
    if save_ts is None:
        save_ts = np.concatenate([[0.0], ts + hs])
    theta, mask = sample_table(ts, hs, save_ts)
    omega = float(params.earth.omega)
    n, m = parts.n, parts.m
    w_t = jnp.asarray(np.concatenate([np.ones(3), np.full(3, 1 / omega)]))
    # border: positions (3) m, velocities (3) m/s, integral (1) m, drive work (1) J, damping work (1) J
    w_z = jnp.asarray(np.concatenate([np.ones(3), np.full(3, 1 / omega), [1.0], np.full(m - 7, 1e-3)]))
    seeds = _seeds(n)
    xc = (lambda k: k) if extras else (lambda k: None)  # noqa: E731
    step = make_stepper(
        field,
        terms,
        args.geometry.arc,
        method,
        w_t,
        w_z,
        newton_iters,
        newton_tol,
        seeds,
        reuse=reuse,
        extras=extras,
    )
    system, reference, geometry = args.system, args.reference, args.geometry
    climbers, coupling_ = args.climbers, args.coupling
    vertical = geometry.vertical

    def probe(yt0, yt1, h, th):
        """Cubic Hermite of the tether's displacement at fractions th of the step: (cw (q,3), max lat, max vert)."""
        x0, v0, x1, v1 = yt0[:, :3], yt0[:, 3:], yt1[:, :3], yt1[:, 3:]
        th = th[:, None, None]
        h00 = 2 * th**3 - 3 * th**2 + 1
        h10 = th**3 - 2 * th**2 + th
        h01 = -2 * th**3 + 3 * th**2
        h11 = th**3 - th**2
        x = h00 * x0 + h10 * h * v0 + h01 * x1 + h11 * h * v1  # (q, n, 3)
        return x[:, -1], jnp.max(jnp.abs(x[..., 1]), axis=1), jnp.max(jnp.abs(x @ vertical), axis=1)

    def books(t, yt, z):
        y = parts.join(yt, z)
        e = I.climb_energy(system, reference, geometry, climbers, coupling_, y)
        return terms(t, yt, z)["distance"], e, jnp.sum(y.elevator.drive_work) + y.damping_work

    @jax.jit
    def chunk(yt, z, memo, t_c, h_c, th_c):
        def body(carry, xs):
            yt, z, memo = carry
            t, h, th = xs
            yt1, z1, corr, it, crossed, memo = step(t, h, yt, z, memo)
            cw, lat, ver = probe(yt, yt1, h, th)
            dist, e, work = books(t + h, yt1, z1)
            return (yt1, z1, memo), dict(
                cw=cw, lat=lat, ver=ver, dist=dist, energy=e, work=work, corr=corr, iters=it, crossed=crossed
            )

        return lax.scan(body, (yt, z, memo), (t_c, h_c, th_c))

    yt, z = parts.split(y0)
    k_start = terms(0.0, yt, z)["contact"]
    fac0 = jax.jit(
        lambda u, w: newton_factor(
            jacobian(lambda t, a, b: field(t, a, b, k_start), 0.0, u, w, seeds, xc(k_start)), 1.0
        )
    )(yt, z)
    memo = (fac0, jnp.asarray(-1.0), k_start)
    _, e0, _ = jax.jit(books)(0.0, yt, z)
    outs = []
    c0 = time.perf_counter()
    nsteps = len(ts)
    compile_s = 0.0
    for k in range(0, nsteps, chunk_steps):
        sl = slice(k, min(k + chunk_steps, nsteps))
        tc, hc, thc = (jnp.asarray(x[sl]) for x in (ts, hs, theta))
        if sl.stop - sl.start < chunk_steps:  # pad the last chunk (same compiled shape)
            pad = chunk_steps - (sl.stop - sl.start)
            tc = jnp.concatenate([tc, jnp.full(pad, tc[-1])])
            hc = jnp.concatenate([hc, jnp.zeros(pad)])
            thc = jnp.concatenate([thc, jnp.ones((pad, thc.shape[1]))])
        if k == 0:
            a0 = time.perf_counter()
            chunk.lower(yt, z, memo, tc, hc, thc).compile()
            compile_s = time.perf_counter() - a0
        (yt, z, memo), o = jax.block_until_ready(chunk(yt, z, memo, tc, hc, thc))
        outs.append(jax.tree_util.tree_map(lambda x, s=sl: np.asarray(x)[: s.stop - s.start], o))
    wall = time.perf_counter() - c0 - compile_s
    o = {key: np.concatenate([x[key] for x in outs]) for key in outs[0]}
    save_t = (ts[:, None] + theta * hs[:, None])[mask]
    return dict(
        method=method,
        dt=dt,
        steps=nsteps,
        wall_s=wall,
        compile_s=compile_s,
        t_end=ts + hs,
        **saved_track(o, mask, save_t, e0),
        max_newton_correction=float(np.max(o["corr"])),
        newton_iters=o["iters"],
        newton_correction=o["corr"],
        crossings=int(np.sum(o["crossed"])),
        vertical=np.asarray(vertical),
        arrival=arrival,
        n_nodes=n,
    )


def saved_track(o, mask, save_t, e0) -> dict:
    """The track of a run's per-step outputs ``o`` at its save times ``save_t`` (those
    ``mask`` selects), in time order, the initial state first; energy relative to ``e0``."""
    order = np.argsort(save_t)
    return dict(
        save_ts=np.concatenate([[0.0], save_t[order]]),
        cw=np.concatenate([np.zeros((1, 3)), o["cw"][mask][order]]),
        max_lateral=np.concatenate([[0.0], o["lat"][mask][order]]),
        max_vertical=np.concatenate([[0.0], o["ver"][mask][order]]),
        distance=o["dist"][:, 0],
        energy=o["energy"] - float(e0),
        work=o["work"],
    )
