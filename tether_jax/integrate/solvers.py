"""Explicit Runge-Kutta solvers for diffrax with their stages unrolled at trace time.

diffrax's explicit RK step runs its stages in a loop over a (stages, state)
buffer: general (it handles every tableau, implicit stages, pytrees and
reverse-mode checkpointing), but on this CPU each Dopri8 step of the 6006-wide
tether state spends about 200 us moving that buffer, as much as eight
vector-field evaluations. The solvers here take the same Butcher tableaus and
interpolations and write each stage as one fused linear combination of the
previous ones, so a step costs little beyond its vector-field evaluations
(docs/simulation.md has the measurements).

They are diffrax solvers: :func:`diffrax.diffeqsolve` drives them with its step
size controllers, ``SaveAt``, events and forward-mode differentiation. They
assume an ODE term (``diffrax.ODETerm``) on an array state, which is what the
simulator passes (one flat vector). The arithmetic is the tableau's: results
agree with diffrax's solvers to round-off (the sums are taken in another
order), checked in the tests.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import diffrax
import jax
import jax.numpy as jnp

__all__ = [
    "UnrolledDopri5",
    "UnrolledDopri8",
    "UnrolledTsit5",
    "finite_result",
    "result_if_finite",
    "rk_stages",
    "solver_class",
    "unrolled",
]


def _fusion_barrier(x, h):
    """``x``, materialised: XLA may not fuse its producers into its consumers.

    Each stage's state feeds the vector field at several shifted indices (the
    chain's neighbours); fused, XLA would recompute the whole stage combination
    at every use, and the cost grows with each stage. A conditional is a fusion
    boundary that XLA's CPU compiler keeps (``lax.optimization_barrier`` is
    removed there). The branch taken is always the identity unless the step is NaN,
    in which case the stage is NaN either way.
    """
    return jax.lax.cond(jnp.isnan(h), lambda x: jnp.full_like(x, jnp.nan), lambda x: x, x)


def finite_result(y) -> diffrax.RESULTS:
    """successful if every entry of ``y`` is finite, else ``RESULTS.nonfinite``.

    diffrax applies a step's result only when the step is accepted: an adaptive
    solve rejects a non-finite candidate (its error estimate is non-finite) and
    retries smaller, while an accepted non-finite state (a constant step) ends
    the solve there. This does what a ``diffrax.Event`` on non-finite states
    does, without the event machinery's cost per step (about 20 us at
    n = 1000, measured). ``0 * y`` summed is 0 when y is finite and NaN when it
    is not; a dot product is far cheaper here than ``jnp.all(jnp.isfinite(y))``.
    """
    return result_if_finite(jnp.isfinite(jnp.dot(y, jnp.zeros_like(y))))


def result_if_finite(finite) -> diffrax.RESULTS:
    """successful where ``finite`` (a boolean scalar), else ``RESULTS.nonfinite``."""
    return diffrax.RESULTS.where(finite, diffrax.RESULTS.successful, diffrax.RESULTS.nonfinite)


def _combination(coefficients, ks):
    """sum_j a_j k_j over the nonzero coefficients (None if there are none)."""
    out = None
    for a, k in zip(coefficients, ks, strict=True):
        a = float(a)
        if a != 0.0:
            term = a * k
            out = term if out is None else out + term
    return out


def _tuple_interpolation(
    base: type[diffrax.AbstractLocalInterpolation],
) -> type[diffrax.AbstractLocalInterpolation]:
    """``base``'s dense output, fed the stages as a tuple instead of a stacked array.

    A stacked (stages, state) array would be built every step (XLA hoists it out
    of the save loop). Every RK interpolation is linear in (y0, y1, k_1..k_s), so
    its coefficients at time t are ``base`` evaluated on unit vectors, a small
    (s + 2)-wide evaluation, and the output is one fused combination of the stages.
    """

    class _Interpolation(diffrax.AbstractLocalInterpolation):
        t0: object
        t1: object
        y0: object
        y1: object
        k: tuple

        def __init__(self, *, t0, t1, y0, y1, k):
            self.t0, self.t1, self.y0, self.y1, self.k = t0, t1, y0, y1, tuple(k)

        def evaluate(self, t0, t1=None, left=True):
            del left
            if t1 is not None:
                return self.evaluate(t1) - self.evaluate(t0)
            width = len(self.k) + 2
            eye = jnp.eye(width, dtype=jnp.result_type(self.y0))
            unit = base(t0=self.t0, t1=self.t1, y0=eye[0], y1=eye[1], k=eye[2:])
            c = unit.evaluate(t0)
            out = c[0] * self.y0 + c[1] * self.y1
            for i, k in enumerate(self.k):
                out = out + c[i + 2] * k
            return out

    _Interpolation.__name__ = f"Tuple{base.__name__}"
    _Interpolation.__qualname__ = _Interpolation.__name__
    return _Interpolation


def rk_stages(tab: diffrax.ButcherTableau, vf, t0, y0, f0, h, args):
    """One explicit RK step of ``tab`` from ``y0`` with ``f0 = vf(t0, y0, args)`` given.

    Returns ``(y1, y_error, ks, f_last)`` with ``ks[i] = h f(stage i)`` (a list) and
    ``f_last`` the last stage's derivative (the next step's first under FSAL).
    """
    ks = [f0 * h]
    yi, fi = y0, f0
    for ci, ai in zip(tab.c, tab.a_lower, strict=True):
        increment = _combination(ai, ks)
        yi = y0 if increment is None else _fusion_barrier(y0 + increment, h)
        fi = vf(t0 + float(ci) * h, yi, args)
        ks.append(fi * h)
    y1 = yi if tab.ssal else y0 + _combination(tab.b_sol, ks)
    y_error = _combination(tab.b_error, ks)
    if y_error is None:  # a tableau without an embedded method (constant steps only)
        y_error = jnp.zeros_like(y0)
    return y1, y_error, ks, fi


class UnrolledERK(diffrax.AbstractERK):
    """An explicit RK step written stage by stage (ODE term, array state)."""

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        tab = self.tableau
        h = t1 - t0
        if tab.fsal:
            first_step, f0 = solver_state
            f0 = jax.lax.cond(first_step | made_jump, lambda: terms.vf(t0, y0, args), lambda: f0)
        else:
            f0 = terms.vf(t0, y0, args)
        y1, y_error, ks, f_last = rk_stages(tab, terms.vf, t0, y0, f0, h, args)
        dense_info = dict(y0=y0, y1=y1, k=tuple(ks))
        # FSAL: the last stage is f(t1, y1), the next step's first.
        new_state = (jnp.array(False), f_last) if tab.fsal else None
        return y1, y_error, dense_info, new_state, finite_result(y1)


def solver_class(
    step_base: type[diffrax.AbstractERK],
    solver_cls: type[diffrax.AbstractERK],
    interpolation,
    name: str,
    doc: str,
) -> type[diffrax.AbstractERK]:
    """A ``step_base`` subclass with ``solver_cls``'s tableau and order and the given interpolation."""
    order = solver_cls().order(None)

    class _Solver(step_base):
        tableau: ClassVar[diffrax.ButcherTableau] = solver_cls.tableau
        interpolation_cls: ClassVar[Callable[..., diffrax.AbstractLocalInterpolation]] = interpolation

        def order(self, terms):
            del terms
            return order

    _Solver.__name__ = _Solver.__qualname__ = name
    _Solver.__doc__ = doc
    return _Solver


def unrolled(solver_cls: type[diffrax.AbstractERK], name: str | None = None) -> type[diffrax.AbstractERK]:
    """The unrolled version of an explicit diffrax RK solver class (same tableau, order, interpolation)."""
    return solver_class(
        UnrolledERK,
        solver_cls,
        _tuple_interpolation(solver_cls.interpolation_cls),
        name or f"Unrolled{solver_cls.__name__}",
        f"{solver_cls.__name__} with its stages unrolled (see :mod:`tether_jax.integrate.solvers`).",
    )


UnrolledDopri8 = unrolled(diffrax.Dopri8, "UnrolledDopri8")
UnrolledTsit5 = unrolled(diffrax.Tsit5, "UnrolledTsit5")
UnrolledDopri5 = unrolled(diffrax.Dopri5, "UnrolledDopri5")
