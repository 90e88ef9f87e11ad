"""tether_jax: a differentiable lumped-mass simulator of space-elevator tethers.

Implements Wang, Cui, Fan & Liu, "Modal and Dynamic Analysis of a Tether for a
Nonequatorial Space Elevator", IEEE Access 6 (2018). float64 is enabled on
import: positions of 1e8 m and displacements of 1 m need it.
"""

import jax

jax.config.update("jax_enable_x64", True)

from .checkpoints import CheckpointError  # noqa: E402
from .chunks import Interrupted  # noqa: E402
from .climb import climb, paper_climber  # noqa: E402
from .climb_dynamics import Climber  # noqa: E402
from .climb_result import Climb  # noqa: E402
from .constants import Earth  # noqa: E402
from .control import PIGains, SpeedProfile  # noqa: E402
from .diagnosis import (  # noqa: E402
    EnergyDriftError,
    MaxStepsError,
    NonFiniteError,
    PhysicsError,
    SimulationError,
    StateBoundError,
)
from .dynamics import (  # noqa: E402
    TetherState,
    TetherSystem,
    accelerations,
    jacobi_integral,
    potential_energy,
    static_residual,
    tether_forces,
    vector_field,
)
from .elevator import Coupling  # noqa: E402
from .equilibrium import (  # noqa: E402
    Equilibrium,
    EquilibriumError,
    EquilibriumStatus,
    LatitudeError,
    NoEquilibriumError,
    closure_residual,
    max_latitude,
    solve_equilibrium,
)
from .modal import ModalError, ModalResult, ModalWarning, modal_analysis, modal_table, mode_periods  # noqa: E402
from .params import TetherParams  # noqa: E402
from .simulation import Simulation, simulate  # noqa: E402
from .state import SimState, TetherDeviation, initial_state  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "CheckpointError",
    "Climb",
    "Climber",
    "Coupling",
    "PIGains",
    "SpeedProfile",
    "climb",
    "paper_climber",
    "EnergyDriftError",
    "Interrupted",
    "ModalError",
    "ModalWarning",
    "PhysicsError",
    "StateBoundError",
    "Earth",
    "TetherParams",
    "TetherState",
    "TetherSystem",
    "Equilibrium",
    "EquilibriumError",
    "EquilibriumStatus",
    "LatitudeError",
    "NoEquilibriumError",
    "MaxStepsError",
    "NonFiniteError",
    "SimState",
    "Simulation",
    "SimulationError",
    "TetherDeviation",
    "accelerations",
    "closure_residual",
    "initial_state",
    "jacobi_integral",
    "max_latitude",
    "modal_analysis",
    "modal_table",
    "mode_periods",
    "ModalResult",
    "potential_energy",
    "simulate",
    "solve_equilibrium",
    "static_residual",
    "tether_forces",
    "vector_field",
]
