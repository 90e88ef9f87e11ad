"""tether_jax: a differentiable lumped-mass simulator of space-elevator tethers.

Implements Wang, Cui, Fan & Liu, "Modal and Dynamic Analysis of a Tether for a
Nonequatorial Space Elevator", IEEE Access 6 (2018). float64 is enabled on
import: positions of 1e8 m and displacements of 1 m need it.

The public names below are imported on first use (PEP 562), so that
``import tether_jax`` costs only JAX's own import and a command that needs the
equilibrium alone never loads the integrators, the eigen-solvers or matplotlib.
"""

import importlib

import jax

jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"

#: public name -> the submodule that defines it
_EXPORTS = {
    "CheckpointError": "checkpoints",
    "Interrupted": "chunks",
    "climb": "climbing",
    "paper_climber": "climbing",
    "Climber": "climb_dynamics",
    "Climb": "climb_result",
    "ClimbOutputs": "climb_objective",
    "ClimbProblem": "climb_objective",
    "climb_jvp": "climb_objective",
    "climb_outputs": "climb_objective",
    "climb_value_and_grad": "climb_objective",
    "Earth": "constants",
    "J2_EARTH": "constants",
    "Tides": "tides",
    "PIGains": "control",
    "ShapedSpeedProfile": "control",
    "SpeedProfile": "control",
    "EnergyDriftError": "diagnosis",
    "MaxStepsError": "diagnosis",
    "NonFiniteError": "diagnosis",
    "PhysicsError": "diagnosis",
    "SimulationError": "diagnosis",
    "StateBoundError": "diagnosis",
    "TetherState": "dynamics",
    "TetherSystem": "dynamics",
    "accelerations": "dynamics",
    "jacobi_integral": "dynamics",
    "potential_energy": "dynamics",
    "static_residual": "dynamics",
    "tether_forces": "dynamics",
    "vector_field": "dynamics",
    "Coupling": "elevator",
    "Equilibrium": "equilibrium",
    "EquilibriumError": "equilibrium",
    "EquilibriumStatus": "equilibrium",
    "LatitudeError": "equilibrium",
    "NoEquilibriumError": "equilibrium",
    "closure_residual": "equilibrium",
    "max_latitude": "equilibrium",
    "solve_equilibrium": "equilibrium",
    "ModalError": "modal",
    "ModalResult": "modal",
    "ModalWarning": "modal",
    "modal_analysis": "modal",
    "modal_table": "modal",
    "mode_periods": "modal",
    "TetherParams": "params",
    "Simulation": "simulation",
    "simulate": "simulation",
    "SimState": "state",
    "TaperEquilibrium": "taper",
    "solve_taper": "taper",
    "TetherDeviation": "state",
    "initial_state": "state",
    "CaseList": "sweeps",
    "Grid": "sweeps",
    "load_sweep": "sweeps",
    "save_sweep": "sweeps",
    "sweep": "sweeps",
    "ClimbBatch": "climb_batch",
    "equilibrium_sweep": "batching",
}

__all__ = sorted(_EXPORTS)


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
