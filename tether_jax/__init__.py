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
    "CheckpointError": "integrate.checkpoints",
    "Interrupted": "integrate.chunks",
    "climb": "simulation.climbing",
    "paper_climber": "simulation.climbing",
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
    "Equilibrium": "equilibrium.uniform",
    "EquilibriumError": "equilibrium.uniform",
    "EquilibriumStatus": "equilibrium.uniform",
    "LatitudeError": "equilibrium.uniform",
    "NoEquilibriumError": "equilibrium.uniform",
    "closure_residual": "equilibrium.uniform",
    "max_latitude": "equilibrium.uniform",
    "solve_equilibrium": "equilibrium.uniform",
    "ModalError": "modal.analysis",
    "ModalResult": "modal.analysis",
    "ModalWarning": "modal.analysis",
    "modal_analysis": "modal.analysis",
    "modal_table": "modal.analysis",
    "mode_periods": "modal.analysis",
    "TetherParams": "physics.params",
    "Simulation": "simulation.free",
    "simulate": "simulation.free",
    "SimState": "integrate.state",
    "TaperEquilibrium": "equilibrium.taper",
    "solve_taper": "equilibrium.taper",
    "TetherDeviation": "integrate.state",
    "initial_state": "integrate.state",
    "CaseList": "sweeps",
    "Grid": "sweeps",
    "load_sweep": "sweeps",
    "save_sweep": "sweeps",
    "sweep": "sweeps",
    "ClimbBatch": "simulation.batch",
    "equilibrium_sweep": "integrate.batching",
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
