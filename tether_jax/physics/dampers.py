"""Harvesting dampers on chosen springs (MODEL.md 10; off by default).

A damper of coefficient c_j >= 0 (N s/m) on spring j adds to the spring's
Kelvin-Voigt term, only while the spring is taut,

    D_j += c_j (d_j' . d_j/|d_j|) d_j/|d_j|,

which is minus the gradient, with respect to d_j', of the Rayleigh
dissipation function R_j = c_j (d_j' . d_j/|d_j|)^2 / 2. It dissipates the
power P_j = c_j (d_j' . d_j/|d_j|)^2 = 2 R_j; the patches harvest
eta_h sum_j P_j of it (eta_h = 0.5 by default, :data:`DEFAULT_EFFICIENCY`).
The patches weigh mu_d c_j (kg), shared equally by the two nodes of spring j
(the anchor's half of spring 1 is carried by the ground).

The mass per unit damping coefficient mu_d has units of seconds
(kg / (N s/m)). No piezoelectric-patch data for a tether exist; the default
:data:`DEFAULT_MASS_PER_COEFFICIENT` = 1e-3 s is the order of a commercial
hydraulic damper (a car's shock absorber: c ~ 1e3-3e3 N s/m at 1-3 kg).
It is an assumption to be varied: a design must show its answers'
sensitivity to it.

The damper's dissipated work rides on the climb state as
``ClimbState.damper_work`` (the work the dampers do on the tether, <= 0), so
the Jacobi balance of the climb closes with it; the harvested energy is
``-efficiency * damper_work`` (:func:`harvested_energy`). With
``TetherSystem.dampers = None`` (the default) nothing here is evaluated.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._base.validate import check_range, is_concrete

__all__ = [
    "DEFAULT_EFFICIENCY",
    "DEFAULT_MASS_PER_COEFFICIENT",
    "Dampers",
    "damper_power",
    "harvested_energy",
    "spring_damping",
    "with_dampers",
]

#: eta_h, the harvested fraction of the dissipated power (MODEL.md 10).
DEFAULT_EFFICIENCY = 0.5
#: mu_d, the patches' mass per unit damping coefficient (kg per N s/m = s); see the module docstring.
DEFAULT_MASS_PER_COEFFICIENT = 1e-3


class Dampers(eqx.Module):
    """Damping coefficients c_j on the N springs (zero where there is none), eta_h and mu_d.

    Attributes:
        coefficients: (N,) c_j >= 0 (N s/m), spring j joining node j-1 to node j
            (0-based; spring 0 joins the anchor to node 0). Dynamic leaves: a
            gradient can move them.
        efficiency: eta_h in [0, 1], the harvested fraction of the dissipated power.
        mass_per_coefficient: mu_d >= 0 (s): the patches' mass is mu_d c_j (kg).
    """

    coefficients: Float[Array, " N"] = eqx.field(converter=lambda x: jnp.asarray(x, jnp.float64))
    efficiency: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=DEFAULT_EFFICIENCY)
    mass_per_coefficient: Float[Array, ""] = eqx.field(
        converter=jnp.asarray, default=DEFAULT_MASS_PER_COEFFICIENT
    )

    def __check_init__(self):
        if jnp.ndim(self.coefficients) != 1:
            raise ValueError(
                f"Dampers.coefficients must be 1-D (one per spring), got shape {jnp.shape(self.coefficients)}"
            )
        check_range("Dampers.coefficients", self.coefficients, 0.0, np.inf, "N s/m")
        check_range("Dampers.efficiency", self.efficiency, 0.0, 1.0)
        check_range("Dampers.mass_per_coefficient", self.mass_per_coefficient, 0.0, np.inf, "s")

    @classmethod
    def on(cls, n_springs: int, springs, coefficients, **kwargs) -> Dampers:
        """Dampers of ``coefficients`` (N s/m, one or one per spring) on the 0-based ``springs`` of ``n_springs``."""
        idx = np.atleast_1d(np.asarray(springs))
        if idx.size and (idx.dtype.kind not in "iu" or idx.min() < 0 or idx.max() >= n_springs):
            raise ValueError(
                f"Dampers springs = {idx.tolist()} is invalid: valid indices are integers in [0, {n_springs - 1}]"
            )
        c = (
            jnp.zeros(n_springs)
            .at[jnp.asarray(idx)]
            .set(jnp.broadcast_to(jnp.asarray(coefficients), idx.shape))
        )
        return cls(c, **kwargs)

    def node_masses(self) -> Float[Array, " N"]:
        """(N,) the patches' mass on each moving node (kg): half of mu_d c_j on each end of spring j."""
        half = 0.5 * self.mass_per_coefficient * self.coefficients
        # Node i carries half of spring i (below it) and half of spring i + 1 (above it).
        return half + jnp.concatenate([half[1:], jnp.zeros(1, half.dtype)])

    @property
    def total_mass(self) -> Float[Array, ""]:
        """sum_j mu_d c_j (kg), the anchor's share included."""
        return self.mass_per_coefficient * jnp.sum(self.coefficients)


def with_dampers(system, dampers: Dampers):
    """``system`` (a TetherSystem) with ``dampers`` on it and their mass added to its nodes.

    The reference configuration is not re-solved: with mass added, the old
    equilibrium is no longer one (the extra weight sags the tether), which a
    design that adds much mass must account for.
    """
    if not isinstance(dampers, Dampers):
        raise ValueError(f"dampers must be a Dampers, got {type(dampers).__name__}")
    n = system.masses.shape[0]
    if dampers.coefficients.shape != (n,):
        raise ValueError(
            f"Dampers.coefficients has shape {dampers.coefficients.shape}: this tether has {n} springs, "
            f"so the valid shape is ({n},)"
        )
    if is_concrete(dampers.coefficients) and system.dampers is not None:
        raise ValueError("this TetherSystem already has dampers: add them once")
    return eqx.tree_at(
        lambda s: (s.masses, s.dampers),
        system,
        (system.masses + dampers.node_masses(), dampers),
        is_leaf=lambda x: x is None,
    )


def spring_damping(system) -> Float[Array, " N"]:
    """The springs' damping coefficients (N s/m): Kelvin-Voigt C_j, plus c_j where there are dampers."""
    if system.dampers is None:
        return system.damping
    return system.damping + system.dampers.coefficients


def damper_power(dampers: Dampers, rate, taut) -> Float[Array, ""]:
    """-sum_j c_j (d_j' . d_j/|d_j|)^2 over the taut springs (W): the dampers' power on the tether (<= 0).

    ``rate``: (N,) d_j' . d_j/|d_j| (m/s); ``taut``: (N,) |d_j| >= L_j.
    """
    return -jnp.sum(jnp.where(taut, dampers.coefficients * rate**2, 0.0))


def harvested_energy(dampers: Dampers, damper_work) -> Float[Array, "..."]:
    """eta_h times the dissipated energy (J), from the integrated ``damper_work`` (<= 0)."""
    return -dampers.efficiency * jnp.asarray(damper_work)
