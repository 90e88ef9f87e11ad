"""The map of a suppression design's variables x to its means (:mod:`tether_jax.design.suppression`).

x = 0 is "no suppression" for every means, and every bound holds by
construction (the parametrisation, not the optimiser, keeps them): see
:mod:`tether_jax.design.suppression` for the maps of the profile, the anchor
and the dampers. Here: :func:`design_at` (x to the climber and the
``Suppression``), the anchor's grid basis and its scaling, the dampers' springs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..physics.anchor import AnchorMotion
from ..physics.suppression import Suppression

if TYPE_CHECKING:
    from .suppression import SuppressionSetup

__all__ = ["anchor_basis", "damper_springs", "design_at"]

#: the margin on D_max and V_max of the anchor's grid (the grid's maximum is not the function's)
_GRID_MARGIN = 0.99
#: points of the anchor's design grid over its window
_GRID_POINTS = 1201


def _split(x, setup: SuppressionSetup) -> dict:
    out, i = {}, 0
    for name, size in zip(setup.means, setup.sizes, strict=True):
        out[name] = x[i : i + size]
        i += size
    return out


def _anchor_coefficients(z, setup: SuppressionSetup, window):
    """The anchor's (4, K) coefficients (m) from its raw z: scaled so that its grid extremes are < D', V'."""
    b = setup.bounds
    k = z.shape[0] // 4
    c = b.max_anchor_offset * jnp.reshape(z, (2, 2 * k))  # east (sine, cosine), north (sine, cosine)
    e, n = setup.basis @ c[0], setup.basis @ c[1]
    speed = jnp.sqrt((setup.rate_basis @ c[0]) ** 2 + (setup.rate_basis @ c[1]) ** 2 + 1e-30) / window
    d_lim, v_lim = _GRID_MARGIN * b.max_anchor_offset, _GRID_MARGIN * b.max_anchor_speed
    r = jnp.maximum(jnp.maximum(jnp.max(jnp.abs(e)), jnp.max(jnp.abs(n))) / d_lim, jnp.max(speed) / v_lim)
    small = r < 1e-6
    safe = jnp.where(small, 1.0, r)
    scale = jnp.where(small, 1.0 - r**2 / 3.0, jnp.tanh(safe) / safe)
    return jnp.reshape(c * scale, (4, k))


def design_at(x, setup: SuppressionSetup):
    """(climber, suppression) of design x."""
    b, parts = setup.bounds, _split(x, setup)
    climber, dampers, anchor = setup.climber, None, None
    if "profile" in parts:
        p = parts["profile"]
        k = (p.shape[0] - 1) // 2
        leaves = (b.profile_coefficient * p[:k], b.profile_coefficient * p[k : 2 * k], b.max_trip_increase * p[-1])
        climber = eqx.tree_at(lambda c: (c.profile.sine, c.profile.cosine, c.profile.stretch), climber, leaves)
    sup = setup.suppression
    if "anchor" in parts:
        window = climber.profile.end_time  # the platform rests from the arrival on
        c = _anchor_coefficients(parts["anchor"], setup, window)
        anchor = eqx.tree_at(
            lambda m: (m.east_sine, m.east_cosine, m.north_sine, m.north_cosine, m.end_time),
            sup.anchor_motion,
            (c[0], c[1], c[2], c[3], window),
        )
    if "dampers" in parts:
        xd = parts["dampers"]
        c = (b.max_damper_mass / b.mass_per_coefficient) * xd / (1.0 + jnp.sum(xd))
        coefficients = jnp.zeros_like(sup.dampers.coefficients).at[jnp.asarray(setup.springs)].set(c)
        dampers = eqx.tree_at(lambda d: d.coefficients, sup.dampers, coefficients)
    supp = None if sup is None else Suppression(dampers=dampers, anchor_motion=anchor)
    return climber, supp


def damper_springs(positions, geo_radius: float) -> tuple:
    """The dampers' springs (0-based): spring 0 (anchor), the one holding the GEO radius, the last."""
    r = np.linalg.norm(np.asarray(positions), axis=1)
    n = r.shape[0]
    geo = int(np.clip(np.searchsorted(r, geo_radius), 1, n - 1))  # node geo is the first above r_GEO
    return tuple(sorted({0, geo, n - 1}))


def anchor_basis(k: int):
    """(G, 2K) offsets e(u) per metre of each (sine, cosine) coefficient and their d/du, u in [0, 1]."""
    u = jnp.linspace(0.0, 1.0, _GRID_POINTS)
    cols, rates = [], []
    for j in range(2 * k):
        unit = jnp.zeros(2 * k).at[j].set(1.0)
        m = AnchorMotion(unit[:k], unit[k:], jnp.zeros(k), jnp.zeros(k), end_time=1e6)  # 1 m over 1e6 s
        (e, _), (de, _) = jax.vmap(m.offsets_and_rates)(1e6 * u)
        cols.append(e)
        rates.append(1e6 * de)
    return jnp.stack(cols, axis=1), jnp.stack(rates, axis=1)
