"""The solver tables of the simulators: the pure-JAX methods, or the same ones stepped by the native kernel.

:func:`choose_solvers` reads the simulators' ``native`` option (None: the
kernel when it builds; True: require it; False: pure JAX).
"""

from __future__ import annotations

from ..integrate.methods import METHODS, SOLVERS
from . import kernel as _native

__all__ = ["NATIVE_CLIMB_SOLVERS", "NATIVE_SOLVERS", "choose_solvers"]

# The same methods, each step computed by the native kernel of tether_jax.native.kernel
# (used when it builds; see simulate's ``native``).
NATIVE_SOLVERS = {name: _native.native_solver(method) for name, method in METHODS.items()}
# ... and those of the climb (tether plus climbers).
NATIVE_CLIMB_SOLVERS = {name: _native.native_climb_solver(method) for name, method in METHODS.items()}


def choose_solvers(native: bool | None) -> tuple[dict, bool]:
    """(solver table, whether it is the native one) for the ``native`` option of the simulators.

    None: the native kernel when it is available; True: require it; False: pure JAX.
    """
    if native not in (None, True, False):
        raise ValueError(f"native = {native!r} is invalid: valid values are None, True, False")
    if native is None:
        native = _native.available()
    elif native and not _native.available():
        raise ValueError(
            f"native = True, but the native kernel is unavailable: {_native.unavailable_reason()}"
        )
    return (NATIVE_SOLVERS if native else SOLVERS), native
