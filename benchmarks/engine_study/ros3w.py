"""An order-3 Rosenbrock-W climb step (ROS34PW2) on rosw.py's frozen structured W.

Method: ROS34PW2 of J. Rang and L. Angermann, "New Rosenbrock W-methods of order 3 for partial
differential algebraic equations of index 1", BIT Numer. Math. 45 (2005) 761-787: 4 stages, order 3
for ANY matrix in W (a W-method), embedded order 2, stiffly accurate (b = the last row of alpha + Gamma).
Coefficients (alpha, Gamma, b, b_hat in the classical form
(I - h gamma A) k_i = h f(y + sum_j alpha_ij k_j) + h A sum_{j<i} gamma_ij k_j, y1 = y + sum b_i k_i)
as tabulated, with the paper as source, in DUNE-PDELab's / the LIRK check script's ROS34PW2 entry
(16-17 digits); the order conditions are checked numerically in test_engine_study.py (-k ros3).

Used here in the transformed form (Hairer-Wanner IV.7, no product with A): with u_i = sum_j gamma_ij k_j
and kappa_i = u_i / h,

    W kappa_i = gamma f(t + c_i h, y + h sum_j a_ij kappa_j) + gamma sum_{j<i} C_ij kappa_j,
    y1 = y + h sum_j m_j kappa_j,   y1_hat = y + h sum_j m_hat_j kappa_j,   W = I - gamma h0 A,

a = alpha Gamma^-1, C = diag(1/gamma) - Gamma^-1, m = b Gamma^-1, c_i = sum_j alpha_ij. The time
derivative f_t is left out of the stages (the autonomised system's Jacobian column replaced by 0: a
W-method keeps its order for any approximation of the Jacobian, that one included).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import rosw

GAMMA = 0.43586652150845900
_ALPHA = np.array(
    [
        [0.0, 0.0, 0.0, 0.0],
        [0.87173304301691801, 0.0, 0.0, 0.0],
        [0.84457060015369423, -0.11299064236484185, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ]
)
_GAMMA_M = np.array(
    [
        [GAMMA, 0.0, 0.0, 0.0],
        [-0.87173304301691801, GAMMA, 0.0, 0.0],
        [-0.90338057013044082, 0.054180672388095326, GAMMA, 0.0],
        [0.24212380706095346, -1.2232505839045147, 0.54526025533510214, GAMMA],
    ]
)
_B = np.array([0.24212380706095346, -1.2232505839045147, 1.54526025533510214, GAMMA])
_B_HAT = np.array([0.37810903145819369, -0.096042292212423178, 0.5, 0.21793326075422950])

_GI = np.linalg.inv(_GAMMA_M)


def _clean(x):
    return np.where(np.abs(x) < 1e-13, 0.0, x)  # the exact zeros (lower-triangular products), not round-off


A = _clean(_ALPHA @ _GI)  # stage arguments in kappa
C = _clean(np.diag(1.0 / np.diag(_GAMMA_M)) - _GI)  # strictly lower: stage couplings in kappa
M = _B @ _GI
M_HAT = _B_HAT @ _GI
CS = _ALPHA.sum(axis=1)  # stage times
S = 4


def _lin(coef, ks):
    """sum_j coef[j] ks[j] over the nonzero coefficients (pytrees)."""
    out = None
    for c, k in zip(coef, ks, strict=False):
        if c == 0.0:
            continue
        term = jax.tree_util.tree_map(lambda x, c=c: c * x, k)
        out = term if out is None else jax.tree_util.tree_map(jnp.add, out, term)
    return out


def ros3_step(f, solve, t, h, y, clamp=0.0):
    """One ROS34PW2 step: (y1, y1 - y1_hat). ``f(t, y)``, ``solve(r) = W^-1 r`` on a pytree state y.

    Stage times are kept inside [t + clamp h, t + (1 - clamp) h] (the climb's contact law switches at
    the step's ends)."""
    add = lambda a, b: jax.tree_util.tree_map(jnp.add, a, b)  # noqa: E731
    scale = lambda c, a: jax.tree_util.tree_map(lambda x: c * x, a)  # noqa: E731
    ks = []
    for i in range(S):
        yi = y if i == 0 or not np.any(A[i, :i]) else add(y, scale(h, _lin(A[i, :i], ks)))
        ci = min(max(CS[i], clamp), 1.0 - clamp)
        r = scale(GAMMA, f(t + ci * h, yi))
        if i > 0 and np.any(C[i, :i]):
            r = add(r, scale(GAMMA, _lin(C[i, :i], ks)))
        ks.append(solve(r))
    y1 = add(y, scale(h, _lin(M, ks)))
    err = scale(h, _lin(M - M_HAT, ks))
    return y1, err


class Ros34pw2:
    """ROS34PW2 as a rosw.run stepper; err = the embedded estimate's largest tether displacement (m)."""

    name = "ros34pw2-w"
    gamma = GAMMA

    @staticmethod
    def step(f, solve, t, h, yt, z):
        (yt1, z1), (et, _) = ros3_step(
            lambda tt, y: f(tt, *y), lambda r: solve(*r), t, h, (yt, z), clamp=1e-9
        )
        return yt1, z1, jnp.max(jnp.abs(et[:, :3]))


def run(params, eq, climber, residual_time, dt, ramp_dt=None, **kw):
    """rosw.run with ROS34PW2 (the same frozen W = I - gamma h0 A, h0 = dt, and border)."""
    return rosw.run(params, eq, climber, residual_time, dt, ramp_dt=ramp_dt, method=Ros34pw2, **kw)
