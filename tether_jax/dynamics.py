"""The vector field of the free tether (MODEL.md section 3).

One function, :func:`vector_field`, serves the simulator, the modal analysis
and the gradients. The elevator (a later extension) adds its forces to
:func:`tether_forces` without touching this file's equations.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from . import forces
from .constants import Earth


class TetherState(eqx.Module):
    """Positions and velocities of the N = n + 1 moving nodes in the rotating frame.

    Node ``N - 1`` is the counterweight. Units: m and m/s.
    """

    positions: Float[Array, "N 3"]
    velocities: Float[Array, "N 3"]


class TetherSystem(eqx.Module):
    """Everything the vector field needs: masses, springs, anchor, frame.

    Spring j (0-based index j) joins node j-1 to node j; node -1 is the anchor.
    """

    anchor: Float[Array, "3"]
    masses: Float[Array, " N"]
    stiffness: Float[Array, " N"]
    rest_lengths: Float[Array, " N"]
    damping: Float[Array, " N"]
    earth: Earth

    @property
    def n_nodes(self) -> int:
        return self.masses.shape[0]


def tether_forces(
    system: TetherSystem, positions: Float[Array, "N 3"], velocities: Float[Array, "N 3"]
) -> Float[Array, "N 3"]:
    """Spring, damping and gravity forces on every node (N), no frame terms (eq. 5)."""
    d = forces.chain_differences(system.anchor, positions)
    # The anchor is fixed in the rotating frame: its velocity is zero.
    d_dot = forces.chain_differences(jnp.zeros(3, positions.dtype), velocities)
    f_spring = forces.spring_forces(d, d_dot, system.stiffness, system.rest_lengths, system.damping)
    f_grav = system.masses[:, None] * forces.gravity(positions, system.earth)
    return forces.net_spring_force(f_spring) + f_grav


def accelerations(
    system: TetherSystem, positions: Float[Array, "N 3"], velocities: Float[Array, "N 3"]
) -> Float[Array, "N 3"]:
    """r'' in the rotating frame: F/m - 2 omega x r' - omega x (omega x r) (eq. 4, 5)."""
    f = tether_forces(system, positions, velocities)
    return (
        f / system.masses[:, None]
        + forces.coriolis(velocities, system.earth)
        + forces.centrifugal(positions, system.earth)
    )


def vector_field(t, state: TetherState, system: TetherSystem) -> TetherState:
    """First-order vector field x' = f(x) (diffrax signature ``(t, y, args)``)."""
    del t
    return TetherState(state.velocities, accelerations(system, state.positions, state.velocities))


def static_residual(system: TetherSystem, positions: Float[Array, "N 3"]) -> Float[Array, "N 3"]:
    """Net force on each node at rest in the rotating frame (N); zero at equilibrium."""
    zero = jnp.zeros_like(positions)
    return tether_forces(system, positions, zero) + system.masses[:, None] * forces.centrifugal(
        positions, system.earth
    )


def jacobi_integral(system: TetherSystem, state: TetherState) -> Float[Array, ""]:
    """H = kinetic + elastic + gravitational + centrifugal potential (J), MODEL.md 3.

    Conserved when damping is zero (no elevator).
    """
    m = system.masses
    kinetic = 0.5 * jnp.sum(m * jnp.sum(state.velocities**2, axis=-1))
    return kinetic + potential_energy(system, state.positions)


def potential_energy(system: TetherSystem, positions: Float[Array, "N 3"]) -> Float[Array, ""]:
    """Elastic + effective (gravity and centrifugal) potential energy (J)."""
    d = forces.chain_differences(system.anchor, positions)
    stretch = jnp.maximum(forces.safe_norm(d) - system.rest_lengths, 0.0)
    elastic = 0.5 * jnp.sum(system.stiffness * stretch**2)
    return elastic + jnp.sum(system.masses * forces.effective_potential(positions, system.earth))
