"""The suppression means a climb takes from its caller (MODEL.md 10; issue 21 item 2).

:class:`Suppression` bundles the harvesting dampers and the anchor motion
(each None: off) that ``tj.climb(..., suppression=...)`` puts on the tether
(:meth:`Suppression.apply`), and whose energy books it switches on in the
initial state (:meth:`Suppression.books`). The climber motion is the
climber's own profile (:class:`tether_jax.physics.profiles.ReversingSpeedProfile`).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp

from .anchor import AnchorMotion
from .anchor_feedback import AnchorFeedback
from .dampers import Dampers, with_dampers

__all__ = ["Suppression"]


class Suppression(eqx.Module):
    """Harvesting dampers and anchor motion for a climb (None: that means is off).

    Attributes:
        dampers: a :class:`tether_jax.physics.dampers.Dampers` (one coefficient per spring), or None.
        anchor_motion: the platform's motion, open-loop (a
            :class:`tether_jax.physics.anchor.AnchorMotion`) or a feedback law (a
            :class:`tether_jax.physics.anchor_feedback.AnchorFeedback`, its offsets then part of
            the climb's state), or None.
    """

    dampers: Dampers | None = None
    anchor_motion: AnchorMotion | AnchorFeedback | None = None

    def __check_init__(self):
        if self.dampers is not None and not isinstance(self.dampers, Dampers):
            raise ValueError(
                f"Suppression.dampers must be a Dampers or None, got {type(self.dampers).__name__}"
            )
        if self.anchor_motion is not None and not isinstance(self.anchor_motion, AnchorMotion | AnchorFeedback):
            raise ValueError(
                "Suppression.anchor_motion must be an AnchorMotion, an AnchorFeedback or None, got "
                f"{type(self.anchor_motion).__name__}"
            )

    def apply(self, system):
        """``system`` with the dampers (their mass added) and the anchor motion on it."""
        if self.dampers is not None:
            system = with_dampers(system, self.dampers)
        if self.anchor_motion is not None:
            system = eqx.tree_at(
                lambda s: s.anchor_motion, system, self.anchor_motion, is_leaf=lambda x: x is None
            )
        return system

    def books(self, y0):
        """The climb state ``y0`` with the books of the means that are on set to zero (and a feedback
        platform's offsets at zero: it starts at the anchor's rest position)."""
        changes = {}
        if self.dampers is not None:
            changes["damper_work"] = jnp.zeros(())
        if self.anchor_motion is not None:
            changes["anchor_work"] = jnp.zeros(())
        if isinstance(self.anchor_motion, AnchorFeedback):
            changes["anchor_offset"] = jnp.zeros(2)
        return dataclasses.replace(y0, **changes) if changes else y0
