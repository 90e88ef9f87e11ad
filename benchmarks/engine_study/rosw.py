"""A Rosenbrock-W climb step with a frozen, structured W (issue 20 item 1: the cheap implicit step).

Method: ROS2 of Verwer, Spee, Blom and Hundsdorfer, "A second-order Rosenbrock method applied to
photochemical dispersion problems", SIAM J. Sci. Comput. 20 (1999) 1456-1480, eq. (2.2):

    W k1 = f(t, y),   W k2 = f(t + h, y + h k1) - 2 k1,   y1 = y + 3/2 h k1 + 1/2 h k2,
    W = I - gamma h A,   gamma = 1 + 1/sqrt(2)  (L-stable; order 2 for ANY matrix A: a W-method).

Because the order holds for any A, one W = I - gamma h0 A serves every step of a chunk, whatever
its length h: a step h != h0 is the same method with the approximate Jacobian A h0 / h.

W's structure. The state is the tether (x_i, v_i) node by node, the climber c = (r_e, v_e, PI
integral) (7) and quadratures q (drive work, damping work: no feedback, so W's rows for them are
the identity). A approximates the Jacobian by

* the free tether's 3 x 3 block-tridiagonal Kx = d a / d x, Kv = d a / d v (18 compressed JVPs,
  colours node % 3), frozen per chunk; the reduced solve of (I - g A) on y = (x, v) is
  (I - g Kv - g^2 Kx) dv = rv + g Kx rx, dx = rx + g dv (g = gamma h0): T = I - g Kv - g^2 Kx is
  factored once per chunk (block Thomas, 3 x 3);
* the climber's coupling, per step: jax.jacfwd of the one-climber coupling terms (climb_terms) as a
  function of the climber's 7 unknowns and the contact spring's two nodes (x, v), with the free
  tether's node forces held at the step's start (19 forward directions through O(1) work). Its rows
  on the two nodes are a border of 6 copy unknowns (w = dv at the two nodes) and the climber's 7:
  a 13 x 13 Schur complement with T^-1 applied to the 6 unit columns at the two nodes.

Dropped from A (the W-method tolerates it): the friction hold's dependence on the free node forces
of the neighbours (nodes k-2, k+1), and the contact spring's own free-tether stiffness (kept in
the frozen blocks, so W counts it next to the series spring's).

Events: the contact spring is fixed per step; the step grid is planned from the speed profile's
closed-form distance: a step boundary at every node crossing and at the arrival (the drive to
friction switch), so no step straddles a switch of the contact law (what vmap and grad want too).
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import _internals as I
from . import blocktri as bt
from . import engine as E

GAMMA = 1.0 + 1.0 / math.sqrt(2.0)
NC = 7  # climber unknowns: r_e (3), v_e (3), PI integral (1)


def ros2_step(f, solve, t, h, y):
    """One ROS2 step on a flat (or any pytree-free array) state with ``solve(r) = W^-1 r``."""
    k1 = solve(f(t, y))
    k2 = solve(f(t + h, y + h * k1) - 2.0 * k1)
    return y + h * (1.5 * k1 + 0.5 * k2)


# --- the frozen tether blocks ---------------------------------------------------------------------


def _seeds3(n):
    s = np.zeros((18, n, 6))
    node = np.arange(n)
    for c in range(18):
        s[c, node[node % 3 == c // 6], c % 6] = 1.0
    return jnp.asarray(s)


def tether_blocks(system, reference, yt, t, seeds):
    """(lower, diag, upper) of d a / d (x, v) of the free tether, blocks (., 3, 6) [row comp, col comp]."""
    n = yt.shape[0]

    def acc(u):
        return I.displacement_accelerations(system, reference, u[:, :3], u[:, 3:], -1, t=t)

    out = jax.vmap(lambda s: jax.jvp(acc, (yt,), (s,))[1])(seeds)  # (18, n, 3)
    i = jnp.arange(n)
    comp = jnp.arange(6)

    def blocks(j_of_i, rows):
        colour = 6 * (j_of_i[:, None] % 3) + comp[None, :]
        return out[colour[:, None, :], rows[:, None, None], jnp.arange(3)[None, :, None]]  # [r, b, a]

    return blocks(i[:-1], i[1:]), blocks(i, i), blocks(i[1:], i[:-1])


def reduced_factor(blocks, g):
    """Block Thomas factor of T = I - g Kv - g^2 Kx (3 x 3 blocks) and Kx's blocks for the right side."""
    lower, diag, upper = blocks
    e3 = jnp.eye(3)

    def red(b):
        return -g * b[..., 3:] - g * g * b[..., :3]

    tf = bt.thomas_factor(red(lower), e3 + red(diag), red(upper))
    return tf, (lower[..., :3], diag[..., :3], upper[..., :3])


