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
            and the smooth one's width ε (static; see ``physics.state_equation``): the
            step sets them from ``Config.pressure_clamp`` and ``Config.pressure_clamp_width``.
        adjoint: 'custom' or 'autodiff' (static): how reverse mode transposes the
            fluid–fluid pair sums of ``predicted_density`` and ``pressure_acceleration``
            (``core.adjoint``); values are the same either way. From ``Config.adjoint``.
        wall: with boundary_pressure='adami', the step's ``wall_pressure.WallPressure``: each
            pressure also acts through the samples' pressure extrapolated from it (the
            head acted already, in v*); None otherwise.
        mass: the fluid particles' mass, kg (kg/m in 2D; scalar), for solvers that need
            the diagonal of the pressure system (``diagonal``); None if not given.
        p_previous: (N,) the pressure that acted over the last step, Pa: a warm-started
            solver's start (``IISPH.warm_start``); None if not given.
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
    mass: jax.Array | None = None
    p_previous: jax.Array | None = None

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

    def diagonal(self):
        """d_i = −∂ρ*_i/∂p_i, the density a unit pressure at i alone takes from i over the
        step, (N,), (kg/m^D)/Pa: the diagonal of the pressure system
        (IISPH's −a_ii, Ihmsen et al. 2014; SPH tutorial, Koschier et al. 2019, §4.3).

        With a_p(p) as ``pressure_acceleration`` and ρ* as ``predicted_density``, a pressure
        p_i at i alone moves i by Δv_i = −Δt p_i/ρ_i² (G_i + c G_i^b) and each fluid
        neighbour f by Δv_f = Δt m p_i/ρ_i² ∇W_if, so
        d_i = Δt²/ρ_i² [(G_i + c G_i^b)·G_i + m Σ_f m_f |∇W_if|²] with G_i = Σ_j m_j∇W_ij,
        G_i^b its boundary part and c the rule's extra boundary weight (mirror 1, else 0).
        The rigid bodies' response and 'adami''s extrapolated sample pressure are left out:
        the diagonal only scales each particle's correction, the residual is exact.
        """
        if self.mass is None:
            raise ValueError("this solver needs the fluid particle mass (PressureProblem.mass)")
        pairs = self.pairs
        extra = physics.BOUNDARY_PRESSURE[self.boundary_pressure]
        own = jnp.sum((pairs.grad_sum + extra * pairs.grad_sum_boundary) * pairs.grad_sum, -1)
        cross = self.mass * jnp.einsum("nkd,nkd->n", pairs.m_grad_w_fluid, pairs.grad_w)
        return self.dt**2 * (own + cross) / self.rho**2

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


#: Pressure gain (see ``config.pressure_gain``) the iterative solver's default stiffness is
#: chosen for: each iteration removes about this fraction of the density error.
DEFAULT_GAIN = 0.5
#: Default sound speed of the basic solver as a multiple of the expected flow speed
#: (weakly compressible rule of thumb: density error ~ (v/c)² ≈ 1 %).
BASIC_MACH_FACTOR = 10.0


def _check_loop(iterations, tolerance):
    """The iterative solvers' ``iterations`` (a positive integer) and ``tolerance`` (None
    or > 0), a ValueError naming the bad one."""
    if int(iterations) != iterations or iterations < 1:
        raise ValueError(f"iterations={iterations!r} must be a positive integer")
    if tolerance is not None and not tolerance > 0:
        raise ValueError(f"tolerance={tolerance!r} must be > 0 (a fraction, e.g. 1e-3)")


def iterate(body_fn, carry, iterations: int, tolerance, error):
    """The iterative solvers' loop over ``carry`` (…, iteration count last): ``iterations``
    passes of ``body_fn`` (``lax.fori_loop``, reverse-mode differentiable), or with a
    ``tolerance`` passes until ``error(carry)`` is at most it, at least one and at most
    ``iterations`` (``lax.while_loop``: forward only)."""
    if tolerance is None:
        return lax.fori_loop(0, iterations, lambda _, c: body_fn(c), carry)

    def keep_going(c):
        it = c[-1]
        return (it < iterations) & ((it == 0) | (error(c) > tolerance))

    return lax.while_loop(keep_going, body_fn, carry)


