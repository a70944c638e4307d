"""jaxsph: differentiable iterative-SESPH fluids in JAX.

Quick use::

    import jaxsph
    case = jaxsph.dambreak(dim=2, dx=0.02)
    final_state, obs = jaxsph.rollout(case, case.params, n_steps=200)
    result = jaxsph.simulate(case, t_end=0.5, out="runs/db.h5")
"""
from .version import __version__

from .errors import NeighbourOverflowError, SimulationError
# core: the physics
from .core.config import Config, check_time_step, max_stable_dt, pressure_gain
from .core.kernels import CubicSpline, Kernel, WendlandC2, get_kernel
from .core.probes import Probes, wall_probe
from .core.rigid import RigidBody, WheelState
from .core.solvers import (BasicSESPH, IterativeSESPH, PressureProblem, PressureResult, Solver,
                           get_solver)
from .core.state import BoundaryState, FluidState, Observables, Params, ProbeObservables, State
# scenes: cases, builders, scene files
from .scenes.builders import Case, custom, dambreak, hydrostatic_tank, make_case, waterwheel
from .scenes.cavity import lid_driven_cavity
from .scenes.channels import couette, poiseuille
from .scenes.numerics import Numerics
from .scenes.probing import with_probes
from .scenes.registry import rebuild_case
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
from .run.rollout import (AutoCheckpoint, CheckpointScheme, NestedCheckpoint, NoCheckpoint,
                          StepCheckpoint, rollout)
from .run.sensitivity import Sensitivity, sensitivity
from .run.simulate import RunResult, resume, simulate

__all__ = [
    "AutoCheckpoint", "BasicSESPH", "BoundaryState", "Case", "CheckpointScheme", "Config",
    "CubicSpline", "EnsembleGradient", "FitResult", "FluidState", "IterativeSESPH", "Kernel",
    "MeshWheel", "NeighbourOverflowError", "NestedCheckpoint", "NoCheckpoint", "Numerics",
    "Observables", "PaddleWheel", "Params", "PressureProblem", "PressureResult",
    "ProbeObservables", "Probes", "RigidBody", "RunResult", "Sensitivity", "SimulationError",
    "Solver", "State", "StepCheckpoint", "Trajectory", "TrajectoryWriter", "WendlandC2",
    "WheelState",
    "__version__", "check_time_step", "check_wheel_design", "couette", "custom", "dambreak",
    "design_neighbours", "ensemble", "ensemble_gradient", "fit", "fit_reference", "get_kernel",
    "get_solver", "hydrostatic_tank", "lid_driven_cavity", "load_case", "load_scene",
    "make_case", "martin_moyce", "max_stable_dt", "poiseuille", "pressure_gain",
    "read_trajectory", "rebuild_case", "resume", "rollout", "sensitivity", "simulate",
    "stack_params", "surge_front", "sweep", "taylor_green", "wall_probe", "waterwheel",
    "wheel_design", "wheel_design_value_and_grad", "with_probes",
]
