"""The vector field of the free tether (MODEL.md sections 3 and 9).

One function, :func:`vector_field`, serves the simulator, the modal analysis
and the gradients. The elevator (a later extension) adds its forces to
:func:`tether_forces` without touching this file's equations.

Perturbations: J2 is part of gravity (``system.earth.j2``, in
:func:`tether_jax.physics.forces.gravity`), so every caller has it. The tides
(``system.tides``, a :class:`tether_jax.physics.tides.Tides` or None) are a
time-dependent acceleration per unit mass, :func:`external_acceleration`,
added where the frame terms are; with ``tides=None`` (the default) the vector
field does not depend on t and compiles exactly as without the option. Their
power, :func:`tidal_power`, is what changes the Jacobi integral.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float

from . import forces
from .anchor import AnchorMotion, AnchorPose, anchor_kinematics
from .anchor_feedback import AnchorFeedback
from .constants import Earth
from .dampers import Dampers, spring_damping
from .tides import Tides


class TetherDeviation(eqx.Module):
    """The tether's part of the state: displacement from the reference and velocity.

    Attributes:
        displacements: (N, 3) dx = r - r_eq of every moving node, counterweight last (m).
        velocities: (N, 3) r' in the rotating frame (m/s).
    """

    displacements: Float[Array, "N 3"]
    velocities: Float[Array, "N 3"]


class TetherState(eqx.Module):
    """Positions and velocities of the N = n + 1 moving nodes in the rotating frame.

    Node ``N - 1`` is the counterweight. Units: m and m/s.
    """

    positions: Float[Array, "N 3"]
    velocities: Float[Array, "N 3"]


class TetherSystem(eqx.Module):
    """Everything the vector field needs: masses, springs, anchor, frame.

    Spring j (0-based index j) joins node j-1 to node j; node -1 is the anchor.
    ``tides``: the lunisolar forcing (None: none, the paper's model).
    ``dampers``: harvesting dampers (:mod:`tether_jax.physics.dampers`; None: none),
    put on with :func:`tether_jax.physics.dampers.with_dampers` (which adds their mass).
    ``anchor_motion``: the anchor's open-loop motion (:mod:`tether_jax.physics.anchor`;
    None: fixed). With it, the vector field and the energies need the time t,
    and ``anchor`` is the anchor's position at rest (t = 0). A feedback law
    (:class:`tether_jax.physics.anchor_feedback.AnchorFeedback`) has its offsets in the
    climb's state: the climb field puts its :class:`tether_jax.physics.anchor.AnchorPose`
    here at each evaluation (:func:`tether_jax.physics.climber.posed_system`).
    """

    anchor: Float[Array, "3"]
    masses: Float[Array, " N"]
    stiffness: Float[Array, " N"]
    rest_lengths: Float[Array, " N"]
    damping: Float[Array, " N"]
    earth: Earth
    tides: Tides | None = None
    dampers: Dampers | None = None
    anchor_motion: AnchorMotion | AnchorFeedback | AnchorPose | None = None

    @property
    def n_nodes(self) -> int:
        return self.masses.shape[0]

    def without_tides(self) -> TetherSystem:
        """The same system without the tidal forcing (for the static and modal analyses)."""
        return TetherSystem(
            self.anchor, self.masses, self.stiffness, self.rest_lengths, self.damping, self.earth,
            dampers=self.dampers, anchor_motion=self.anchor_motion,
        )  # fmt: skip


def external_acceleration(system: TetherSystem, r, t, axis: int = -1):
    """The time-dependent perturbing acceleration per unit mass at positions ``r`` (m/s^2), or None.

    Today the tides (MODEL.md 9); None when ``system.tides`` is None. ``t`` is
    the time since the tides' epoch (s).
    """
    if system.tides is None:
        return None
    if t is None:
        raise ValueError("this system has tides: the vector field needs the time t")
    return system.tides.acceleration(r, t, system.earth, axis)


def frame_terms(system: TetherSystem, r, velocities, t, axis: int = -1):
    """The accelerations every mass point has besides F/m (m/s^2): the frame's
    (-2 omega x v - omega x (omega x r)) plus the tides at time t (with tides only)."""
    frame = forces.frame_acceleration(r, velocities, system.earth, axis)
    external = external_acceleration(system, r, t, axis)
    return frame if external is None else frame + external


def node_acceleration(system: TetherSystem, force, mass, r, velocity, t):
    """r'' of one tether node (3-vectors): ``force / mass`` plus :func:`frame_terms`,
    exactly what :func:`displacement_accelerations` gives the node with that net force."""
    return force / mass + frame_terms(system, r, velocity, t)


def tidal_power(system: TetherSystem, r, velocities, t, axis: int = -1) -> Float[Array, ""]:
    """sum_i m_i a_tide(r_i, t) . v_i (W): the rate of change of the Jacobi integral due to the tides."""
    a = external_acceleration(system, r, t, axis)
    return jnp.sum(system.masses * forces.dot(a, velocities, axis))


def anchor_state(system: TetherSystem, t, dtype=jnp.float64):
    """(delta_0(t), r_0'(t)): the anchor's offset from ``system.anchor`` and its velocity (m, m/s).

    Both are exact zeros without ``system.anchor_motion`` (today's fixed anchor).
    """
    if system.anchor_motion is None:
        zero = jnp.zeros(3, dtype)
        return zero, zero
    delta, velocity, _ = anchor_kinematics(system, t)
    return delta, velocity


def _forces_from(system: TetherSystem, r, d, d_dot, axis: int = -1):
    """(spring forces, node forces): each spring's force on its lower node, and the
    spring, damping and gravity forces on every node (eq. 5)."""
    damping = spring_damping(system)  # system.damping itself without dampers
    f_spring = forces.spring_forces(d, d_dot, system.stiffness, system.rest_lengths, damping, axis)
    f_grav = jnp.expand_dims(system.masses, axis) * forces.gravity(r, system.earth, axis)
    return f_spring, forces.net_spring_force(f_spring, axis) + f_grav


def spring_and_node_forces(system: TetherSystem, r, d, d_dot, axis: int = -1):
    """(spring forces, node forces) of the free tether at positions ``r``, spring vectors ``d`` and
    their rates ``d_dot`` (eq. 5): what the climb's coupling terms take (a W-method's local
    Jacobian, :mod:`tether_jax.simulation.climb_w`)."""
    return _forces_from(system, r, d, d_dot, axis)


def _accelerations_from(system: TetherSystem, r, d, velocities, axis: int = -1, t=None, load=None):
    """r'' in the rotating frame: F/m - 2 omega x r' - omega x (omega x r) (eq. 4, 5), plus the tides.

    The one place where the forces and frame terms are combined; the spring
    vectors ``d`` may come from positions or from a reference plus displacements.
    ``axis`` is the component axis of every vector array (-1: (N, 3), 0: (3, N)).
    ``t`` (s) matters only with tides.

    ``load``, if given, adds external node forces (the climbing elevator's
    coupling, :mod:`tether_jax.physics.climber`): it is called as
    ``load(r, velocities, d, d_dot, f_spring, f) -> (extra, aux)`` with the spring
    vectors and rates, the spring forces and the node forces above, and the result is ``(accelerations, aux)``.
    """
    # The anchor is fixed in the rotating frame (velocity zero) unless it moves (MODEL.md 10).
    _, anchor_velocity = anchor_state(system, t, velocities.dtype)
    d_dot = forces.chain_differences(anchor_velocity, velocities, axis)
    f_spring, f = _forces_from(system, r, d, d_dot, axis)
    aux = None
    if load is not None:
        extra, aux = load(r, velocities, d, d_dot, f_spring, f)
        f = f + extra
    frame = frame_terms(system, r, velocities, t, axis)
    # Assembled component by component: XLA then fuses each row into the output
    # instead of materialising a (3, N) intermediate (measured, docs/simulation.md).
    rows = [
        lax.index_in_dim(f, i, axis, keepdims=False) / system.masses
        + lax.index_in_dim(frame, i, axis, keepdims=False)
        for i in range(3)
    ]
    acc = jnp.stack(rows, axis=axis)
    return acc if load is None else (acc, aux)


def tether_forces(
    system: TetherSystem, positions: Float[Array, "N 3"], velocities: Float[Array, "N 3"]
) -> Float[Array, "N 3"]:
    """Spring, damping and gravity forces on every node (N), no frame terms (eq. 5)."""
    d = forces.chain_differences(system.anchor, positions)
    d_dot = forces.chain_differences(jnp.zeros(3, positions.dtype), velocities)
    return _forces_from(system, positions, d, d_dot)[1]


def accelerations(
    system: TetherSystem, positions: Float[Array, "N 3"], velocities: Float[Array, "N 3"], t=None
) -> Float[Array, "N 3"]:
    """r'' in the rotating frame: F/m - 2 omega x r' - omega x (omega x r) (eq. 4, 5), plus the tides at t (s)."""
    anchor = system.anchor + anchor_state(system, t, positions.dtype)[0]
    return _accelerations_from(system, positions, forces.chain_differences(anchor, positions), velocities, t=t)


def vector_field(t, state: TetherState, system: TetherSystem) -> TetherState:
    """First-order vector field x' = f(t, x) (diffrax signature ``(t, y, args)``); t matters with tides only."""
    return TetherState(state.velocities, accelerations(system, state.positions, state.velocities, t))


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


# ---------------------------------------------------------------- displacement form
# Positions are 1e7-1e8 m while the motion of interest is metres, so the
# simulator integrates the displacement dx from a reference configuration
# (the equilibrium). Spring vectors are formed as d_ref + (dx_j - dx_{j-1}), so
# the round-off of 1e8 m coordinates never enters the spring stretch, and the
# energy of the motion is computed as a difference H(x) - H(ref) term by term.
# The forces are the same functions of forces.py as above.


class Reference(eqx.Module):
    """A reference configuration for the displacement form (SI units).

    Attributes:
        positions: (N, 3) reference node positions, counterweight last (m).
        differences: (N, 3) reference spring vectors d_j = r_j - r_{j-1} (m).
    """

    positions: Float[Array, "N 3"]
    differences: Float[Array, "N 3"]

    def component_major(self) -> Reference:
        """The same reference with (3, N) arrays, for ``axis=0`` evaluations."""
        return Reference(self.positions.T, self.differences.T)


def make_reference(system: TetherSystem, positions: Float[Array, "N 3"]) -> Reference:
    """The reference configuration of ``positions`` (for example the equilibrium)."""
    return Reference(positions, forces.chain_differences(system.anchor, positions))


def displacement_accelerations(
    system: TetherSystem,
    reference: Reference,
    displacements: Float[Array, "N 3"],
    velocities: Float[Array, "N 3"],
    axis: int = -1,
    t=None,
    load=None,
) -> Float[Array, "N 3"]:
    """r'' at r = r_ref + dx, with spring vectors d_ref + (dx_j - dx_{j-1}) (eq. 4-10), tides at t (s).

    The same forces as :func:`accelerations`, evaluated without forming the
    difference of two 1e8 m positions. ``axis`` is the component axis of all
    vector arrays, the reference's included: -1 for (N, 3), 0 for (3, N)
    (see :meth:`Reference.component_major`). ``load``: external node forces,
    as in :func:`_accelerations_from` (the result is then ``(accelerations, aux)``).
    """
    # Spring 0 is node 0 - r_0(t): its offset delta_0(t) enters as the anchor's displacement.
    delta_0, _ = anchor_state(system, t, displacements.dtype)
    d = reference.differences + forces.chain_differences(delta_0, displacements, axis)
    return _accelerations_from(system, reference.positions + displacements, d, velocities, axis, t, load)


def perturbation_energy(
    system: TetherSystem,
    reference: Reference,
    displacements: Float[Array, "N 3"],
    velocities: Float[Array, "N 3"],
    t=None,
) -> Float[Array, ""]:
    """H(r_ref + dx, v) - H(r_ref, 0): the Jacobi integral of MODEL.md 3 relative to the reference (J).

    Each term is a difference taken in closed form, so a 1e2 J perturbation is
    resolved next to a 1e13 J total. With ``system.anchor_motion``, spring 0's
    elastic energy is that of node 0 - r_0(t) (``t`` needed).
    """
    m = system.masses
    kinetic = 0.5 * jnp.sum(m * jnp.sum(velocities**2, axis=-1))
    delta_0, _ = anchor_state(system, t, displacements.dtype)
    delta = forces.chain_differences(delta_0, displacements)
    dlen, len_ref, _ = forces.norm_increment(reference.differences, delta)
    s_ref = len_ref - system.rest_lengths
    s_new = s_ref + dlen
    # (s_new)_+^2 - (s_ref)_+^2, exact when both are taut: dlen (2 s_ref + dlen).
    both = (s_ref >= 0) & (s_new >= 0)
    sq_diff = jnp.where(
        both,
        dlen * (2.0 * s_ref + dlen),
        jnp.maximum(s_new, 0.0) ** 2 - jnp.maximum(s_ref, 0.0) ** 2,
    )
    elastic = 0.5 * jnp.sum(system.stiffness * sq_diff)
    # Gravity (J2 included) and the centrifugal potential, differenced in closed form.
    potential = jnp.sum(
        m * forces.effective_potential_increment(reference.positions, displacements, system.earth)
    )
    return kinetic + elastic + potential


class FreeArgs(eqx.Module):
    """The free tether's vector-field ``args`` (diffrax's third argument), by name.

    Attributes:
        system: the tether.
        reference: the reference configuration (the equilibrium), in the
            layout of the field that reads it (node-major, or component-major
            for :func:`tether_jax.integrate.state.component_major_field`).
        reference_cm: the same reference component-major, transposed once
            outside the solve (the flat field and the native kernel read it);
            None where no one does.
    """

    system: TetherSystem
    reference: Reference
    reference_cm: Reference | None = None