class Solver(abc.ABC):
    """Base class of the pressure solvers: frozen, hashable dataclasses (``Config`` is a
    jit static argument) with a ``solve`` method and a ``name``.

    The problem a solver gets carries the configuration's state-equation clamp and adjoint
    (``PressureProblem.pressure_clamp``, ``.adjoint``): its methods apply them, so a
    solver need not know either. A solver also says which stiffness it wants when none is
    given (``default_stiffness``): the default is the iterative rule, a pressure gain of
    ``DEFAULT_GAIN`` per correction at the run's time step.
    """

    name = "solver"
    #: Whether the pressure solve uses the stiffness k (``Params.stiffness``): then k's
    #: sound speed limits the time step (``config.max_stable_dt``, ``adaptive_dt``,
    #: ``check_time_step``). IISPH sets its own per-particle gain: no such limit.
    uses_stiffness = True

    @abc.abstractmethod
    def solve(self, problem: PressureProblem) -> PressureResult:
        """Solve one step's pressure problem (traced inside the step's jit)."""

    def default_stiffness(self, rest_density: float, v_ref: float, gain_stiffness) -> float:
        """The stiffness k (Pa) a scene takes when none is given, for rest density ρ0
        (kg/m^D) and the expected flow speed ``v_ref`` (m/s); ``gain_stiffness(α)`` is the k
        whose pressure gain is α at the run's dt (``config.stiffness_for_gain``)."""
        return gain_stiffness(DEFAULT_GAIN)

    def stiffness_rule(self, v_ref: float) -> str | None:
        """Words for the inputs ``default_stiffness`` uses other than the time step (for
        messages), or None when it is matched to the time step."""
        return None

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

    How reverse mode goes through the loop's pair sums is ``Config.adjoint`` ('custom':
    gathers, ``core.adjoint``, first derivatives only, no reliable speed gain; 'autodiff':
    JAX's own).
    """

    iterations: int = 10
    tolerance: float | None = None
    name = "sesph"

    def __post_init__(self):
        _check_loop(self.iterations, self.tolerance)

    def to_dict(self):
        return {"name": self.name, "iterations": self.iterations, "tolerance": self.tolerance}

    def solve(self, problem: PressureProblem) -> PressureResult:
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
        carry = iterate(body_fn, carry, self.iterations, self.tolerance,
                        lambda c: problem.density_error(c[2]))
        v, omega, rho_star, p_sum, iterations = carry
        return PressureResult(v=v, omega=omega, p=p_sum, rho=rho_star, iterations=iterations)


@dataclasses.dataclass(frozen=True)
class IISPH(Solver):
    """Implicit incompressible SPH (Ihmsen et al. 2014; SPH tutorial, Koschier et al. 2019,
    §4.3): relaxed Jacobi on the pressure Poisson equation, warm-started.

    Each step starts from w·p_prev, the pressure that acted over the last step times
    ``warm_start`` (v* += Δt a_p(w·p_prev)), then repeats: with ρ* the density the current
    total pressure p leaves,

        p_i ← max(p_i + ω (ρ*_i − ρ0)/d_i, 0),    v* += Δt a_p(p_new − p),

    ω = ``relaxation``, d_i the diagonal (``PressureProblem.diagonal``). It is the
    iterative SESPH loop with a stiffness of its own per particle, k_i = ω ρ0/d_i, on the
    total pressure instead of a sum of clamped increments — so a start or a step that
    over-pushes is taken back, and an isolated splash particle (small d_i, ρ* < ρ0) drops
    its pressure at once. The stiffness parameter is not used by the pressure solve, so
    it does not limit the time step either (``Solver.uses_stiffness``): the CFL and the
    viscous limits do.
    A rigid body is corrected with each change, as in ``IterativeSESPH``.

    Each iteration costs what an iterative-SESPH iteration costs (one pressure force and
    one divergence over the pairs); the warm start adds one pressure force per step.

    Attributes:
        iterations: the fixed, static number of iterations (differentiable in reverse
            mode, ``lax.fori_loop``); the cap with a ``tolerance``.
        tolerance: if set, stop once the mean residual is at most this fraction: over the
            fluid, |ρ*/ρ0 − 1| where p > 0 and (ρ*/ρ0 − 1)⁺ where p = 0 (two-sided: a
            particle still over-pressured counts, which the compression-only error of
            ``IterativeSESPH`` would miss). Forward only (``lax.while_loop``).
        relaxation: ω in (0, 1]; 0.5 as in the paper and SPlisHSPlasH.
        warm_start: w in [0, 1], the fraction of the last step's pressure each step
            starts from (SPlisHSPlasH's IISPH: 0.5; 0: from zero).
    """

    iterations: int = 10
    tolerance: float | None = None
    relaxation: float = 0.5
    warm_start: float = 0.5
    name = "iisph"
    uses_stiffness = False

    def __post_init__(self):
        _check_loop(self.iterations, self.tolerance)
        if (isinstance(self.relaxation, bool) or not isinstance(self.relaxation, (int, float))
                or not 0 < self.relaxation <= 1):
            raise ValueError(f"relaxation={self.relaxation!r} must be in (0, 1] (the Jacobi "
                             "relaxation ω; 0.5 is the paper's)")
        if (isinstance(self.warm_start, bool) or not isinstance(self.warm_start, (int, float))
                or not 0 <= self.warm_start <= 1):
            raise ValueError(f"warm_start={self.warm_start!r} must be a fraction in [0, 1] of "
                             "the last step's pressure (0: start from zero; 0.5 is "
                             "SPlisHSPlasH's)")

    def to_dict(self):
        return {"name": self.name, "iterations": self.iterations, "tolerance": self.tolerance,
                "relaxation": self.relaxation, "warm_start": self.warm_start}

    def residual(self, problem: PressureProblem, p, rho_star):
        """The mean two-sided residual of the class doc (a fraction), scalar."""
        e = rho_star / problem.rest_density - 1.0
        return jnp.mean(jnp.where(p > 0, jnp.abs(e), jnp.maximum(e, 0.0)))

    def solve(self, problem: PressureProblem) -> PressureResult:
        rho0 = problem.rest_density
        d = problem.diagonal()
        # k_i = ω ρ0/d_i; a particle without neighbours (d_i = 0) takes no pressure.
        has = d > 0
        k = self.relaxation * rho0 / jnp.where(has, d, 1.0)  # finite; unused where not has

        def total(p, rho_s):
            # p + k(ρ*/ρ0 − 1), clamped as a whole by the configuration's rule
            return jnp.where(has, physics.state_equation(
                rho_s + rho0 * p / k, k, rho0, problem.pressure_clamp,
                problem.clamp_width), 0.0)

        v, omega = problem.v_star, problem.body.omega_star
        p0 = jnp.zeros_like(problem.rho)
        if self.warm_start:  # static
            if problem.p_previous is None:
                raise ValueError("a warm-started solver needs the last step's pressure "
                                 "(PressureProblem.p_previous)")
            p0 = self.warm_start * problem.p_previous
            v, omega = problem.apply_pressure(v, omega, p0)

        def body_fn(carry):
            v, omega, rho_s, p, it = carry
            p_new = total(p, rho_s)
            v, omega = problem.apply_pressure(v, omega, p_new - p)
            return v, omega, problem.predicted_density(v, omega), p_new, it + 1

        carry = (v, omega, problem.predicted_density(v, omega), p0, jnp.asarray(0, jnp.int32))
        carry = iterate(body_fn, carry, self.iterations, self.tolerance,
                        lambda c: self.residual(problem, c[3], c[2]))
        v, omega, rho_star, p, iterations = carry
        return PressureResult(v=v, omega=omega, p=p, rho=rho_star, iterations=iterations)


@dataclasses.dataclass(frozen=True)
class BasicSESPH(Solver):
    """Basic (non-iterative) SESPH: p = k(ρ/ρ0 − 1)⁺ from the current density, one force pass.

    Its default stiffness is a sound speed ``BASIC_MACH_FACTOR`` × the expected flow
    speed, k = ρ0·(10·v_ref)² (density errors ~ (v/c)² ≈ 1 %)."""

    name = "basic"

    def to_dict(self):
        return {"name": self.name}

    def default_stiffness(self, rest_density: float, v_ref: float, gain_stiffness) -> float:
        return rest_density * (BASIC_MACH_FACTOR * v_ref) ** 2

    def stiffness_rule(self, v_ref: float) -> str | None:
        return f"v_ref={v_ref:g} m/s (k = ρ0·(10·v_ref)²)"

    def solve(self, problem: PressureProblem) -> PressureResult:
        # The pressure of the current density, once: the density error reported is ρ's.
        v, omega, p = problem.correct(problem.v_star, problem.body.omega_star, problem.rho)
        return PressureResult(v=v, omega=omega, p=p, rho=problem.rho,
                              iterations=jnp.asarray(1, jnp.int32))


SOLVERS = {"sesph": IterativeSESPH, "iisph": IISPH, "basic": BasicSESPH}


def get_solver(solver, **options) -> Solver:
    """A Solver from a name ('sesph', 'iisph', 'basic'), a dict from ``to_dict``, or an instance."""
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
