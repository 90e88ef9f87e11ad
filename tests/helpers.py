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


def import_every_module() -> list:
    """Every tether_jax module, imported (the CLI's ``__main__`` aside): the modules as a list.

    conftest calls it once per worker, so that no module is first imported while a test has
    monkeypatched a function it binds at import (``from ..equilibrium.uniform import
    solve_equilibrium``): such a module would keep the stand-in for the rest of the worker (a
    clean-clone CI run failed test_reproduce that way, after test_cli_outputs' ``no_work``)."""
    import importlib
    import pkgutil

    import tether_jax

    names = [m.name for m in pkgutil.walk_packages(tether_jax.__path__, "tether_jax.")]
    return [importlib.import_module(n) for n in names if not n.endswith("__main__")]


def patch_everywhere(monkeypatch, module, name: str, replacement) -> int:
    """``module.name`` replaced, and every tether_jax module's own binding of the same object (the
    ``from ... import name`` ones, which patching ``module`` alone leaves calling the real one):
    the number of bindings replaced. ``monkeypatch`` undoes them all after the test."""
    real = getattr(module, name)
    count = 0
    for mod in [module, *import_every_module()]:
        if getattr(mod, name, None) is real:
            monkeypatch.setattr(mod, name, replacement)
            count += 1
    return count
