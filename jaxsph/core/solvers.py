"""Pressure solvers: objects passed in ``Config.solver`` (not strings switched on inside).

The time step (``step.make_step``) hands each step's pressure solve to the solver as a
``PressureProblem`` and takes back a ``PressureResult``: a solver owns its pressure loop,
and a new one (a subclass of ``Solver`` with a ``solve`` method) runs through
``rollout``/``simulate`` without any change to the package. The problem's methods give the
building blocks — predicted density, state equation, pressure acceleration and the
coupled rigid body's update — so a solver need not know whether a wheel is present.
"""
from __future__ import annotations

import abc
import dataclasses

import jax
import jax.numpy as jnp
from jax import lax

from . import adjoint as adjoint_, physics
from . import wall_pressure as wall_pressure_
from .coupling import EmptyCoupling, RigidCoupling
from .pairs import Pairs
from .pytree import pytree_dataclass, static_field


@pytree_dataclass
class PressureProblem:
    """One step's pressure solve, after viscosity and gravity (N fluid particles, D dims).

    Velocities are corrected as ``v ← v + Δt a_p(p)`` (SPH tutorial, Koschier et al. 2019,
    §4); the rigid body is corrected with the same pressure through ``body``.

    Attributes:
        pairs: this step's ``Pairs`` (neighbours within H, order
            [fluid | body samples | walls | dummy]).
        rho: (N,) density of this step, kg/m^D (the ρ_i of every a_p of the step).
        v_star: (N, D) predicted velocity v* = v + Δt(a_visc + g), m/s.
        div_walls: (N,) Σ_b Ψ_b v_b·∇W_ib of the walls (the body's part is ω·t_w, added by
            ``body.divergence``), kg/(m^D s).
        stiffness: k, Pa (scalar). rest_density: ρ0, kg/m^D (scalar).
        body: the ``RigidCoupling`` of the step (``EmptyCoupling`` without a wheel).
        dt: time step, s (a float, or a traced scalar with an adaptive time step).
        boundary_pressure: 'akinci', 'mirror' or 'adami' (static; see ``Config``).
        pressure_clamp, clamp_width: the state equation's p ≥ 0 rule, 'hard', 'smooth' or 'none',
            and the smooth one's width ε (static; see ``physics.state_equation``). The step
            builds the problem with the defaults; a solver sets its own with
            ``Solver.bind`` (``Config.pressure_clamp`` reaches the step through the solver).
        adjoint: 'custom' or 'autodiff' (static): how reverse mode transposes the
            fluid–fluid pair sums of ``predicted_density`` and ``pressure_acceleration``
            (``core.adjoint``); values are the same either way. Set by ``Solver.bind``.
        wall: with boundary_pressure='adami', the step's ``wall_pressure.WallPressure``: each
            pressure also acts through the samples' pressure extrapolated from it (the
            head acted already, in v*); None otherwise.
    """

    pairs: Pairs
    rho: jax.Array
    v_star: jax.Array
    div_walls: jax.Array
    stiffness: jax.Array
    rest_density: jax.Array
    body: RigidCoupling | EmptyCoupling
    dt: jax.Array
    boundary_pressure: str = static_field()
    pressure_clamp: str = static_field(default="hard")
    clamp_width: float = static_field(default=physics.DEFAULT_CLAMP_WIDTH)
    adjoint: str = static_field(default="autodiff")
    wall: wall_pressure_.WallPressure | None = None

    def predicted_density(self, v, omega):
        """ρ* = ρ + Δt Σ_j m_j (v_i − v_j)·∇W_ij, kg/m^D, (N,), for fluid velocities ``v``
        (N, D), m/s, and body angular velocity ``omega``, rad/s."""
        div_b = self.body.divergence(self.div_walls, omega)
        rate = (adjoint_.velocity_divergence_rate if self.adjoint == "custom"
                else physics.velocity_divergence_rate)
        return self.rho + self.dt * rate(self.pairs, v, div_b)

    def pressure(self, rho_star):
        """p = k(ρ*/ρ0 − 1)⁺, Pa, (N,) (hard or smooth clamp: ``pressure_clamp``)."""
        return physics.state_equation(rho_star, self.stiffness, self.rest_density,
                                      self.pressure_clamp, self.clamp_width)

    def sample_pressure(self, p):
        """(N + M + 1,) the boundary samples' pressure of fluid pressure ``p`` (N,), Pa,
        by list index ('adami': the part linear in p; None for the other rules)."""
        return None if self.wall is None else self.wall.sample_pressure(self.pairs, p)

    def pressure_acceleration(self, p, p_samples=None):
        """a_p (N, D), m/s², of pressure ``p`` (N,) at this step's density (with 'adami'
        through the samples' ``p_samples`` too, computed from ``p`` if not given)."""
        accel = (adjoint_.pressure_acceleration if self.adjoint == "custom"
                 else physics.pressure_acceleration)
        a = accel(self.pairs, p, self.rho, self.boundary_pressure)
        if self.wall is None:
            return a
        p_samples = self.sample_pressure(p) if p_samples is None else p_samples
        return a + wall_pressure_.pair_acceleration(self.pairs, p_samples, self.rho)

    def apply_pressure(self, v, omega, p):
        """Fluid velocity v + Δt a_p(p) and body ω after pressure ``p`` acted for Δt."""
        p_samples = self.sample_pressure(p)
        return (v + self.dt * self.pressure_acceleration(p, p_samples),
                self.body.update_omega(omega, p, self.rho, p_samples))

    def correct(self, v, omega, rho_star):
        """One SESPH correction from density ``rho_star``: (v, ω, the pressure p used)."""
        p = self.pressure(rho_star)
        v, omega = self.apply_pressure(v, omega, p)
        return v, omega, p

    def density_error(self, rho_star):
        """Mean over the fluid of (ρ*/ρ0 − 1)⁺ (a fraction), scalar."""
        return jnp.mean(jnp.maximum(rho_star / self.rest_density - 1.0, 0.0))