def tri_matvec(kx, x):
    """Kx @ x for the block-tridiagonal (lower, diag, upper) and x (n, 3)."""
    lo, di, up = kx
    y = jnp.einsum("nab,nb->na", di, x)
    y = y.at[1:].add(jnp.einsum("nab,nb->na", lo, x[:-1]))
    return y.at[:-1].add(jnp.einsum("nab,nb->na", up, x[1:]))


# --- the climber's local coupling -----------------------------------------------------------------


def local_jacobian(args, t, yt, z, k):
    """d (node a, node b accelerations, climber's a_e, d integral) / d (x_a, x_b, v_a, v_b, c): (10, 19).

    Node a is k - 1 (absent at k = 0: its rows are zero), node b is k. One climber.
    """
    system, reference, geometry, coupling = args.system, args.reference, args.geometry, args.coupling
    climber = jax.tree_util.tree_map(lambda x: x[0], args.climbers)
    ka = jnp.maximum(k - 1, 0)
    d0, v0 = yt[:, :3], yt[:, 3:]
    r0 = reference.positions + d0
    zero = jnp.zeros(3)
    d_spr = reference.differences + I.chain_differences(zero, d0)
    fs0, f0 = I._forces_from(system, r0, d_spr, I.chain_differences(zero, v0))
    has_a = (k > 0).astype(yt.dtype)
    m_a, m_b = system.masses[ka], system.masses[k]

    def terms(u):
        xl, vl, c = u[:6].reshape(2, 3), u[6:12].reshape(2, 3), u[12:]
        r = r0.at[ka].set(jnp.where(k > 0, reference.positions[ka] + xl[0], r0[ka]))
        r = r.at[k].set(reference.positions[k] + xl[1])
        vel = v0.at[ka].set(jnp.where(k > 0, vl[0], v0[ka])).at[k].set(vl[1])
        # the contact spring's own force from the local nodes (so W does not count it twice: the climber's
        # terms replace it by the series spring), and its share of the node forces a and b
        r_a = jnp.where(k > 0, r[ka], system.anchor)
        v_a = jnp.where(k > 0, vel[ka], 0.0)
        fk = I.spring_forces(
            (r[k] - r_a)[None],
            (vel[k] - v_a)[None],
            system.stiffness[k][None],
            system.rest_lengths[k][None],
            I.spring_damping(system)[k][None],
        )[0]
        dfk = fk - fs0[k]
        fs = fs0.at[k].set(fk)
        f = f0.at[ka].add(has_a * dfk).at[k].add(-dfk)
        o = I.climb_terms(t, system, geometry, climber, coupling, r, vel, fs, f, c[:3], c[3:6], c[6], -1, k)
        return jnp.concatenate(
            [has_a * o["node_a"] / m_a, o["node_b"] / m_b, o["acceleration"], o["d_integral"][None]]
        )

    u0 = jnp.concatenate([d0[ka], d0[k], v0[ka], v0[k], z[:NC]])
    return jax.jacfwd(terms)(u0)


def step_border(tf, g, jl, ka, k, n):
    """(Z = T^-1 P^T (n, 3, 6), Bl (6, 13), S^-1 (13, 13), Lx (6, 6), Gx (7, 6)) of one step's W."""
    lx, lv, lc = jl[:6, :6], jl[:6, 6:12], jl[:6, 12:]
    ax, av, ac = jl[6:, :6], jl[6:, 6:12], jl[6:, 12:]  # climber rows v_e' (3) and integral' (1)
    # climber rows of A over (x_S, v_S, c): r_e' = v_e; v_e', I' from the local Jacobian
    gx = jnp.concatenate([jnp.zeros((3, 6)), ax])
    gv = jnp.concatenate([jnp.zeros((3, 6)), av])
    gc = jnp.concatenate([jnp.zeros((3, NC)).at[:, 3:6].set(jnp.eye(3)), ac])
    bl = jnp.concatenate([-(g * lv + g * g * lx), -g * lc], axis=1)  # (6, 13)
    unit = jnp.zeros((n, 3, 6)).at[ka, :, :3].set(jnp.eye(3)).at[k, :, 3:].add(jnp.eye(3))
    z = bt.thomas_solve(tf, unit)  # (n, 3, 6)
    pz = jnp.concatenate([z[ka], z[k]], axis=0)  # (6, 6): P Z
    d = jnp.block([[jnp.eye(6), jnp.zeros((6, NC))], [-(g * gv + g * g * gx), jnp.eye(NC) - g * gc]])
    s = d.at[:6].add(pz @ bl)
    return z, bl, jnp.linalg.inv(s), lx, gx


