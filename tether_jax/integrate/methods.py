"""The time integrators the simulators choose from, by name.

Every method is a diffrax explicit Runge-Kutta solver with its stages unrolled
(:mod:`tether_jax.integrate.solvers`: diffrax's tableaus and interpolations, less
per-step overhead), (the same methods stepped by the native kernel: :mod:`tether_jax.native.dispatch`). ``rk4_fixed`` is the paper's scheme: classical RK4
at a constant step.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import diffrax
import numpy as np

from .solvers import UnrolledDopri5, UnrolledDopri8, UnrolledTsit5, unrolled

__all__ = ["METHODS", "RK4", "SOLVERS", "rhs_evaluations"]

_rk4_tableau = diffrax.ButcherTableau(
    a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
    b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    # No embedded method: RK4 is used with a constant step only.
    b_error=np.array([0.0, 0.0, 0.0, 0.0]),
    c=np.array([0.5, 0.5, 1.0]),
)


class RK4(diffrax.AbstractERK):
    """The classical 4th-order Runge-Kutta method (constant step only), the paper's scheme."""

    tableau: ClassVar[diffrax.ButcherTableau] = _rk4_tableau
    interpolation_cls: ClassVar[Callable[..., diffrax.ThirdOrderHermitePolynomialInterpolation]] = (
        diffrax.ThirdOrderHermitePolynomialInterpolation.from_k
    )

    def order(self, terms):
        del terms
        return 4


# The methods, by name: diffrax's tableaus and interpolations (RK4: the class above).
METHODS = {"tsit5": diffrax.Tsit5, "dopri5": diffrax.Dopri5, "dopri8": diffrax.Dopri8, "rk4_fixed": RK4}

# Each solver's stages are unrolled (tether_jax.integrate.solvers): the same tableaus and
# interpolations as diffrax's classes, at a fraction of the per-step overhead.
SOLVERS = {
    "tsit5": UnrolledTsit5,
    "dopri5": UnrolledDopri5,
    "dopri8": UnrolledDopri8,
    "rk4_fixed": unrolled(RK4, "UnrolledRK4"),
}

def rhs_evaluations(solver: str, steps: int, *, automatic_dt0: bool) -> int:
    """Vector-field evaluations of an explicit RK solve with ``steps`` steps (accepted + rejected).

    Counted from the tableau: s stages per step, one fewer when the last stage
    is reused (FSAL, whose first evaluation is made once at the start).
    diffrax's automatic first step adds none (checked by a direct count in
    the tests); ``automatic_dt0`` is kept so the count can change with it.
    """
    del automatic_dt0
    tab = SOLVERS[solver].tableau
    stages = len(tab.c) + 1
    fsal = 1 if tab.fsal else 0
    return steps * (stages - fsal) + fsal