@pytree_dataclass
class PressureResult:
    """What a pressure solve returns (N fluid particles, D dims).

    Attributes:
        v: (N, D) fluid velocity at the end of the step, m/s.
        omega: angular velocity of the body at the end of the step, rad/s (scalar).
        p: (N,) the pressure that acted over the step, Pa (iterative SESPH: the sum of the
            iterates); it gives the body's pressure force and torque.
        rho: (N,) the density the reported density error is taken of (iterative SESPH:
            the last predicted density), kg/m^D.
        iterations: pressure iterations used (int32 scalar).
    """

    v: jax.Array
    omega: jax.Array
    p: jax.Array
    rho: jax.Array
    iterations: jax.Array


class Solver(abc.ABC):
    """Base class of the pressure solvers: frozen, hashable dataclasses (``Config`` is a
    jit static argument) with a ``solve`` method and a ``name``.

    A solver that declares the dataclass fields ``pressure_clamp`` and ``clamp_width`` (as
    both built-in ones do) takes ``Config.pressure_clamp``: ``Config`` sets them through
    ``with_pressure_clamp``, and ``solve`` applies them with ``bind``. One without them
    keeps the hard clamp (and ``Config`` refuses a smooth one for it).

    Likewise a solver with an ``adjoint`` field ('autodiff', the built-in solvers' default,
    or 'custom') hands it to the problem in ``bind``: it picks how reverse mode goes
    through the pressure loop (``core.adjoint``), never the values. One without it gets
    JAX's own transposes.
    """

    name = "solver"
    pressure_clamp = "hard"
    clamp_width = physics.DEFAULT_CLAMP_WIDTH
    adjoint = "autodiff"

    def bind(self, problem: PressureProblem) -> PressureProblem:
        """``problem`` with this solver's state-equation clamp and adjoint (unchanged when
        they are the problem's already)."""
        if (problem.pressure_clamp, problem.clamp_width, problem.adjoint) == (
                self.pressure_clamp, self.clamp_width, self.adjoint):
            return problem
        return dataclasses.replace(problem, pressure_clamp=self.pressure_clamp,
                                   clamp_width=self.clamp_width, adjoint=self.adjoint)

    def with_pressure_clamp(self, clamp: str, width: float) -> "Solver":
        """This solver with the state-equation clamp ``clamp`` ('hard', 'smooth' or 'none') of
        width ``width`` (a density-error fraction); ValueError if it cannot take one."""
        if (clamp, width) == (self.pressure_clamp, self.clamp_width):
            return self
        names = {f.name for f in dataclasses.fields(self)} if dataclasses.is_dataclass(self) \
            else set()
        if not {"pressure_clamp", "clamp_width"} <= names:
            raise ValueError(f"solver {self.name!r} ({type(self).__name__}) has no "
                             "pressure_clamp/clamp_width fields: it always uses the hard clamp; "
                             "declare them (and call self.bind(problem) in solve) to offer "
                             f"pressure_clamp={clamp!r}")
        return dataclasses.replace(self, pressure_clamp=clamp, clamp_width=width)

    @abc.abstractmethod
    def solve(self, problem: PressureProblem) -> PressureResult:
        """Solve one step's pressure problem (traced inside the step's jit)."""

    def to_dict(self) -> dict:
        return {"name": self.name, **dataclasses.asdict(self)}


