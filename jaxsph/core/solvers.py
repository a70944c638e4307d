"""Pressure solvers: objects passed in ``Config.solver`` (not strings switched on inside)."""
from __future__ import annotations

import dataclasses


class Solver:
    """Base class of the pressure solvers; the time step itself lives in ``step.py``."""

    name = "solver"

    def to_dict(self) -> dict:
        return {"name": self.name, **dataclasses.asdict(self)}


@dataclasses.dataclass(frozen=True)
class IterativeSESPH(Solver):
    """Iterative state-equation SPH (Koschier et al. 2019, SPH tutorial, §4).

    Each step predicts v* = v + Δt(a_visc + g), then repeats ``iterations`` times:
    ρ* = ρ + Δt Σ_j m_j (v*_i − v*_j)·∇W_ij, p = k(ρ*/ρ0 − 1)⁺, v* += Δt a_p(p).
    A rigid wheel is corrected in the same iterations (see ``step.make_step``).

    Bound: each iteration removes about the pressure gain α of the remaining error (the
    scenario defaults pick α = 0.5), so with the default 10 iterations the mean density
    error stays below 1 % every step (tested for the dam break and the waterwheel; single
    particles at a splash or impact can briefly reach ~10 %, reported as
    ``density_error_max``).

    Attributes:
        iterations: the fixed, static number of pressure iterations (reverse-mode
            differentiable: a ``lax.fori_loop`` with static trip count).
        tolerance: if set, stop early once the mean density error (ρ*/ρ0 − 1)⁺ is at most
            this fraction, with ``iterations`` as the cap. This uses ``lax.while_loop`` and
            is **forward-only**: ``jax.grad`` raises; ``jax.jvp`` works.
    """

    iterations: int = 10
    tolerance: float | None = None
    name = "sesph"

    def __post_init__(self):
        if int(self.iterations) != self.iterations or self.iterations < 1:
            raise ValueError(f"iterations={self.iterations!r} must be a positive integer")
        if self.tolerance is not None and not self.tolerance > 0:
            raise ValueError(f"tolerance={self.tolerance!r} must be > 0 (a fraction, e.g. 1e-3)")

    def to_dict(self):
        return {"name": self.name, "iterations": self.iterations, "tolerance": self.tolerance}


@dataclasses.dataclass(frozen=True)
class BasicSESPH(Solver):
    """Basic (non-iterative) SESPH: p = k(ρ/ρ0 − 1)⁺ from the current density, one force pass."""

    name = "basic"

    def to_dict(self):
        return {"name": self.name}


SOLVERS = {"sesph": IterativeSESPH, "basic": BasicSESPH}


def get_solver(solver, **options) -> Solver:
    """A Solver from a name ('sesph', 'basic'), a dict from ``to_dict``, or an instance."""
    if isinstance(solver, Solver):
        return solver
    if isinstance(solver, dict):
        d = dict(solver)
        return get_solver(d.pop("name"), **d)
    if isinstance(solver, str) and solver.lower() in SOLVERS:
        return SOLVERS[solver.lower()](**options)
    raise ValueError(
        f"unknown solver {solver!r}: choose one of {sorted(SOLVERS)} or pass a Solver instance"
    )
