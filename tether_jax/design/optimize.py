"""What the design studies share: SciPy's constrained minimisers fed with JAX values and derivatives.

No optimiser is written here: :func:`minimize` calls ``scipy.optimize.minimize``
(SLSQP) and only caches each point's value and derivative, so that the
objective, the constraints and their Jacobians come from one JAX evaluation.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import scipy.optimize

__all__ = ["Evaluations", "evaluation_bar", "minimize"]


def evaluation_bar(total: int, desc: str, progress: bool | None = None):
    """A progress bar over a design's evaluations (each a climb and its gradient: minutes at full size).

    ``progress`` None: shown when stderr is a terminal (as the chunked runs' bars). Update it with
    ``bar.update(1)`` and ``bar.set_postfix(...)`` per evaluation; close it at the end."""
    from tqdm.auto import tqdm

    if progress is None:
        progress = sys.stderr.isatty()
    return tqdm(total=total, disable=not progress, unit="eval", desc=desc)


class Evaluations:
    """Caches ``fn(x) -> (objective, gradient, constraints, constraint Jacobian)`` by the point ``x``.

    ``fn`` returns NumPy-convertible values; ``count`` is the number of distinct points evaluated.
    """

    def __init__(self, fn):
        self._fn = fn
        self._x = None
        self._out = None
        self.count = 0

    def _at(self, x):
        if self._x is None or not np.array_equal(x, self._x):
            out = self._fn(np.asarray(x, dtype=float))
            self._out = tuple(np.asarray(v, dtype=float) for v in out)
            self._x = np.array(x, dtype=float)
            self.count += 1
        return self._out

    def objective(self, x):
        return float(self._at(x)[0])

    def gradient(self, x):
        return self._at(x)[1]

    def constraints(self, x):
        return self._at(x)[2]

    def jacobian(self, x):
        return self._at(x)[3]


def minimize(fn, x0, *, kind: str, bounds, max_iterations: int, tol: float) -> dict:
    """SLSQP on ``fn`` (see :class:`Evaluations`) with constraints of ``kind`` ('ineq': c >= 0, 'eq', or None).

    Returns x, iterations, evaluations, success, message and wall_s. A
    non-finite objective or constraint at a trial point stops the run with
    that message (never a silent NaN design).
    """
    ev = Evaluations(fn)
    start = time.perf_counter()

    def checked(x):
        out = ev._at(x)
        if not all(np.all(np.isfinite(v)) for v in out):
            raise FloatingPointError(f"the objective or a constraint is not finite at x = {np.asarray(x)!r}")
        return out

    cons = dict(type=kind, fun=lambda x: checked(x)[2], jac=lambda x: checked(x)[3])
    res = scipy.optimize.minimize(
        lambda x: float(checked(x)[0]),
        np.asarray(x0, dtype=float),
        jac=lambda x: checked(x)[1],
        method="SLSQP",
        bounds=bounds,
        constraints=[cons] if kind is not None else [],
        options=dict(maxiter=max_iterations, ftol=tol),
    )
    return dict(
        x=np.asarray(res.x),
        iterations=int(res.nit),
        evaluations=int(ev.count),
        success=bool(res.success),
        message=str(res.message),
        wall_s=time.perf_counter() - start,
    )
