"""tether_jax: a differentiable lumped-mass simulator of space-elevator tethers.

Implements Wang, Cui, Fan & Liu, "Modal and Dynamic Analysis of a Tether for a
Nonequatorial Space Elevator", IEEE Access 6 (2018). float64 is enabled on
import: positions of 1e8 m and displacements of 1 m need it.
"""

import jax

jax.config.update("jax_enable_x64", True)

from .checkpoints import CheckpointError  # noqa: E402
from .constants import J2_EARTH, Earth  # noqa: E402
from .diagnosis import MaxStepsError, NonFiniteError, SimulationError  # noqa: E402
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
from .equilibrium import (  # noqa: E402
    Equilibrium,
    EquilibriumError,
    LatitudeError,
    closure_residual,
    max_latitude,
    solve_equilibrium,
)
from .modal import ModalResult, modal_analysis, modal_table, mode_periods  # noqa: E402
from .params import TetherParams  # noqa: E402
from .simulation import Simulation, simulate  # noqa: E402
from .state import SimState, TetherDeviation, initial_state  # noqa: E402
from .tides import Tides  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "CheckpointError",
    "Earth",
    "J2_EARTH",
    "TetherParams",
    "TetherState",
    "TetherSystem",
    "Equilibrium",
    "EquilibriumError",
    "LatitudeError",
    "MaxStepsError",
    "NonFiniteError",
    "SimState",
    "Simulation",
    "SimulationError",
    "TetherDeviation",
    "Tides",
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
