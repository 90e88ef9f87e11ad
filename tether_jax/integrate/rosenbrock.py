"""The ROS2 Rosenbrock-W step, its dense output and planned step grids (generic numerics).

ROS2 (Verwer, Spee, Blom & Hundsdorfer, SIAM J. Sci. Comput. 20 (1999) 1456, eq. 2.2)::

    W k1 = f(t, y),   W k2 = f(t + h, y + h k1) - 2 k1,   y1 = y + 3/2 h k1 + 1/2 h k2,
    W = I - gamma h0 A,   gamma = 1 - 1/sqrt(2),

is L-stable and of order 2 for ANY matrix A (a W-method): A may be an
approximate Jacobian, frozen over many steps, and a step h != h0 is the same
method with the matrix A h0 / h. So one factored W serves a chunk of steps of
different lengths, and the node-scale waves that bound an explicit method's
step are damped instead of resolved (their damping is measured by the energy
books, docs/climb.md).

A step grid is planned ahead (:func:`plan_grid`): boundaries at given event
times (where the vector field switches), so that no step straddles a switch;
that keeps the method's order, and it is a fixed sequence of steps for
``lax.scan`` (differentiable, batchable). The state between step ends is the
cubic Hermite polynomial of the two ends and their derivatives
(:func:`hermite`, third order: above the method's second).
"""

from __future__ import annotations

import math

import jax
import numpy as np

__all__ = ["GAMMA", "hermite", "plan_grid", "ros2_step", "sample_steps"]

#: ROS2's gamma. Both 1 -+ 1/sqrt(2) make it L-stable (R(inf) = 0); the error constant of
#: R(z) - e^z = C z^3 on y' = lambda y is C = gamma - gamma^2 - 1/6: 0.040 here against -1.374 for
#: 1 + 1/sqrt(2) (Verwer et al.'s choice, robust to a W far from the Jacobian), so 34x less phase
#: error on the resolved modes (ode23s's W-method uses this gamma, d = 1/(2 + sqrt 2)). Measured
#: (docs/climb.md): the tether's bending modes (3.8-7.6 h) drifted in phase over a 344 h climb with
#: 1 + 1/sqrt(2) at 100 s steps, 1.2-3.0e-3 on the residual amplitudes at n = 1000; 0.2-4e-4 with
#: this one. The price: it is A-stable only while gamma h0 / h >= 1/4, so W is frozen at the
#: longest step (h <= h0), and a W that underestimates a stiff mode by half amplifies it (|R| about
#: 7 at h omega = 10), hence the crossing windows' lead (simulation.climb_rosw.CROSSING_LEAD)
GAMMA = 1.0 - 1.0 / math.sqrt(2.0)
#: the stages are evaluated this fraction inside the step, so that a switch at a step end is seen
#: from the step's own side
_INSIDE = 1e-9


def ros2_step(f, solve, t, h, y):
    """One ROS2 step of the pytree ``y``: ``f(t, y)`` the field, ``solve(r) = W^-1 r``.

    Returns ``(y1, f0)``, with ``f0 = f(t, y)`` (the dense output's start derivative)."""
    tm = jax.tree_util.tree_map
    f0 = f(t + _INSIDE * h, y)
    k1 = solve(f0)
    f2 = f(t + h * (1.0 - _INSIDE), tm(lambda a, b: a + h * b, y, k1))
    k2 = solve(tm(lambda a, b: a - 2.0 * b, f2, k1))
    return tm(lambda a, b, c: a + h * (1.5 * b + 0.5 * c), y, k1, k2), f0


def hermite(y0, f0, y1, f1, h, theta):
    """The cubic Hermite interpolant at ``t0 + theta h`` of the ends ``y0``, ``y1`` and their
    derivatives ``f0``, ``f1`` (pytrees, ``theta`` a scalar in [0, 1])."""
    t2, t3 = theta * theta, theta * theta * theta
    c00, c10, c01, c11 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + theta, -2 * t3 + 3 * t2, t3 - t2
    return jax.tree_util.tree_map(
        lambda a, da, b, db: c00 * a + c10 * h * da + c01 * b + c11 * h * db, y0, f0, y1, f1
    )


def plan_grid(t0: float, t1: float, dt: float, events, fine=(), min_frac: float = 0.1):
    """(step starts, step lengths) of a grid on [t0, t1]: steps of at most ``dt`` (s), a boundary at
    every time of ``events`` inside, and steps of at most ``fine_dt`` inside each ``(a, b, fine_dt)``
    of ``fine``. A regular boundary closer than ``min_frac`` of the local step to an event is dropped
    (no slivers). NumPy, not traced."""
    if not t1 > t0:
        raise ValueError(f"the grid's end {t1!r} must be after its start {t0!r}")
    n = max(1, math.ceil((t1 - t0) / dt - 1e-9))
    grid = np.linspace(t0, t1, n + 1)
    local = np.full(grid.shape, float(dt))
    keep = np.ones(grid.shape, bool)
    pieces, steps = [], []
    for a, b, fdt in fine:
        a, b = max(a, t0), min(b, t1)
        if b <= a:
            continue
        keep &= ~((grid > a - min_frac * dt) & (grid < b + min_frac * dt))
        pts = np.linspace(a, b, max(1, math.ceil((b - a) / fdt - 1e-9)) + 1)
        pieces.append(pts)
        steps.append(np.full(pts.shape, float(fdt)))
    keep[0] = keep[-1] = True
    grid = np.concatenate([grid[keep], *pieces])
    local = np.concatenate([local[keep], *steps])
    ev = np.asarray([e for e in np.atleast_1d(np.asarray(events, float)) if t0 < e < t1])
    if ev.size:
        near = np.min(np.abs(grid[:, None] - ev[None, :]), axis=1) < min_frac * local
        near &= (grid != t0) & (grid != t1)
        grid = np.concatenate([grid[~near], ev])
    b = np.unique(grid)
    return b[:-1], np.diff(b)


def sample_steps(starts, lengths, times):
    """(step index, theta) placing each of ``times`` in its step: ``starts[j] <= t <= starts[j] +
    lengths[j]``, ``t = starts[j] + theta lengths[j]``. NumPy."""
    times = np.asarray(times, float)
    ends = starts + lengths
    j = np.clip(
        np.searchsorted(ends, times - 1e-9 * np.maximum(1.0, np.abs(times)), side="left"), 0, len(starts) - 1
    )
    theta = np.clip((times - starts[j]) / lengths[j], 0.0, 1.0)
    return j.astype(np.int32), theta