@dataclasses.dataclass(frozen=True)
class IterativeSESPH(Solver):
    """Iterative state-equation SPH (Koschier et al. 2019, SPH tutorial, §4).

    Each step predicts v* = v + Δt(a_visc + g), then repeats ``iterations`` times:
    ρ* = ρ + Δt Σ_j m_j (v*_i − v*_j)·∇W_ij, p = k(ρ*/ρ0 − 1)⁺, v* += Δt a_p(p).
    A rigid wheel is corrected in the same iterations (``PressureProblem.correct``).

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
        adjoint: 'autodiff' (default) or 'custom': reverse mode through the loop's
            fluid–fluid pair sums by gathers (``core.adjoint``: the divergence and the
            pressure gradient are each other's negative transposes on symmetric rows) or
            by JAX's scatter-add transposes. Same values and first derivatives (to
            round-off); 'custom' saves ~5 % of a reverse-mode step (measured,
            experiments/adjoint_speed.py) but gives wrong second derivatives (Hessians),
            so it is opt-in.
    """

    iterations: int = 10
    tolerance: float | None = None
    pressure_clamp: str = "hard"
    clamp_width: float = physics.DEFAULT_CLAMP_WIDTH
    adjoint: str = "autodiff"
    name = "sesph"

    def __post_init__(self):
        if int(self.iterations) != self.iterations or self.iterations < 1:
            raise ValueError(f"iterations={self.iterations!r} must be a positive integer")
        if self.tolerance is not None and not self.tolerance > 0:
            raise ValueError(f"tolerance={self.tolerance!r} must be > 0 (a fraction, e.g. 1e-3)")
        check_clamp(self.pressure_clamp, self.clamp_width)
        adjoint_.check_adjoint(self.adjoint)

    def to_dict(self):
        return {"name": self.name, "iterations": self.iterations, "tolerance": self.tolerance,
                **_adjoint_entry(self)}

    def solve(self, problem: PressureProblem) -> PressureResult:
        problem = self.bind(problem)
        v_star, omega_star = problem.v_star, problem.body.omega_star
        rho_star = problem.predicted_density(v_star, omega_star)

        # Each iteration's pressure only removes the remaining error, so the pressure
        # that acted over the step is the sum of the iterates (a_p is linear in p for
        # the fixed ρ_i of this step): that sum is what we store and report. The wheel
        # is corrected in the same iterations, so fluid and wheel see each other's
        # latest velocity (two-way coupling inside the pressure loop).
        def body_fn(carry):
            v, omega, rho_s, p_sum, it = carry
            v, omega, p = problem.correct(v, omega, rho_s)
            return v, omega, problem.predicted_density(v, omega), p_sum + p, it + 1

        carry = (v_star, omega_star, rho_star, jnp.zeros_like(problem.rho),
                 jnp.asarray(0, jnp.int32))
        if self.tolerance is None:
            carry = lax.fori_loop(0, self.iterations, lambda _, c: body_fn(c), carry)
        else:
            def keep_going(carry):
                it = carry[4]
                return ((it < self.iterations)
                        & ((it == 0) | (problem.density_error(carry[2]) > self.tolerance)))

            carry = lax.while_loop(keep_going, body_fn, carry)
        v, omega, rho_star, p_sum, iterations = carry
        return PressureResult(v=v, omega=omega, p=p_sum, rho=rho_star, iterations=iterations)


@dataclasses.dataclass(frozen=True)
class BasicSESPH(Solver):
    """Basic (non-iterative) SESPH: p = k(ρ/ρ0 − 1)⁺ from the current density, one force pass.

    ``adjoint``: as ``IterativeSESPH.adjoint`` (here one pressure gradient per step)."""

    pressure_clamp: str = "hard"
    clamp_width: float = physics.DEFAULT_CLAMP_WIDTH
    adjoint: str = "autodiff"
    name = "basic"

    def __post_init__(self):
        check_clamp(self.pressure_clamp, self.clamp_width)
        adjoint_.check_adjoint(self.adjoint)

    def to_dict(self):
        return {"name": self.name, **_adjoint_entry(self)}

    def solve(self, problem: PressureProblem) -> PressureResult:
        problem = self.bind(problem)
        # The pressure of the current density, once: the density error reported is ρ's.
        v, omega, p = problem.correct(problem.v_star, problem.body.omega_star, problem.rho)
        return PressureResult(v=v, omega=omega, p=p, rho=problem.rho,
                              iterations=jnp.asarray(1, jnp.int32))


def _adjoint_entry(solver) -> dict:
    """{'adjoint': …} for ``to_dict`` when not the default (files of default runs unchanged)."""
    return {} if solver.adjoint == "autodiff" else {"adjoint": solver.adjoint}


def check_clamp(clamp, width) -> None:
    """ValueError unless ``clamp`` is one of ``physics.PRESSURE_CLAMPS`` and ``width`` a
    density-error fraction in (0, 1)."""
    if not isinstance(clamp, str) or clamp not in physics.PRESSURE_CLAMPS:
        raise ValueError(f"pressure_clamp={clamp!r}: choose one of {list(physics.PRESSURE_CLAMPS)} "
                         "('hard' = max(p, 0), 'smooth' = a softplus of width pressure_clamp_width, "
                         "'none' = no clamp, for flows without a free surface)")
    ok = isinstance(width, (int, float)) and not isinstance(width, bool) and 0 < width < 1
    if not ok:
        raise ValueError(f"pressure_clamp_width={width!r} must be a density-error fraction in "
                         f"(0, 1), e.g. {physics.DEFAULT_CLAMP_WIDTH:g}")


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
