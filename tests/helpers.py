"""Test helpers: finite differences and small-n parameter sets."""

from __future__ import annotations

import numpy as np


def central_difference(f, x, h):
    """(f(x + h) - f(x - h)) / (2 h) for scalar x."""
    return (np.asarray(f(x + h)) - np.asarray(f(x - h))) / (2 * h)


def forward_difference(f, x, h):
    """Second-order one-sided difference (-3 f(x) + 4 f(x + h) - f(x + 2h)) / (2 h), for a derivative
    at the edge of a parameter's range (J2 at 0: a negative J2 is refused)."""
    return (-3 * np.asarray(f(x)) + 4 * np.asarray(f(x + h)) - np.asarray(f(x + 2 * h))) / (2 * h)


def richardson_difference(f, x, h):
    """Fourth-order central difference, for derivatives checked to ~1e-8."""
    return (8 * (f(x + h) - f(x - h)) - (f(x + 2 * h) - f(x - 2 * h))) / (12 * h)
