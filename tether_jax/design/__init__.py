"""Gradient-based design studies (issue 12): one entry point per study, each returning a JSON-able dict.

* :func:`design_taper` (:mod:`tether_jax.design.taper`): the areas that minimise
  tether + counterweight mass under a stress limit, optionally with a parked climber;
* :func:`design_period` (:mod:`tether_jax.design.period`): the length and design
  stress that place the fundamental period at a target for the least mass, and
  which modes a design can move;
* :func:`design_climb` (:mod:`tether_jax.design.climb`): a speed profile that cuts
  the counterweight's residual oscillation (imported on first use).

Every result holds objective_initial, objective_final, objective_resolved (the
objective recomputed from scratch at the optimum), constraints, iterations,
wall_s and the design. The optimisers are SciPy's, fed with JAX derivatives.
"""

from __future__ import annotations

import importlib

from .period import FORCING_PERIODS_H, design_period
from .taper import design_taper

__all__ = ["FORCING_PERIODS_H", "design_climb", "design_period", "design_taper"]


def _climb_module():
    try:
        return importlib.import_module("tether_jax.design.climb")
    except ModuleNotFoundError as exc:
        if exc.name != "tether_jax.design.climb":
            raise
        raise NotImplementedError(
            "design_climb needs tether_jax/design/climb.py (the climb design study, issue 12 part A), "
            "which this installation does not have"
        ) from None


def design_climb(*args, **kwargs) -> dict:
    """The climb design study: ``design_climb(n_segments=..., latitude=30.0, ...) -> dict``.

    Defined in :mod:`tether_jax.design.climb`; raises NotImplementedError if that module is absent.
    """
    return _climb_module().design_climb(*args, **kwargs)
