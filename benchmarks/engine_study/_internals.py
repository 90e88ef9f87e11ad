"""The package internals the engine study needs, imported in one place.

Repointed to the subpackages of issue 19 (docs/architecture.md); nothing else in
benchmarks/engine_study/ imports package internals.
"""

from tether_jax.physics.climber import ClimbState, ElevatorState, climb_energy, climb_field, stack_climbers  # noqa: F401
from tether_jax.physics.dynamics import TetherDeviation  # noqa: F401
from tether_jax.physics.elevator import Coupling  # noqa: F401
from tether_jax.simulation.climb_result import dominant_period  # noqa: F401
from tether_jax.simulation.climb_setup import climb_args, initial_climb_state, paper_climber  # noqa: F401
