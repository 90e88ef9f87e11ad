"""The package internals the engine study needs, imported in one place.

Repointed to the subpackages of issue 19 (docs/architecture.md); nothing else in
benchmarks/engine_study/ imports package internals.
"""

# ruff: noqa: F401
from tether_jax.physics.climber import (
    ClimbState,
    ElevatorState,
    climb_energy,
    climb_field,
    climb_terms,
    stack_climbers,
)
from tether_jax.physics.dampers import spring_damping
from tether_jax.physics.dynamics import TetherDeviation, _forces_from, displacement_accelerations
from tether_jax.physics.elevator import Coupling
from tether_jax.physics.forces import chain_differences, spring_forces
from tether_jax.simulation.climb_result import dominant_period
from tether_jax.simulation.climb_setup import climb_args, initial_climb_state, paper_climber
