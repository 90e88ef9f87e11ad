"""The climbing elevator's coupling to the tether, as pure functions (MODEL.md section 6; eq. 11-22).

The elevator is a lumped mass m_e at r_e that slides along the tether like a
bead. Its *contact spring* is the spring j whose chord [r_{j-1}, r_j] it is on;
with q1 = r_e - r_{j-1}, q2 = r_j - r_e, chord c = r_j - r_{j-1}, tangent
t = c / |c| and xi = (q1 . t) / |c| (where it is along the chord):

* series spring (14): spring j's tension becomes T_e = K_j (|q1| + |q2| - L_j)_+,
  acting on nodes j-1 and j along the chord;
* normal force (20): F_N = T_e (I - t t^T)(q2/|q2|_R - q1/|q1|_R) on the
  elevator, with |q|_R = max(|q|, R_min) (the proximity tolerance), and -F_N on
  the tether shared by nodes j-1 and j with weights (1 - xi, xi);
* drive (38): F_p t on the elevator; its reaction -F_p t on the tether shared
  the same way (optional: off mimics the paper's thrust-like reading);
* the anchor (node 0 of the paper, index -1 here) absorbs its share.

Contact search (the paper's rule (22) as a pure function of the state): the
elevator has passed tether node i when (r_e - r_i) . tau_i > 0, tau_i the
tether's tangent at node i (from its neighbours at equilibrium); the contact
spring is the number of nodes passed. It is a sum of a mask over the nodes: no
Python control flow, valid under ``vmap`` and ``jit``, and it moves on to the
next spring as the elevator passes a node and back if it retreats.

Index convention (as in :mod:`tether_jax.physics.dynamics`): tether nodes 0..N-1, the
counterweight last; spring j (0-based) joins node j-1 and node j, node -1 being
the anchor. Vector arrays hold their components along ``axis`` as in
:mod:`tether_jax.physics.forces`. Units SI.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float, Int

from .._base.validate import is_concrete
from . import forces

__all__ = [
    "Coupling",
    "check_r_min",
    "contact_spring",
    "coupling_forces",
    "node_tangents",
]


def _switch(value):
    """A bool (or 0/1) as a float64 weight."""
    return jnp.asarray(value, dtype=jnp.float64)


class Coupling(eqx.Module):
    """How the elevator touches the tether (MODEL.md section 6).

    Attributes:
        r_min: R_min, the proximity tolerance (m): |q|_R = max(|q|, R_min) caps
            the transverse stiffness T_e / |q| near a node. The paper gives no
            value; the default 2 km is 2 % of the paper's 100 km segment, and
            results converge as it shrinks (docs/climb.md).
        reaction: the drive's reaction acts on the tether (default; the climber
            pushes on the tether through its rollers). False mimics the paper's
            thrust-like reading: the drive is an external force on the elevator.
        parking: how a parked climber (before its start, after arrival) is held:
            "friction" (default: the paper's static friction (21), as the
            constraint force that keeps the elevator's speed relative to the
            tether at zero, so it moves with the tether) or "controller" (the PI
            controller keeps tracking V = 0; with the paper's soft gains the
            climber then lags the tether's fast longitudinal motion by hundreds
            of metres, docs/climb.md).
        feed_forward: add F_ff = -m_e (specific force) . t to the drive (MODEL.md 7).
    """

    r_min: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=2000.0)
    # On/off switches held as 0/1 weights (dynamic leaves): flipping one costs no recompilation.
    reaction: Float[Array, ""] = eqx.field(converter=_switch, default=True)
    parking: str = eqx.field(static=True, default="friction")
    feed_forward: Float[Array, ""] = eqx.field(converter=_switch, default=True)

    def __check_init__(self):
        from .._base.validate import check_positive, is_concrete

        check_positive("Coupling.r_min", self.r_min, "m")
        if self.parking not in ("controller", "friction"):
            raise ValueError(
                f"Coupling.parking = {self.parking!r} is invalid: valid values are 'controller', 'friction'"
            )
        for name in ("reaction", "feed_forward"):
            value = getattr(self, name)
            if is_concrete(value) and (jnp.ndim(value) != 0 or float(value) not in (0.0, 1.0)):
                raise ValueError(f"Coupling.{name} = {value!r} is invalid: it must be True or False")


def check_r_min(coupling: Coupling, params) -> None:
    """Refuse an R_min not smaller than a segment l = L / n (a ValueError naming both).

    The cap |q|_R = max(|q|, R_min) is a tolerance near a node: with R_min >= l
    it holds over whole segments, and the kink law no longer describes a bead.
    """
    if not (is_concrete(coupling.r_min) and is_concrete(params.length)):
        return
    segment = float(params.length) / int(params.n_segments)
    r_min = float(coupling.r_min)
    if not r_min < segment:
        raise ValueError(
            f"Coupling.r_min = {r_min:g} m is invalid: valid range is (0, {segment:.6g}) m, below the segment "
            f"length l = L / n = {float(params.length):g} m / {int(params.n_segments)} (R_min is a tolerance near a node)"
        )


def node_tangents(anchor: Float[Array, "3"], positions: Float[Array, "N 3"]) -> Float[Array, "N-1 3"]:
    """Unit tangents tau_i at the tether nodes 0..N-2 (not the counterweight), (N-1, 3).

    tau_i is the direction from node i-1 to node i+1 (the paper's t_b, eq. 17),
    with node -1 the anchor: the plane through node i normal to tau_i is where
    an elevator passes that node.
    """
    below = jnp.concatenate([anchor[None], positions[:-2]], axis=0)
    d = positions[1:] - below
    return d / forces.safe_norm(d)[:, None]


def contact_spring(
    r_e: Float[Array, "3"],
    nodes: Float[Array, "N-1 3"],
    tangents: Float[Array, "N-1 3"],
    axis: int = -1,
) -> Int[Array, ""]:
    """The elevator's contact spring: how many tether nodes it has passed (rule (22)).

    Args:
        r_e: the elevator's position (m).
        nodes: the tether nodes 0..N-2 (the counterweight excluded) (m), their
            components along ``axis``.
        tangents: their unit tangents (:func:`node_tangents`), same layout.

    Returns:
        j in [0, N-1]: the elevator is on spring j, between node j-1 (the anchor
        for j = 0) and node j.
    """
    rel = jnp.expand_dims(r_e, 1 if axis == 0 else 0) - nodes
    passed = forces.dot(rel, tangents, axis) > 0
    return jnp.sum(passed.astype(jnp.int32))


def _capped_unit(q, r_min):
    """q / max(|q|, R_min), finite at q = 0."""
    return q / jnp.maximum(forces.safe_norm(q), r_min)


def coupling_forces(
    r_e: Float[Array, "3"],
    r_a: Float[Array, "3"],
    r_b: Float[Array, "3"],
    stiffness,
    rest_length,
    r_min,
    drive,
    reaction=1.0,
):
    """The forces of one contact (MODEL.md 6) on the elevator and the two nodes of its spring.

    Args:
        r_e: the elevator's position (m).
        r_a, r_b: the lower (j-1) and upper (j) node of the contact spring (m).
        stiffness, rest_length: K_j (N/m) and L_j (m) of the contact spring.
        r_min: the proximity tolerance R_min (m).
        drive: the drive force F_p along the tangent (N).
        reaction: the weight of the drive's reaction on the tether: 1 (it acts; a
            bool True is the same) or 0 (a thrust-like drive).

    Returns:
        A dict of 3-vectors and scalars: ``elevator`` (F_N + F_p t), ``node_a``
        and ``node_b`` (the series spring along the chord, and the shares of
        -F_N and of the drive's reaction), ``normal`` (F_N), ``tangent`` (t),
        ``xi``, ``tension`` (T_e), ``chord`` (|c|), ``series_stretch``
        (|q1| + |q2| - L_j).
    """
    q1 = r_e - r_a
    q2 = r_b - r_e
    c = r_b - r_a
    chord = forces.safe_norm(c)
    t = c / jnp.where(chord > 0, chord, 1.0)
    xi = jnp.clip(jnp.dot(q1, t) / jnp.where(chord > 0, chord, 1.0), 0.0, 1.0)
    stretch = forces.safe_norm(q1) + forces.safe_norm(q2) - rest_length
    tension = stiffness * jnp.maximum(stretch, 0.0)  # (14), zero when slack
    kink = _capped_unit(q2, r_min) - _capped_unit(q1, r_min)
    normal = tension * (kink - jnp.dot(kink, t) * t)  # (20): (I - t t^T) applied
    push = drive * t
    on_tether = -normal - reaction * push
    return {
        "elevator": normal + push,
        "node_a": tension * t + (1.0 - xi) * on_tether,
        "node_b": -tension * t + xi * on_tether,
        "normal": normal,
        "tangent": t,
        "xi": xi,
        "tension": tension,
        "chord": chord,
        "series_stretch": stretch,
    }


def gather_node(x, index, axis: int = -1):
    """Node ``index`` of an (N, 3) or (3, N) array (components along ``axis``), a 3-vector."""
    node = 1 if axis == 0 else 0
    return lax.dynamic_index_in_dim(x, index, axis=node, keepdims=False)


def scatter_add(x, index, value, axis: int = -1):
    """``x`` with the 3-vector ``value`` added at node ``index`` (traced index: a scatter)."""
    if axis == 0:
        return x.at[:, index].add(value)
    return x.at[index].add(value)


def static_offset(r_e, r_a, r_b, tension, r_min, load):
    """The transverse offset of a bead whose normal force balances ``load`` (m, a 3-vector).

    To first order in the kink, F_N = -T_e (1/|q1|_R + 1/|q2|_R) delta for a
    transverse offset delta of the elevator from its chord, so
    delta = load_perp / (T_e (1/|q1|_R + 1/|q2|_R)). Used to start a climber
    at rest in its local static equilibrium instead of on the straight tether.
    """
    c = r_b - r_a
    t = c / forces.safe_norm(c)
    q1, q2 = r_e - r_a, r_b - r_e
    k = tension * (
        1.0 / jnp.maximum(forces.safe_norm(q1), r_min) + 1.0 / jnp.maximum(forces.safe_norm(q2), r_min)
    )
    perp = load - jnp.dot(load, t) * t
    return perp / k
