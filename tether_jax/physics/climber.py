"""The climb's state and vector field: the tether and K climbing elevators (MODEL.md 3, 6, 7).

One vector field, :func:`climb_field`, adds the elevators' coupling
(:mod:`tether_jax.physics.elevator`) and their drive (:mod:`tether_jax.physics.control`) to the
tether's own forces through the ``load`` hook of
:func:`tether_jax.physics.dynamics.displacement_accelerations`, so the tether's springs,
gravity and frame terms are the free tether's code. Each elevator is its own
lumped mass with position, velocity, the PI controller's integral and the work
its drive has done (for the energy bookkeeping), held as arrays of K so several
climbers share the same code (at most one climber per spring at a time: the
series-spring law (14) is for one bead).

Parking (before the start, after arrival): with ``Coupling.parking ==
"controller"`` the PI controller keeps tracking V = 0; with ``"friction"`` the
drive is replaced by the constraint force that keeps the elevator's
acceleration relative to the tether, along the tangent, at -V_e / tau
(tau = :data:`FRICTION_TIME`, which also removes any residual relative speed):
the static friction of eq. (21) written so that the elevator moves with the
tether.

Layouts: the tether's vector arrays have their components along ``axis`` as in
:mod:`tether_jax.physics.forces` (the solver uses ``axis=0``, (3, N)); the elevators'
(K, 3) leaves are stored the same way ((3, K) when ``axis=0``). Units SI.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float, Int

from .._base.validate import check_nonnegative, check_positive, is_concrete
from . import forces
from .anchor import AnchorPose, anchor_kinematics
from .anchor_feedback import AnchorFeedback
from .control import PIGains, SpeedProfile, drive_force
from .dampers import damper_power, spring_damping
from .dynamics import (
    Reference,
    TetherDeviation,
    TetherSystem,
    displacement_accelerations,
    external_acceleration,
    node_acceleration,
    perturbation_energy,
    tidal_power,
)
from .elevator import Coupling, contact_spring, coupling_forces, gather_node, node_tangents

if TYPE_CHECKING:  # annotations only: physics imports nothing above it
    from ..equilibrium.chain import Equilibrium

__all__ = [
    "ClimbArgs",
    "ClimbGeometry",
    "ClimbState",
    "Climber",
    "ElevatorState",
    "FRICTION_TIME",
    "arc_positions",
    "climb_energy",
    "climb_field",
    "climb_geometry",
    "climb_terms",
    "distance_to_radius",
    "kink_energy",
    "posed_system",
    "stack_climbers",
]

#: Relaxation time of the friction parking constraint (s).
FRICTION_TIME = 10.0


class Climber(eqx.Module):
    """One climbing elevator (MODEL.md sections 6-8): its mass, start, profile and gains.

    Attributes:
        profile: the speed profile it tracks (its ``distance`` is H_f).
        mass: m_e (kg); the paper's 1000 kg.
        start_distance: where it starts, as a distance along the equilibrium
            tether from the anchor (m); the paper's 0.1 km.
        direction: +1 climbs (away from the anchor), -1 descends.
        gains: the PI gains (the paper's K_P = 0.1, K_I = 5).
    """

    profile: SpeedProfile
    mass: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=1000.0)
    start_distance: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=100.0)
    direction: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=1.0)
    gains: PIGains = eqx.field(default_factory=PIGains)  # fresh per instance (issue 22)

    def __check_init__(self):
        check_positive("Climber.mass", self.mass, "kg")
        check_nonnegative("Climber.start_distance", self.start_distance, "m")
        if is_concrete(self.direction) and not np.all(np.isin(np.asarray(self.direction), (-1.0, 1.0))):
            raise ValueError(
                f"Climber.direction = {np.asarray(self.direction)} is invalid: valid values are +1 (climb) "
                "and -1 (descend)"
            )

    @property
    def end_distance(self):
        """Where the profile brings it to rest, along the equilibrium tether (m)."""
        return self.start_distance + self.direction * self.profile.distance


def stack_climbers(climbers: Climber | Sequence[Climber]) -> Climber:
    """Several climbers as one :class:`Climber` whose leaves are arrays of K."""
    if isinstance(climbers, Climber):
        climbers = [climbers]
    climbers = list(climbers)
    if not climbers:
        raise ValueError("climbers is empty: give at least one Climber")
    if jnp.ndim(climbers[0].mass) == 1 and len(climbers) == 1:
        return climbers[0]
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *climbers)


class ElevatorState(eqx.Module):
    """The elevators' part of the state (arrays of K).

    Attributes:
        positions: (K, 3) positions r_e in the rotating frame (m).
        velocities: (K, 3) velocities v_e in the rotating frame (m/s).
        integral: (K,) the PI controller's integral of V - V_e (m).
        drive_work: (K,) the work done by each drive (or parking force) on the
            system tether + elevator (J).
    """

    positions: Float[Array, "K 3"]
    velocities: Float[Array, "K 3"]
    integral: Float[Array, " K"]
    drive_work: Float[Array, " K"]


class ClimbState(eqx.Module):
    """The integrated state of a climb: the tether's deviation, the elevators, the damping's work (J),
    and with tides (else None) the work of the tidal forces on tether and elevators (J).

    ``damper_work``: with harvesting dampers (``system.dampers``; else None), the
    work they have done on the tether (J, <= 0; :mod:`tether_jax.physics.dampers`),
    kept apart from the Kelvin-Voigt ``damping_work``.

    ``anchor_work``: with anchor motion (``system.anchor_motion``; else None),
    the work the moving anchor has done on the tether and elevators (J,
    :mod:`tether_jax.physics.anchor`).

    ``anchor_offset``: with a feedback anchor (``system.anchor_motion`` an
    :class:`tether_jax.physics.anchor_feedback.AnchorFeedback`; else None), the
    platform's (east, north) offsets (e, n) (m), integrated at the law's rates.
    """

    tether: TetherDeviation
    elevator: ElevatorState
    damping_work: Float[Array, ""]
    tidal_work: Float[Array, ""] | None = None
    damper_work: Float[Array, ""] | None = None
    anchor_work: Float[Array, ""] | None = None
    anchor_offset: Float[Array, "2"] | None = None


class ClimbGeometry(eqx.Module):
    """Fixed data of the equilibrium the climb needs.

    Attributes:
        tangents: (N-1, 3) unit tangents at the tether nodes (the counterweight
            excluded), where the contact search places the node crossings.
        arc: (N,) distance along the equilibrium tether from the anchor to each node (m).
        vertical: the "vertical" unit vector of the climb studies: in the
            anchor's meridian plane, normal to the equilibrium
            anchor-to-counterweight line, pointing away from the equatorial
            plane (north for a northern anchor). "Lateral" is y (east).
        contact: None (the default: each climber's contact spring is found from
            the state, rule (22)), or (K,) contact springs held fixed: the
            differentiable climb (:mod:`tether_jax.simulation.objective`) solves
            between node crossings with the contact of each stretch given, so
            that a crossing is a solve boundary at a differentiable time.
    """

    tangents: Float[Array, "M 3"]
    arc: Float[Array, " N"]
    vertical: Float[Array, "3"]
    contact: Int[Array, " K"] | None = None

    def component_major(self) -> ClimbGeometry:
        return ClimbGeometry(self.tangents.T, self.arc, self.vertical, self.contact)


class ClimbArgs(eqx.Module):
    """The climb field's ``args`` (diffrax's third argument), by name.

    Attributes:
        system: the tether.
        reference: its reference configuration (the equilibrium).
        geometry: the equilibrium's :class:`ClimbGeometry`.
        climbers: the climbers, stacked (:func:`stack_climbers`).
        coupling: the elevator-tether coupling law.

    The reference and geometry are in the layout of the field that reads them
    (node-major, or component-major after :meth:`component_major`).
    """

    system: TetherSystem
    reference: Reference
    geometry: ClimbGeometry
    climbers: Climber
    coupling: Coupling

    def component_major(self) -> ClimbArgs:
        """The same args with the reference and geometry in the (3, N) layout (``axis=0``)."""
        return ClimbArgs(
            self.system,
            self.reference.component_major(),
            self.geometry.component_major(),
            self.climbers,
            self.coupling,
        )


def climb_geometry(equilibrium: Equilibrium) -> ClimbGeometry:
    """The :class:`ClimbGeometry` of an equilibrium."""
    anchor = np.asarray(equilibrium.anchor)
    top = np.asarray(equilibrium.positions)[-1]
    u = (top - anchor) / np.linalg.norm(top - anchor)
    vertical = np.array([-u[2], 0.0, u[0]])  # u x e_y
    if float(equilibrium.latitude_deg) < 0:
        vertical = -vertical
    return ClimbGeometry(
        node_tangents(equilibrium.anchor, equilibrium.positions),
        jnp.asarray(arc_positions(equilibrium)),
        jnp.asarray(vertical / np.linalg.norm(vertical)),
    )


def arc_positions(equilibrium: Equilibrium) -> np.ndarray:
    """Distance along the equilibrium tether from the anchor to each node (m), (N,)."""
    pts = np.vstack([np.asarray(equilibrium.anchor)[None], np.asarray(equilibrium.positions)])
    return np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))


def distance_to_radius(equilibrium: Equilibrium, radius: float) -> float:
    """Distance along the equilibrium tether from the anchor to where it first reaches ``radius`` (m).

    Raises ValueError when the tether never reaches it.
    """
    pts = np.vstack([np.asarray(equilibrium.anchor)[None], np.asarray(equilibrium.positions)])
    r = np.linalg.norm(pts, axis=1)
    above = np.nonzero(r >= radius)[0]
    if above.size == 0 or above[0] == 0:
        raise ValueError(
            f"the equilibrium tether (radius {r[0] / 1e3:.6g}-{r.max() / 1e3:.6g} km) never crosses the "
            f"radius {radius / 1e3:.6g} km"
        )
    j = int(above[0])
    a, c = pts[j - 1], pts[j] - pts[j - 1]
    # |a + lam c| = radius, the root in [0, 1].
    qa, qb, qc = c @ c, 2 * a @ c, a @ a - radius**2
    lam = (-qb + np.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
    arc = arc_positions(equilibrium)
    below = arc[j - 2] if j >= 2 else 0.0
    return float(below + lam * np.linalg.norm(c))


def point_at_distance(equilibrium: Equilibrium, distance: float) -> tuple[int, np.ndarray]:
    """(contact spring, position) of the point at ``distance`` along the equilibrium tether (m)."""
    pts = np.vstack([np.asarray(equilibrium.anchor)[None], np.asarray(equilibrium.positions)])
    arc = np.concatenate([[0.0], arc_positions(equilibrium)])
    j = int(np.clip(np.searchsorted(arc, distance, side="right") - 1, 0, len(arc) - 2))
    lam = (distance - arc[j]) / (arc[j + 1] - arc[j])
    return j, pts[j] + lam * (pts[j + 1] - pts[j])


def kink_energy(params, equilibrium: Equilibrium, climbers: Climber) -> float:
    """F^2 l / (8 T) summed over the climbers: the elastic energy of their kinks at mid-segment near the anchor (J).

    F is a climber's load across the tether there (the transverse part of its
    weight plus the Coriolis force at its cruise speed, 2 omega v m), l the
    longest segment and T the anchor tension. The coupling law of MODEL.md 6
    keeps forces to first order in the kink angle F / T; the work it drops is
    of the order of this energy, so the climb's energy balance closes to it.
    """
    anchor = np.asarray(equilibrium.anchor)
    d1 = np.asarray(equilibrium.positions)[0] - anchor
    t = d1 / np.linalg.norm(d1)
    g = np.asarray(forces.specific_force(jnp.asarray(anchor), params.earth))
    across = np.linalg.norm(g - (g @ t) * t)
    mass = np.atleast_1d(np.asarray(climbers.mass, float))
    speed = np.atleast_1d(np.asarray(climbers.profile.cruise_speed, float))
    load = mass * (across + 2.0 * float(params.earth.omega) * speed)
    tension = float(params.design_stress * params.anchor_area)
    return float(np.sum(load**2) * float(np.max(np.asarray(params.segment_lengths))) / (8.0 * tension))


# ---------------------------------------------------------------- the vector field
def _vec(x, axis):
    """(K, 3) view of an elevator leaf stored in the ``axis`` layout."""
    return x.T if axis == 0 else x


def posed_system(system, y: ClimbState, geometry: ClimbGeometry, t, axis: int = -1, rates: bool = True):
    """``system`` with a feedback anchor placed at the state ``y``: its
    :class:`tether_jax.physics.anchor.AnchorPose` (offsets from ``y.anchor_offset``, rates from the
    law at time ``t`` and the counterweight's measured motion; ``rates=False``: zero rates, what the
    energy needs, without t). Any other system is returned as it is.

    Raises ValueError when the state and the system disagree (a feedback anchor without
    ``anchor_offset`` in the state, or ``anchor_offset`` without a feedback anchor).
    """
    motion = system.anchor_motion
    if not isinstance(motion, AnchorFeedback):
        if y.anchor_offset is not None:
            raise ValueError(
                "ClimbState.anchor_offset is set but system.anchor_motion is not an AnchorFeedback: "
                "the platform's offsets are a feedback anchor's state"
            )
        return system
    if y.anchor_offset is None:
        raise ValueError(
            "system.anchor_motion is an AnchorFeedback but ClimbState.anchor_offset is None: start from "
            "Suppression(anchor_motion=...).books(y0) (initial_climb_state(..., suppression=...))"
        )
    offsets = y.anchor_offset
    if not rates:
        zero = jnp.zeros((), offsets.dtype)
        pose = AnchorPose(offsets[0], offsets[1], zero, zero)
    else:
        if t is None:
            raise ValueError("this system has a feedback anchor: its law's window needs the time t")
        dx, v = y.tether.displacements, y.tether.velocities
        last = (lambda a: a[:, -1]) if axis == 0 else (lambda a: a[-1])
        pose = motion.pose(t, offsets, last(dx), last(v), geometry.vertical)
    return eqx.tree_at(lambda s: s.anchor_motion, system, pose)


def _anchor(system, t):
    """(r_0(t), r_0'(t), r_0''(t)): the anchor's position, velocity and acceleration (fixed: r_0, 0, 0)."""
    if system.anchor_motion is None:
        return system.anchor, 0.0, 0.0
    delta, velocity, acceleration = anchor_kinematics(system, t)
    return system.anchor + delta, velocity, acceleration


def _contact(system, r, vel, geometry, r_e, axis, contact=None, t=None):
    """Contact spring k (``contact`` if given), its end nodes (positions, velocities) and whether node a is a tether node.

    On spring 0, node a is the anchor, at r_0(t) with r_0'(t) when it moves (``t`` needed then).
    """
    node = 1 if axis == 0 else 0
    n = r.shape[node]
    nodes = lax.slice_in_dim(r, 0, n - 1, axis=node)
    k = contact_spring(r_e, nodes, geometry.tangents, axis) if contact is None else contact
    has_a = k > 0
    ka = jnp.maximum(k - 1, 0)
    anchor, anchor_velocity, _ = _anchor(system, t)
    r_a = jnp.where(has_a, gather_node(r, ka, axis), anchor)
    v_a = jnp.where(has_a, gather_node(vel, ka, axis), anchor_velocity)
    return k, ka, has_a, r_a, v_a, gather_node(r, k, axis), gather_node(vel, k, axis)


def climb_terms(
    t, system, geometry, climber, coupling, r, vel, f_spring, f, r_e, v_e, integral, axis, contact=None
):
    """Everything about one climber at time t: its contact, forces, drive and rates (a dict).

    ``r, vel``: the tether nodes' positions and velocities; ``f_spring``: each
    spring's force on its lower node; ``f``: the free tether's node forces
    (springs, damping, gravity). The returned ``node_a``/``node_b`` are the
    changes of the node forces at nodes k-1 and k (the contact spring's own
    force replaced by the series spring, plus the shares of the normal force
    and the drive's reaction). ``contact``: the contact spring, if it is held
    fixed (else found from the state).
    """
    k, ka, has_a, r_a, v_a, r_b, v_b = _contact(system, r, vel, geometry, r_e, axis, contact, t)
    stiffness, rest, damping = system.stiffness[k], system.rest_lengths[k], spring_damping(system)[k]
    c = r_b - r_a
    chord = forces.safe_norm(c)
    tan = c / chord
    xi = jnp.clip(jnp.dot(r_e - r_a, tan) / chord, 0.0, 1.0)
    v_contact = (1.0 - xi) * v_a + xi * v_b
    rel_speed = jnp.dot(v_e - v_contact, tan)
    target = climber.direction * climber.profile.speed(t)
    moving = (t > climber.profile.start_time) & (t < climber.profile.end_time)
    static_e = forces.specific_force(r_e, system.earth)
    feed = -coupling.feed_forward * climber.mass * jnp.dot(static_e, tan)
    drive = drive_force(climber.gains, target, rel_speed, integral, feed)
    d_integral = target - rel_speed
    weight = coupling.reaction
    f_k = gather_node(f_spring, k, axis)
    rate = jnp.dot(v_b - v_a, tan)

    # The coupling forces are linear in the drive: computed once without it,
    # the drive's push (on the elevator) and reaction (shared by the nodes) added.
    cf = coupling_forces(r_e, r_a, r_b, stiffness, rest, coupling.r_min, 0.0, 0.0)
    damp = jnp.where(cf["series_stretch"] >= 0, damping * rate, 0.0) * tan
    da0, db0 = cf["node_a"] + damp - f_k, cf["node_b"] - damp + f_k
    frame_e = forces.frame_acceleration(r_e, v_e, system.earth)
    tide_e = external_acceleration(system, r_e, t)  # None without tides
    if tide_e is not None:
        frame_e = frame_e + tide_e
    free_e = cf["elevator"] / climber.mass + forces.gravity(r_e, system.earth) + frame_e
    if coupling.parking == "friction":
        # The tangential contact force that holds the elevator on the tether:
        # a_rel . t = -V_e / tau, with a_rel the elevator's acceleration minus
        # the contact point's; everything is linear in that force.
        m_a, m_b = system.masses[ka], system.masses[k]
        # The two nodes' accelerations without the push, by the tether's own
        # function (frame terms and tides included, as the field adds them).
        acc_a = node_acceleration(system, gather_node(f, ka, axis) + da0, m_a, r_a, v_a, t)
        acc_b = node_acceleration(system, gather_node(f, k, axis) + db0, m_b, r_b, v_b, t)
        acc_anchor = _anchor(system, t)[2]  # r_0''(t) (0: fixed)
        acc_rel = jnp.dot(free_e - (1.0 - xi) * jnp.where(has_a, acc_a, acc_anchor) - xi * acc_b, tan)
        inv_mass = 1.0 / climber.mass + jnp.where(has_a, (1.0 - xi) ** 2 / m_a, 0.0) + xi**2 / m_b
        hold = (-rel_speed / FRICTION_TIME - acc_rel) / inv_mass
        drive = jnp.where(moving, drive, hold)
        d_integral = jnp.where(moving, d_integral, 0.0)
        weight = jnp.where(moving, weight, 1.0)  # friction always acts on the tether
    push = drive * tan
    d_a = da0 - (1.0 - xi) * weight * push
    d_b = db0 - xi * weight * push
    acc_e = free_e + push / climber.mass
    return {
        "contact": k,
        "xi": xi,
        "node_a": d_a,
        "node_b": d_b,
        "acceleration": acc_e,
        "d_integral": d_integral,
        "power": drive * (jnp.dot(v_e, tan) - weight * jnp.dot(v_contact, tan)),
        "tidal_power": 0.0 if tide_e is None else climber.mass * jnp.dot(tide_e, v_e),
        "relative_speed": rel_speed,
        "target_speed": target,
        "drive": drive,
        "tension": cf["tension"],
        "normal": cf["normal"],
        "series_stretch": cf["series_stretch"],
        "chord_stretch": chord - rest,
        "offset": forces.safe_norm((r_e - r_a) - jnp.dot(r_e - r_a, tan) * tan),
        "stiffness": stiffness,
        "distance": jnp.where(has_a, geometry.arc[ka], 0.0)
        + xi * (geometry.arc[k] - jnp.where(has_a, geometry.arc[ka], 0.0)),
    }


def _loads(t, system, geometry, climbers, coupling, elevator, axis):
    """The ``load`` hook of the displacement-form field: the elevators' node forces (masks)."""
    r_e, v_e = _vec(elevator.positions, axis), _vec(elevator.velocities, axis)

    def load(r, vel, d, d_dot, f_spring, f):
        one = lambda climber, re, ve, i, k=None: climb_terms(  # noqa: E731
            t, system, geometry, climber, coupling, r, vel, f_spring, f, re, ve, i, axis, k
        )
        if geometry.contact is None:
            terms = jax.vmap(one)(climbers, r_e, v_e, elevator.integral)
        else:
            terms = jax.vmap(one)(climbers, r_e, v_e, elevator.integral, geometry.contact)
        node = 1 if axis == 0 else 0
        n = r.shape[node]
        iota = jnp.arange(n)
        # (K, N) masks of the two nodes each elevator loads: node k-1 (dropped
        # when k = 0, the anchor's share) and node k.
        at_a = iota[None, :] == (terms["contact"] - 1)[:, None]
        at_b = iota[None, :] == terms["contact"][:, None]
        if axis == 0:
            extra = jnp.sum(
                jnp.where(at_a[:, None, :], terms["node_a"][:, :, None], 0.0)
                + jnp.where(at_b[:, None, :], terms["node_b"][:, :, None], 0.0),
                axis=0,
            )
        else:
            extra = jnp.sum(
                jnp.where(at_a[:, :, None], terms["node_a"][:, None, :], 0.0)
                + jnp.where(at_b[:, :, None], terms["node_b"][:, None, :], 0.0),
                axis=0,
            )
        length = forces.safe_norm(d, axis)
        rate = forces.dot(d_dot, d, axis) / jnp.where(length > 0, length, 1.0)
        terms["damping_power"] = -jnp.sum(
            jnp.where(length >= system.rest_lengths, system.damping * rate**2, 0.0)
        )
        if system.dampers is not None:
            terms["damper_power"] = damper_power(system.dampers, rate, length >= system.rest_lengths)
        if system.anchor_motion is not None:
            terms["anchor_power"] = _anchor_power(t, system, f_spring, terms, axis)
        return extra, terms

    return load


def _anchor_power(t, system, f_spring, terms, axis):
    """-(force on the anchor) . r_0'(t) (W): the moving anchor's power on tether and elevators.

    The force on the anchor is spring 0's (on its lower end) plus, for each
    climber on spring 0, its ``node_a`` change (the series spring replacing
    spring 0 there, the normal force's and the drive reaction's shares).
    """
    _, velocity, _ = _anchor(system, t)
    on_anchor = lax.index_in_dim(f_spring, 0, 1 if axis == 0 else 0, keepdims=False)
    on_zero = (terms["contact"] == 0)[:, None]
    on_anchor = on_anchor + jnp.sum(jnp.where(on_zero, terms["node_a"], 0.0), axis=0)
    return -jnp.dot(on_anchor, velocity)


def climb_field(t, y: ClimbState, args: ClimbArgs, axis: int = -1):
    """d/dt of the climb's state (diffrax signature) and the climbers' terms.

    ``args``: a :class:`ClimbArgs`, its reference and geometry in the ``axis``
    layout. Returns ``(dy, terms)``.

    One jitted function: a solver that calls it at every stage of every traced
    step (Dopri8's 13, a derivative's copies) traces the physics once per
    signature and reuses it, instead of re-tracing it at each call; XLA inlines
    the calls, so the compiled program is the same.
    """
    return _climb_field_jit(jnp.asarray(t, dtype=float), y, args, axis)


@eqx.filter_jit
def _climb_field_jit(t, y, args, axis):
    return _climb_field(t, y, args, axis)


def _climb_field(t, y: ClimbState, args: ClimbArgs, axis: int):
    reference, geometry = args.reference, args.geometry
    climbers, coupling = args.climbers, args.coupling
    system = posed_system(args.system, y, geometry, t, axis)  # a feedback anchor placed at y
    dev, elevator = y.tether, y.elevator
    load = _loads(t, system, geometry, climbers, coupling, elevator, axis)
    acc, terms = displacement_accelerations(
        system, reference, dev.displacements, dev.velocities, axis, t=t, load=load
    )
    back = (lambda x: x.T) if axis == 0 else (lambda x: x)
    d_elevator = ElevatorState(
        positions=elevator.velocities,
        velocities=back(terms["acceleration"]),
        integral=terms["d_integral"],
        drive_work=terms["power"],
    )
    d_tides = None
    if y.tidal_work is not None:
        r = reference.positions + dev.displacements
        d_tides = tidal_power(system, r, dev.velocities, t, axis) + jnp.sum(terms["tidal_power"])
    d_dampers = None if y.damper_work is None else terms.get("damper_power", jnp.zeros(()))
    d_anchor = None if y.anchor_work is None else terms.get("anchor_power", jnp.zeros(()))
    d_offset = None
    if y.anchor_offset is not None:
        pose = system.anchor_motion
        d_offset = jnp.stack([pose.east_rate, pose.north_rate])
        terms["anchor_rates"] = d_offset
    dy = ClimbState(
        TetherDeviation(dev.velocities, acc), d_elevator, terms["damping_power"], d_tides, d_dampers, d_anchor,
        d_offset,
    )  # fmt: skip
    return dy, terms


def climb_energy(
    system: TetherSystem, reference: Reference, geometry: ClimbGeometry, climbers, coupling, y, t=None
):
    """The Jacobi integral of tether plus elevators, less the tether's at equilibrium (J).

    Node-major layout; ``t`` (s) is needed with open-loop anchor motion (spring 0 ends at r_0(t));
    a feedback anchor is at the state's ``anchor_offset``. The contact spring's elastic energy is the series
    spring's, K (|q1| + |q2| - L)_+^2 / 2; each elevator adds m_e |v_e|^2 / 2 +
    m_e U(r_e). With no damping, its change equals the drive work (up to the
    coupling law's second-order terms in the kink and the R_min cap). With
    ``geometry.contact`` set, the contact springs are those (as :func:`climb_field`'s).
    """
    system = posed_system(system, y, geometry, t, rates=False)  # a feedback anchor at y's offsets
    dev, elevator = y.tether, y.elevator
    base = perturbation_energy(system, reference, dev.displacements, dev.velocities, t)
    r = reference.positions + dev.displacements

    def one(climber, r_e, v_e, contact):
        k, _, _, r_a, _, r_b, _ = _contact(system, r, dev.velocities, geometry, r_e, -1, contact, t=t)
        series = forces.safe_norm(r_e - r_a) + forces.safe_norm(r_b - r_e) - system.rest_lengths[k]
        chord = forces.safe_norm(r_b - r_a) - system.rest_lengths[k]
        stiff = system.stiffness[k]
        elastic = 0.5 * stiff * (jnp.maximum(series, 0.0) ** 2 - jnp.maximum(chord, 0.0) ** 2)
        kinetic = 0.5 * climber.mass * jnp.dot(v_e, v_e)
        return elastic + kinetic + climber.mass * forces.effective_potential(r_e, system.earth)

    # the contact springs held fixed (geometry.contact) where the field holds them, else from the state
    held = geometry.contact
    if held is None:
        per = jax.vmap(lambda c, a, b: one(c, a, b, None))(climbers, elevator.positions, elevator.velocities)
    else:
        per = jax.vmap(one)(climbers, elevator.positions, elevator.velocities, held)
    return base + jnp.sum(per)