def w_solve(tf, kx, g, border, ka, k, rt, rz):
    """W^-1 (rt, rz): rt (n, 6) = (rx, rv) per node, rz the border (climber 7, then the quadratures)."""
    z, bl, s_inv, lx, gx = border
    rx, rv = rt[:, :3], rt[:, 3:]
    rxs = jnp.concatenate([rx[ka], rx[k]])
    corr = g * (lx @ rxs)
    rhs_t = rv + g * tri_matvec(kx, rx)
    rhs_t = rhs_t.at[ka].add(corr[:3]).at[k].add(corr[3:])
    rhs_b = jnp.concatenate([jnp.zeros(6), rz[:NC] + g * (gx @ rxs)])
    u = bt.thomas_solve(tf, rhs_t)
    beta = s_inv @ (rhs_b + jnp.concatenate([u[ka], u[k], jnp.zeros(NC)]))
    dv = u - jnp.einsum("nas,s->na", z, bl @ beta)
    dx = rx + g * dv
    return jnp.concatenate([dx, dv], axis=1), jnp.concatenate([beta[6:], rz[NC:]])


def dense_w(blocks, jl, g, ka, k, n, m):
    """W = I - g A of the same approximate A, dense (the check of the structured solve), (tether ravel, z)."""
    lower, diag, upper = blocks
    a = np.zeros((6 * n + m, 6 * n + m))
    for i in range(n):
        a[6 * i : 6 * i + 3, 6 * i + 3 : 6 * i + 6] = np.eye(3)
        a[6 * i + 3 : 6 * i + 6, 6 * i : 6 * i + 6] = diag[i]
    for i in range(n - 1):
        a[6 * (i + 1) + 3 : 6 * (i + 1) + 6, 6 * i : 6 * i + 6] = lower[i]
        a[6 * i + 3 : 6 * i + 6, 6 * (i + 1) : 6 * (i + 1) + 6] = upper[i]
    jl = np.asarray(jl)
    nodes = [ka, k]
    cols_x = [6 * nodes[j // 3] + j % 3 for j in range(6)]
    cols_v = [6 * nodes[j // 3] + 3 + j % 3 for j in range(6)]
    cols = cols_x + cols_v + list(range(6 * n, 6 * n + NC))
    rows_nodes = [6 * nodes[j // 3] + 3 + j % 3 for j in range(6)]
    for r_i, r in enumerate(rows_nodes):
        a[r, cols] += jl[r_i]
    for j in range(3):
        a[6 * n + j, 6 * n + 3 + j] = 1.0
    for r_i in range(4):
        a[6 * n + 3 + r_i, cols] += jl[6 + r_i]
    return np.eye(a.shape[0]) - g * a


# --- the step grid from the speed profile ---------------------------------------------------------


def plan(climber, arc, dt, t1, min_frac=0.1, ramp_dt=None):
    """(t (steps,), h (steps,), contact (steps,)): a grid of steps <= dt with boundaries at the arrival
    and at every node crossing predicted by the profile's distance; the contact from each step's middle.

    ramp_dt: if given, steps <= ramp_dt in the acceleration [start, start + T_a] and the deceleration
    [arrival - T_d, arrival] (boundaries at the ramps' ends too)."""
    prof = climber.profile
    start, direction = float(climber.start_distance), float(climber.direction)
    t_start, arrival = float(prof.start_time), float(prof.end_time)
    tt = np.arange(t_start, arrival + 1.0, 1.0)
    dist = start + direction * np.asarray(jax.vmap(prof.travelled)(jnp.asarray(tt)))
    arc = np.asarray(arc)
    lo, hi = min(dist[0], dist[-1]), max(dist[0], dist[-1])
    nodes = arc[(arc > lo) & (arc < hi)]
    order = np.argsort(dist) if direction < 0 else slice(None)
    crossings = np.interp(nodes, dist[order], tt[order])
    events = np.unique(np.concatenate([crossings, [arrival]]))
    grid = np.concatenate([np.arange(0.0, t1, dt), [t1]])
    local = np.full(grid.shape, float(dt))
    if ramp_dt is not None:
        ramps = [(t_start, t_start + float(prof.accel_time)), (arrival - float(prof.decel_time), arrival)]
        inside = np.zeros(grid.shape, bool)
        for a, b in ramps:
            inside |= (grid > a - min_frac * dt) & (grid < b + min_frac * dt)
        grid, local = (
            grid[~inside | (grid == 0.0) | (grid == t1)],
            local[~inside | (grid == 0.0) | (grid == t1)],
        )
        for a, b in ramps:
            pts = np.linspace(a, b, int(np.ceil((b - a) / ramp_dt)) + 1)
            grid, local = (
                np.concatenate([grid, pts]),
                np.concatenate([local, np.full(pts.shape, float(ramp_dt))]),
            )
    # drop regular points within min_frac (local) dt of an event (no slivers), then merge
    near = np.min(np.abs(grid[:, None] - events[None, :]), axis=1) < min_frac * local
    keep = grid[~near | (grid == 0.0) | (grid == t1)]
    b = np.unique(np.concatenate([keep, events]))
    b = b[(b >= 0) & (b <= t1)]
    t, h = b[:-1], np.diff(b)
    mid = t + 0.5 * h
    d_mid = start + direction * np.asarray(jax.vmap(prof.travelled)(jnp.asarray(mid)))
    contact = np.searchsorted(arc, d_mid, side="left")
    return t, h, contact.astype(np.int32), len(crossings)


# --- the driver -----------------------------------------------------------------------------------


class Ros2:
    """ROS2 as a climb stepper: ``step(f, solve, t, h, yt, z) -> (yt1, z1, err)`` (no embedded estimate: err 0)."""

    name = "ros2-w"
    gamma = GAMMA

    @staticmethod
    def step(f, solve, t, h, yt, z):
        inner = 1.0 - 1e-9
        k1t, k1z = solve(*f(t + 1e-9 * h, yt, z))
        f2t, f2z = f(t + h * inner, yt + h * k1t, z + h * k1z)
        k2t, k2z = solve(f2t - 2.0 * k1t, f2z - 2.0 * k1z)
        return yt + h * (1.5 * k1t + 0.5 * k2t), z + h * (1.5 * k1z + 0.5 * k2z), jnp.zeros(())


def run(
    params,
    eq,
    climber,
    residual_time,
    dt,
    save_ts=None,
    chunk_steps=200,
    coupling=None,
    refresh=True,
    ramp_dt=None,
    method=Ros2,
):
    """Integrate the climb with ``method`` (default ROS2) and the frozen structured W (h0 = dt).

    ramp_dt: steps <= ramp_dt in the speed ramps (plan). Returns a dict like engine.run, plus ``err``
    (the method's embedded error estimate per step, 0 for ROS2)."""
    coupling = I.Coupling() if coupling is None else coupling
    climber = I.stack_climbers(climber)
    y0 = I.initial_climb_state(params, eq, climber, coupling)
    args = I.climb_args(params, eq, climber, coupling)
    parts = E.Parts(y0)
    field, terms = E.make_field(parts, args)
    n, m = parts.n, parts.m
    assert m >= NC + 2, "one climber"
    one = jax.tree_util.tree_map(lambda x: x[0], climber)
    arrival = float(np.max(np.asarray(climber.profile.end_time)))
    t1 = arrival + residual_time
    ts, hs, contacts, n_cross = plan(one, args.geometry.arc, dt, t1, ramp_dt=ramp_dt)
    if save_ts is None:
        save_ts = np.concatenate([[0.0], ts + hs])
    theta, mask = E.sample_table(ts, hs, save_ts)
    g = method.gamma * dt
    seeds = _seeds3(n)
    system, reference, geometry = args.system, args.reference, args.geometry
    vertical = geometry.vertical

    def step(t, h, yt, z, k, tf, kx):
        ka = jnp.maximum(k - 1, 0)
        jl = local_jacobian(args, t, yt, z, k)
        border = step_border(tf, g, jl, ka, k, n)
        solve = lambda rt, rz: w_solve(tf, kx, g, border, ka, k, rt, rz)  # noqa: E731
        f = lambda tt, a, b: field(tt, a, b, k[None])  # noqa: E731
        return method.step(f, solve, t, h, yt, z)

    def probe(yt0, yt1, h, th):
        x0, v0, x1, v1 = yt0[:, :3], yt0[:, 3:], yt1[:, :3], yt1[:, 3:]
        th = th[:, None, None]
        x = (
            (2 * th**3 - 3 * th**2 + 1) * x0
            + (th**3 - 2 * th**2 + th) * h * v0
            + (-2 * th**3 + 3 * th**2) * x1
            + (th**3 - th**2) * h * v1
        )
        return x[:, -1], jnp.max(jnp.abs(x[..., 1]), axis=1), jnp.max(jnp.abs(x @ vertical), axis=1)

    def books(t, yt, z):
        y = parts.join(yt, z)
        e = I.climb_energy(system, reference, geometry, args.climbers, args.coupling, y)
        return terms(t, yt, z)["distance"], e, jnp.sum(y.elevator.drive_work) + y.damping_work

    @jax.jit
    def factor(yt, t):
        blocks = tether_blocks(system, reference, yt, t, seeds)
        return reduced_factor(blocks, g)

    @jax.jit
    def chunk(yt, z, tf, kx, t_c, h_c, k_c, th_c):
        def body(carry, xs):
            yt, z = carry
            t, h, k, th = xs
            yt1, z1, err = step(t, h, yt, z, k, tf, kx)
            cw, lat, ver = probe(yt, yt1, h, th)
            dist, e, work = books(t + h, yt1, z1)
            bad = ~(jnp.all(jnp.isfinite(yt1)) & jnp.all(jnp.isfinite(z1)))
            out = dict(cw=cw, lat=lat, ver=ver, dist=dist, energy=e, work=work, bad=bad, err=err)
            return (yt1, z1), out

        return lax.scan(body, (yt, z), (t_c, h_c, k_c, th_c))

    yt, z = parts.split(y0)
    _, e0, _ = jax.jit(books)(0.0, yt, z)
    nsteps = len(ts)
    outs = []
    compile_s = 0.0
    a0 = time.perf_counter()
    tf, kx = jax.block_until_ready(factor(yt, 0.0))
    compile_s += time.perf_counter() - a0
    c0 = time.perf_counter()
    failed_at = None
    for c in range(0, nsteps, chunk_steps):
        sl = slice(c, min(c + chunk_steps, nsteps))
        xs = [np.asarray(x[sl]) for x in (ts, hs, contacts, theta)]
        if sl.stop - sl.start < chunk_steps:  # pad (same compiled shape): zero-length steps
            pad = chunk_steps - (sl.stop - sl.start)
            xs = [
                np.concatenate([xs[0], np.full(pad, xs[0][-1])]),
                np.concatenate([xs[1], np.zeros(pad)]),
                np.concatenate([xs[2], np.full(pad, xs[2][-1])]),
                np.concatenate([xs[3], np.ones((pad, xs[3].shape[1]))]),
            ]
        xs = [jnp.asarray(x) for x in xs]
        if c == 0:
            a0 = time.perf_counter()
            chunk.lower(yt, z, tf, kx, *xs).compile()
            compile_s += time.perf_counter() - a0
            c0 += time.perf_counter() - a0
        if refresh and c > 0:
            tf, kx = factor(yt, float(ts[c]))
        (yt, z), o = jax.block_until_ready(chunk(yt, z, tf, kx, *xs))
        o = jax.tree_util.tree_map(lambda x, s=sl: np.asarray(x)[: s.stop - s.start], o)
        outs.append(o)
        if np.any(o["bad"]):
            failed_at = float(ts[sl][np.argmax(o["bad"])])
            break
    wall = time.perf_counter() - c0
    o = {key: np.concatenate([x[key] for x in outs]) for key in outs[0]}
    done = o["cw"].shape[0]
    msk = mask[:done]
    save_t = (ts[:done, None] + theta[:done] * hs[:done, None])[msk]
    return dict(
        method=method.name,
        dt=dt,
        ramp_dt=ramp_dt,
        err=o["err"],
        steps=nsteps,
        wall_s=wall,
        compile_s=compile_s,
        t_end=(ts + hs)[:done],
        **E.saved_track(o, msk, save_t, e0),
        crossings=n_cross,
        failed_at=failed_at,
        vertical=np.asarray(vertical),
        arrival=arrival,
        n_nodes=n,
    )
