"""The solver tables of the simulators: the pure-JAX methods, or the same ones stepped by the native kernel.

:func:`choose_solvers` reads the simulators' ``native`` option (None: the
kernel when it builds; True: require it; False: pure JAX).
"""

from __future__ import annotations

from ..integrate.methods import METHODS, SOLVERS
from . import kernel as _native
from .contract import supports

__all__ = ["NATIVE_CLIMB_SOLVERS", "NATIVE_SOLVERS", "choose_solvers", "native_choice"]

# The same methods, each step computed by the native kernel of tether_jax.native.kernel
# (used when it builds; see simulate's ``native``).
NATIVE_SOLVERS = {name: _native.native_solver(method) for name, method in METHODS.items()}
# ... and those of the climb (tether plus climbers).
NATIVE_CLIMB_SOLVERS = {name: _native.native_climb_solver(method) for name, method in METHODS.items()}


def native_choice(native: bool | None, system, climbers=None, coupling=None) -> tuple[bool, str | None]:
    """(whether the native kernel steps, why not) for the ``native`` option of the simulators.

    None: the kernel when it is available and its contract
    (:func:`tether_jax.native.contract.supports`) carries ``system`` (and the
    climb's ``climbers`` and ``coupling``); else pure JAX, with the reason.
    True: require it (a ValueError naming the field or the build failure);
    False: pure JAX. ``system`` None: check the option and the build only.
    """
    if native not in (None, True, False):
        raise ValueError(f"native = {native!r} is invalid: valid values are None, True, False")
    if native is False:
        return False, "native = False"
    ok, why = (True, None) if system is None else supports(system, climbers, coupling)
    if not ok:
        if native:
            raise ValueError(f"native = True is invalid here: {why}; use native=None or False")
        return False, why
    if not _native.available():
        if native:
            raise ValueError(
                f"native = True, but the native kernel is unavailable: {_native.unavailable_reason()}"
            )
        return False, f"the native kernel is unavailable: {_native.unavailable_reason()}"
    return True, None


def choose_solvers(native: bool | None, system=None) -> tuple[dict, bool]:
    """(solver table, whether it is the native one) for the free tether's ``native`` option.

    None: the native kernel when it is available (and carries ``system``, if
    given); True: require it; False: pure JAX. See :func:`native_choice`.
    """
    use, _ = native_choice(native, system)
    return (NATIVE_SOLVERS if use else SOLVERS), use
