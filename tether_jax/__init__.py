"""tether_jax: a differentiable lumped-mass simulator of space-elevator tethers.

Implements Wang, Cui, Fan & Liu, "Modal and Dynamic Analysis of a Tether for a
Nonequatorial Space Elevator", IEEE Access 6 (2018). float64 is enabled on
import: positions of 1e8 m and displacements of 1 m need it.

The public names below are imported on first use (PEP 562), so that
``import tether_jax`` costs only JAX's own import and a command that needs the
equilibrium alone never loads the integrators, the eigen-solvers or matplotlib.
"""

import importlib
from typing import TYPE_CHECKING

import jax

from ._base.version import __version__ as __version__

jax.config.update("jax_enable_x64", True)

#: public name -> the submodule that defines it
_EXPORTS = {
    "CheckpointError": "integrate.checkpoints",
    "Interrupted": "integrate.chunks",
    "climb": "simulation.climbing",
    "paper_climber": "simulation.climb_setup",
    "Climber": "physics.climber",
    "Climb": "simulation.climb_result",
    "ClimbOutputs": "simulation.objective",
    "ClimbProblem": "simulation.objective",
    "climb_jvp": "simulation.objective",
    "climb_outputs": "simulation.objective",
    "climb_value_and_grad": "simulation.objective",
    "Earth": "physics.constants",
    "J2_EARTH": "physics.constants",
    "Tides": "physics.tides",
    "PIGains": "physics.control",
    "ShapedSpeedProfile": "physics.control",
    "SpeedProfile": "physics.control",
    "EnergyDriftError": "integrate.diagnosis",
    "MaxStepsError": "integrate.diagnosis",
    "NonFiniteError": "integrate.diagnosis",
    "PhysicsError": "integrate.diagnosis",
    "SimulationError": "integrate.diagnosis",
    "StateBoundError": "integrate.diagnosis",
    "TetherState": "physics.dynamics",
    "TetherSystem": "physics.dynamics",
    "accelerations": "physics.dynamics",
    "jacobi_integral": "physics.dynamics",
    "potential_energy": "physics.dynamics",
    "static_residual": "physics.dynamics",
    "tether_forces": "physics.dynamics",
    "vector_field": "physics.dynamics",
    "Coupling": "physics.elevator",
    "AnchorMotion": "physics.anchor",
    "Dampers": "physics.dampers",
    "ReversingSpeedProfile": "physics.profiles",
    "Suppression": "physics.suppression",
    "Equilibrium": "equilibrium.chain",
    "EquilibriumError": "equilibrium.chain",
    "EquilibriumStatus": "equilibrium.chain",
    "LatitudeError": "equilibrium.chain",
    "NoEquilibriumError": "equilibrium.chain",
    "closure_residual": "equilibrium.chain",
    "max_latitude": "equilibrium.feasibility",
    "solve_equilibrium": "equilibrium.uniform",
    "ModalError": "modal.eigen",
    "ModalResult": "modal.analysis",
    "ModalWarning": "modal.eigen",
    "modal_analysis": "modal.analysis",
    "modal_table": "modal.analysis",
    "mode_periods": "modal.periods",
    "TetherParams": "physics.params",
    "Simulation": "simulation.free",
    "RunResult": "simulation.outcome",
    "simulate": "simulation.free",
    "SimState": "integrate.state",
    "TaperEquilibrium": "equilibrium.taper",
    "solve_taper": "equilibrium.taper",
    "TetherDeviation": "physics.dynamics",
    "initial_state": "integrate.state",
    "CaseList": "sweeps",
    "Grid": "sweeps",
    "load_sweep": "sweeps",
    "save_sweep": "sweeps",
    "sweep": "sweeps",
    "ClimbBatch": "simulation.batch",
    "equilibrium_sweep": "sweeps.runs",
    "SolveOptions": "integrate.options",
    "SaveOptions": "integrate.options",
    "RunOptions": "integrate.options",
    "Checks": "integrate.options",
}

__all__ = sorted(_EXPORTS)

if TYPE_CHECKING:  # what IDEs and type checkers see; at run time each name is imported on first use
    from .equilibrium.chain import (
        Equilibrium,
        EquilibriumError,
        EquilibriumStatus,
        LatitudeError,
        NoEquilibriumError,
        closure_residual,
    )
    from .equilibrium.feasibility import max_latitude
    from .equilibrium.taper import TaperEquilibrium, solve_taper
    from .equilibrium.uniform import solve_equilibrium
    from .integrate.checkpoints import CheckpointError
    from .integrate.chunks import Interrupted
    from .integrate.diagnosis import (
        EnergyDriftError,
        MaxStepsError,
        NonFiniteError,
        PhysicsError,
        SimulationError,
        StateBoundError,
    )
    from .integrate.options import Checks, RunOptions, SaveOptions, SolveOptions
    from .integrate.state import SimState, initial_state
    from .modal.analysis import ModalResult, modal_analysis, modal_table
    from .modal.eigen import ModalError, ModalWarning
    from .modal.periods import mode_periods
    from .physics.anchor import AnchorMotion
    from .physics.climber import Climber
    from .physics.constants import J2_EARTH, Earth
    from .physics.control import PIGains, ShapedSpeedProfile, SpeedProfile
    from .physics.dampers import Dampers
    from .physics.dynamics import (
        TetherDeviation,
        TetherState,
        TetherSystem,
        accelerations,
        jacobi_integral,
        potential_energy,
        static_residual,
        tether_forces,
        vector_field,
    )
    from .physics.elevator import Coupling
    from .physics.params import TetherParams
    from .physics.profiles import ReversingSpeedProfile
    from .physics.suppression import Suppression
    from .physics.tides import Tides
    from .simulation.batch import ClimbBatch
    from .simulation.climb_result import Climb
    from .simulation.climb_setup import paper_climber
    from .simulation.climbing import climb
    from .simulation.free import Simulation, simulate
    from .simulation.objective import (
        ClimbOutputs,
        ClimbProblem,
        climb_jvp,
        climb_outputs,
        climb_value_and_grad,
    )
    from .simulation.outcome import RunResult
    from .sweeps import CaseList, Grid, load_sweep, save_sweep, sweep
    from .sweeps.runs import equilibrium_sweep


#: submodules reachable as attributes before they are imported (``tj.design.design_taper``)
_SUBMODULES = ("design",)


def __getattr__(name):
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'tether_jax' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS) | set(_SUBMODULES))
