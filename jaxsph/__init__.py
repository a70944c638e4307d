"""jaxsph: differentiable iterative-SESPH fluids in JAX.

Quick use::

    import jaxsph
    case = jaxsph.dambreak(dim=2, dx=0.02)
    final_state, obs = jaxsph.rollout(case, case.params, n_steps=200)
    result = jaxsph.simulate(case, t_end=0.5, out="runs/db.h5")
"""
__version__ = "0.1.0"

from .config import Config, check_time_step, max_stable_dt, pressure_gain
from .driver import RunResult, simulate
from .ensemble import ensemble, stack_params, sweep
from .errors import NeighbourOverflowError, SimulationError
from .fit import FitResult, fit
from .kernels import CubicSpline, Kernel, WendlandC2, get_kernel
from .restart import load_case, resume
from .rollout import rollout
from .rigid import RigidBody, WheelState
from .scenarios import Case, dambreak, hydrostatic_tank, make_case, rebuild_case, waterwheel
from .solvers import BasicSESPH, IterativeSESPH, Solver, get_solver
from .state import BoundaryState, FluidState, Observables, Params, State
from .trajectory import Trajectory, TrajectoryWriter, read_trajectory
from .analysis import martin_moyce, surge_front

__all__ = [
    "BasicSESPH", "BoundaryState", "Case", "Config", "CubicSpline", "FitResult", "FluidState",
    "IterativeSESPH", "Kernel", "NeighbourOverflowError", "Observables", "Params", "RigidBody",
    "RunResult",
    "SimulationError", "Solver", "State", "Trajectory", "TrajectoryWriter", "WendlandC2",
    "check_time_step", "dambreak", "ensemble", "fit", "get_kernel", "get_solver", "hydrostatic_tank", "load_case", "make_case",
    "martin_moyce", "max_stable_dt", "pressure_gain", "read_trajectory", "rebuild_case",
    "resume", "rollout", "simulate", "stack_params", "surge_front", "sweep", "waterwheel", "WheelState",
]
