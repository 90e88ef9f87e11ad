"""The package internals the engine study needs, imported in one place.

Repointed to the subpackages of issue 19 (docs/architecture.md); nothing else in
benchmarks/engine_study/ imports package internals.
"""

from tether_jax.physics.climber import ClimbState, ElevatorState, climb_energy, climb_field, stack_climbers  # noqa: F401
from tether_jax.physics.dynamics import TetherDeviation  # noqa: F401
from tether_jax.physics.elevator import Coupling  # noqa: F401
from tether_jax.simulation.climb_result import dominant_period  # noqa: F401
from tether_jax.simulation.climb_setup import climb_args, initial_climb_state, paper_climber  # noqa: F401
from tether_jax.physics.climber import climb_terms  # noqa: F401, E402
from tether_jax.physics.dynamics import _forces_from, displacement_accelerations  # noqa: F401, E402
from tether_jax.physics.forces import chain_differences  # noqa: F401, E402
from tether_jax.physics.dampers import spring_damping  # noqa: F401, E402
from tether_jax.physics.forces import spring_forces  # noqa: F401, E402
