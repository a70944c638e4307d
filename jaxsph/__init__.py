"""jaxsph: differentiable iterative-SESPH fluids in JAX.

Quick use::

    import jaxsph
    case = jaxsph.dambreak(dim=2, dx=0.02)
    final_state, obs = jaxsph.rollout(case, case.params, n_steps=200)
    result = jaxsph.simulate(case, t_end=0.5, out="runs/db.h5")
"""
import importlib
import warnings

from .version import __version__

from .errors import NeighbourOverflowError, SimulationError
# core: the physics
from .core.config import Config
from .core.probes import Probes, wall_probe
from .core.rigid import WheelState
from .core.state import Observables, Params, State
# scenes: cases, builders, scene files
from .scenes.builders import Case, custom, dambreak, hydrostatic_tank, make_case, waterwheel
from .scenes.cavity import lid_driven_cavity
from .scenes.channels import couette, poiseuille
from .scenes.numerics import Numerics
from .scenes.open_channel import channel
from .scenes.probing import with_probes
from .scenes.registry import rebuild_case
from .scenes.river import river_wheel
from .scenes.vortex import taylor_green
from .scenes.wheels import MeshWheel, PaddleWheel
from .scenes.scenefile import load_scene
from .scenes.wheel_design import check_wheel_design, wheel_design, wheel_design_value_and_grad
# io: trajectories and restart
from .io.h5md import Trajectory, TrajectoryWriter, read_trajectory
from .io.restart import load_case
# run: rollouts, ensembles, the driver, fits
from .run.analysis import martin_moyce, surge_front
from .run.design import design_neighbours
from .run.ensemble import ensemble, stack_params, sweep
from .run.ensemble_gradient import EnsembleGradient, ensemble_gradient
from .run.fit import FitResult, fit, fit_reference
from .run.rollout import AutoCheckpoint, NestedCheckpoint, NoCheckpoint, StepCheckpoint, rollout
from .run.sensitivity import Sensitivity, sensitivity
from .run.simulate import RunResult, resume, simulate

__all__ = [
    "AutoCheckpoint", "Case", "Config", "EnsembleGradient", "FitResult", "MeshWheel",
    "NeighbourOverflowError", "NestedCheckpoint", "NoCheckpoint", "Numerics", "Observables",
    "PaddleWheel", "Params", "Probes", "RunResult", "Sensitivity", "SimulationError", "State",
    "StepCheckpoint", "Trajectory", "TrajectoryWriter", "WheelState", "__version__",
    "channel", "check_wheel_design", "couette", "custom", "dambreak", "design_neighbours",
    "ensemble", "ensemble_gradient", "fit", "fit_reference", "hydrostatic_tank",
    "lid_driven_cavity", "load_case", "load_scene", "make_case", "martin_moyce", "poiseuille",
    "read_trajectory", "rebuild_case", "resume", "river_wheel", "rollout", "sensitivity",
    "simulate", "stack_params", "surge_front", "sweep", "taylor_green", "wall_probe", "waterwheel", "wheel_design",
    "wheel_design_value_and_grad", "with_probes",
]


#: The second level: names for writing a solver, a kernel or a state by hand, and the
#: time-step limits, which live in their modules (``jaxsph.core.solvers`` …). ``jaxsph.X``
#: still finds them, with a DeprecationWarning naming the module.
SECOND_LEVEL = {
    "Solver": "jaxsph.core.solvers",
    "IterativeSESPH": "jaxsph.core.solvers",
    "BasicSESPH": "jaxsph.core.solvers",
    "PressureProblem": "jaxsph.core.solvers",
    "PressureResult": "jaxsph.core.solvers",
    "get_solver": "jaxsph.core.solvers",
    "Kernel": "jaxsph.core.kernels",
    "CubicSpline": "jaxsph.core.kernels",
    "WendlandC2": "jaxsph.core.kernels",
    "get_kernel": "jaxsph.core.kernels",
    "FluidState": "jaxsph.core.state",
    "BoundaryState": "jaxsph.core.state",
    "ProbeObservables": "jaxsph.core.state",
    "RigidBody": "jaxsph.core.rigid",
    "check_time_step": "jaxsph.core.config",
    "max_stable_dt": "jaxsph.core.config",
    "pressure_gain": "jaxsph.core.config",
    "CheckpointScheme": "jaxsph.core.checkpoints",
}


def __getattr__(name):
    module = SECOND_LEVEL.get(name)
    if module is None:
        raise AttributeError(f"module 'jaxsph' has no attribute {name!r}")
    warnings.warn(f"jaxsph.{name} is {module}.{name} now (jaxsph.* holds the names a "
                  f"notebook needs): import it from {module}", DeprecationWarning, stacklevel=2)
    return getattr(importlib.import_module(module), name)
