"""Test helpers: finite differences and small-n parameter sets."""

from __future__ import annotations

import numpy as np


def central_difference(f, x, h):
    """(f(x + h) - f(x - h)) / (2 h) for scalar x."""
    return (np.asarray(f(x + h)) - np.asarray(f(x - h))) / (2 * h)


def richardson_difference(f, x, h):
    """Fourth-order central difference, for derivatives checked to ~1e-8."""
    return (8 * (f(x + h) - f(x - h)) - (f(x + 2 * h) - f(x - 2 * h))) / (12 * h)
