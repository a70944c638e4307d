"""jaxsph: differentiable iterative-SESPH fluids in JAX.

Quick use::

    import jaxsph
    case = jaxsph.dambreak(dim=2, dx=0.02)
    final_state, obs = jaxsph.rollout(case, case.params, n_steps=200)
    result = jaxsph.simulate(case, t_end=0.5, out="runs/db.h5")
"""
from .version import __version__

from .core.config import Config, check_time_step, max_stable_dt, pressure_gain
from .run.simulate import RunResult, simulate
from .run.ensemble import ensemble, stack_params, sweep
from .errors import NeighbourOverflowError, SimulationError
from .run.fit import FitResult, fit
from .core.kernels import CubicSpline, Kernel, WendlandC2, get_kernel
from .io.restart import load_case
from .run.simulate import resume
from .run.rollout import rollout
from .core.rigid import RigidBody, WheelState
from .scenes.builders import Case, dambreak, hydrostatic_tank, make_case, rebuild_case, waterwheel
from .core.solvers import BasicSESPH, IterativeSESPH, Solver, get_solver
from .core.state import BoundaryState, FluidState, Observables, Params, State
from .io.h5md import Trajectory, TrajectoryWriter, read_trajectory
from .run.analysis import martin_moyce, surge_front

__all__ = [
    "BasicSESPH", "BoundaryState", "Case", "Config", "CubicSpline", "FitResult", "FluidState",
    "IterativeSESPH", "Kernel", "NeighbourOverflowError", "Observables", "Params", "RigidBody",
    "RunResult",
    "SimulationError", "Solver", "State", "Trajectory", "TrajectoryWriter", "WendlandC2",
    "check_time_step", "dambreak", "ensemble", "fit", "get_kernel", "get_solver", "hydrostatic_tank", "load_case", "make_case",
    "martin_moyce", "max_stable_dt", "pressure_gain", "read_trajectory", "rebuild_case",
    "resume", "rollout", "simulate", "stack_params", "surge_front", "sweep", "waterwheel", "WheelState",
]
