"""Input checks run in plain Python, before anything is traced or compiled.

Each check is skipped for traced values (inside ``jit``/``vmap``/``grad`` the
value is unknown); the public entry points validate concrete inputs first.
"""

from __future__ import annotations

import math

import jax
import numpy as np


def is_concrete(x) -> bool:
    """True when ``x`` holds a known value (not a tracer)."""
    return not isinstance(x, jax.core.Tracer)


def _as_float(name: str, value) -> float | None:
    if not is_concrete(value):
        return None
    arr = np.asarray(value)
    if arr.shape != ():
        raise ValueError(f"{name} must be a scalar, got an array of shape {arr.shape}")
    try:
        return float(arr)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a number") from None


def check_finite(name: str, value, unit: str = "") -> float | None:
    v = _as_float(name, value)
    if v is not None and not math.isfinite(v):
        raise ValueError(f"{name} = {v} is invalid: it must be a finite number{_u(unit)}")
    return v


def check_positive(name: str, value, unit: str = "") -> None:
    v = check_finite(name, value, unit)
    if v is not None and not v > 0:
        raise ValueError(f"{name} = {v} is invalid: valid range is (0, inf){_u(unit)}")


def check_nonnegative(name: str, value, unit: str = "") -> None:
    v = check_finite(name, value, unit)
    if v is not None and not v >= 0:
        raise ValueError(f"{name} = {v} is invalid: valid range is [0, inf){_u(unit)}")


def check_range(name: str, value, lo: float, hi: float, unit: str = "") -> None:
    """Closed range [lo, hi]; works elementwise on arrays (for sweeps)."""
    if not is_concrete(value):
        return
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} = {value!r} is not a number (valid range is [{lo}, {hi}]{_u(unit)})"
        ) from None
    bad = ~np.isfinite(arr) | (arr < lo) | (arr > hi)
    if np.any(bad):
        first = arr[bad].flat[0] if arr.ndim else float(arr)
        raise ValueError(f"{name} = {first} is invalid: valid range is [{lo}, {hi}]{_u(unit)}")


def check_int(name: str, value, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} = {value!r} is invalid: it must be an integer in [{lo}, {hi}]")
    if not lo <= value <= hi:
        raise ValueError(f"{name} = {value} is invalid: valid range is [{lo}, {hi}]")


def _u(unit: str) -> str:
    return f" ({unit})" if unit else ""


def positive_float(name: str, value, unit: str = "") -> float:
    """``value`` as a finite float > 0, or a ValueError naming ``name`` and the range."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a number") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} = {v} is invalid: valid range is (0, inf){_u(unit)}")
    return v


def count(name: str, value, lo: int, hi: int) -> int:
    """``value`` as an int in [lo, hi], or a ValueError naming ``name`` and the range."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise ValueError(f"{name} = {value!r} is invalid: it must be an integer in [{lo}, {hi}]")
    return int(value)
