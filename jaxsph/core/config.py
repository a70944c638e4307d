"""Static configuration (fixes shapes and code paths) and time-step limits."""
from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from .kernels import Kernel, get_kernel
from .periodic import check_periodic
from .physics import BOUNDARY_PRESSURE, VISCOSITY_CORRECTIONS, WALL_VISCOSITY
from .probes import as_probes
from .solvers import Solver, check_clamp, get_solver

#: Courant factor on the particle speed: dt ≤ CFL_FACTOR · dx / v_max.
CFL_FACTOR = 0.4
#: Bound on the pressure-correction gain α = (c·dt/dx)²·S̃ (see ``pressure_gain``); above ~1
#: the fixed-point pressure iteration (and the explicit basic solver) stops being stable.
MAX_PRESSURE_GAIN = 1.0
#: 'free': the wheel turns under the fluid's torque; 'prescribed': ω is held at its start value.
WHEEL_MOTIONS = ("free", "prescribed")
#: Viscous time-step limit dt ≤ VISCOUS_FACTOR · h²/ν with h = H/2 (the smoothing length; dx
#: for the default cubic spline). Morris et al. (1997) give 0.125; 0.1 was measured stable
#: for the explicit viscosity of ``physics.viscosity_acceleration`` (2D dam break, ν = 1 m²/s).
VISCOUS_FACTOR = 0.1
#: 'fixed': every step is ``Config.dt`` (differentiable; time = step·dt). 'adaptive': each
#: step takes the largest dt the CFL, viscous and sound-speed limits allow at the current
#: state, at most ``Config.dt`` (forward-only; see ``adaptive_dt``).
TIME_STEPS = ("fixed", "adaptive")
#: The adaptive CFL step is never below this fraction of ``Config.dt``: a flow 1 000× faster
#: than the speed the dt was chosen for has blown up (the NaN / escape checks stop it), and
#: the floor keeps the number of steps per simulated second bounded meanwhile.
MIN_ADAPTIVE_FRACTION = 1e-3
#: Largest value of a 32-bit signed integer: step counters and loop bounds are int32.
INT32_MAX = 2**31 - 1
#: Upper bounds of the integer settings (far above any sensible value, well inside int32).
MAX_ITERATIONS = 100_000
MAX_CHUNK_LENGTH = 1_000_000
#: The kernel support H must lie in [MIN_SUPPORT_FACTOR, MAX_SUPPORT_FACTOR]·dx: below, a
#: particle hardly sees its lattice neighbours; above, neighbour lists grow as (H/dx)^dim.
MIN_SUPPORT_FACTOR = 1.5
MAX_SUPPORT_FACTOR = 8.0
#: The neighbour-list skin may be at most this many dx, the capacity multiplier at most this.
MAX_SKIN_FACTOR = 10.0
MAX_CAPACITY_MULTIPLIER = 100.0


@dataclasses.dataclass(frozen=True)
class Config:
    """Static settings; hashable, so a Config can be a ``jit`` static argument.

    Attributes:
        dim: spatial dimension, 2 or 3.
        dx: particle spacing, m.
        dt: time step, s.
        support_radius: kernel support H, m (default 2·dx for the cubic spline, 3·dx for
            Wendland C2).
        kernel: a ``Kernel`` or a name ('cubic', 'wendland').
        solver: a ``Solver`` or a name ('sesph' = iterative SESPH, 'basic').
        chunk_length: steps per jitted chunk in ``simulate``.
        skin: neighbour-list skin, m (default 0.5·dx); the list is rebuilt only after some
            particle moved more than skin/2.
        capacity_multiplier: neighbour-list headroom over the initial pair count.
        boundary_pressure: 'mirror' (p_b = p_i, ρ_b = ρ_i: boundary term 2p_i/ρ_i², as in
            the SPH tutorial), 'akinci' (p_i/ρ_i², energy-consistent; Akinci et al. 2012) or
            'adami' ((p_i + p_b)/ρ_i² with each sample's p_b extrapolated from the fluid
            around it plus the head (g − a_b)·(x_b − x_f): Adami, Hu & Adams 2012,
            ``core.wall_pressure``).
            The same rule applies to the walls and the wheel.
        wheel_motion: 'free' (the fluid's torque turns the wheel) or 'prescribed' (ω stays
            at its initial value, e.g. 0 for a wheel held fixed; the torque is still reported).
        neighbour_backend: builder of the fluid neighbour rows: 'numba' (a compiled,
            multithreaded cell list on the host, called from jit: fastest on CPUs),
            'jax-cells' (a cell list inside XLA: for GPUs), 'kdtree' (scipy's cKDTree on the
            host), 'jax-md' (jax-md's cell list), or 'auto' (resolved at construction:
            'numba' when JAX runs on the CPU, 'kdtree' there without numba, else 'jax-cells').
        time_step: 'fixed' (every step is ``dt``: differentiable, time = step·dt) or
            'adaptive' (forward runs: each step's dt from the current state by
            ``adaptive_dt``, at most ``dt``; ``jax.grad``/``jax.jvp`` through it raise).
        pressure_clamp: how the state equation keeps p ≥ 0 (``physics.state_equation``):
            'hard' (max(·, 0), the default: the exact SESPH state equation) or 'smooth'
            (k·ε·softplus((ρ/ρ0 − 1)/ε): C^∞, so losses of the parameters are smooth
            enough for finite differences and optimisers at small steps). None: the
            solver's own (hard unless the solver was built with another). It is carried
            by the solver (``Solver.with_pressure_clamp``), which applies it.
        pressure_clamp_width: ε of the smooth clamp, a density-error fraction (default
            ``physics.DEFAULT_CLAMP_WIDTH`` = 1e-3); ignored by the hard clamp.
        probes: a ``core.probes.Probes`` (pressure/velocity probes, water-height gauges)
            read every step into the observables (``ProbeObservables``), or None (default;
            also what an empty set becomes). ``jaxsph.with_probes(case, probes)`` attaches
            them to a case, taking the gauges' floor and top from its tank.
        periodic: a tuple of ``dim`` bools, True for each periodic axis (default all
            False). Along such an axis the search box is the period (``make_case``'s
            [tank_lower, tank_upper)): positions are wrapped into it after each step and
            every pair displacement is the minimum image (``core.periodic``).
        shifting: particle-shifting coefficient A ≥ 0 (default 0: off): after each
            position update every fluid particle moves by δx = −A·H²·∇C (C the SPH colour
            field; tangential only at a free surface) and its velocity is corrected to the
            new place (``core.shifting``; Lind et al. 2012). Keeps the particles
            near-isotropic in flows with stagnation points (Taylor–Green); per step, so
            its effect per second grows as dt shrinks. Up to ``MAX_SHIFTING``.
        wall_viscosity: the velocity a wall or wheel sample shows the viscous term:
            'adami' (default: the no-slip ghost velocity 2v_b − ṽ_b of Adami, Hu & Adams
            2012, ṽ_b the Shepard mean of the fluid around the sample, so the wall drags
            the fluid as a no-slip wall at its face) or 'sample' (the sample's own
            velocity: the earlier rule, a wall that drags too little — plane Poiseuille
            reads 0.4–0.6 ν at H = 2dx; ``physics.adami_wall_velocity``). Pressure and
            divergence use the sample's own velocity either way.
        viscosity_correction: 'none' (default: the tutorial operator alone, whose response
            on an ordered lattice depends on the shear's direction: 0.68–1.38 κ on a square
            lattice, cubic spline, H = 2dx) or 'isotropic' (pair weights that remove that
            dependence, ``core.isotropy``; momentum and angular momentum stay exact): for
            flows whose particles stay ordered (the rings of a Taylor–Couette cylinder:
            torque 0.78 → 1.02 of the exact one). In a disordered flow it adds dissipation
            (Taylor–Green: decay rate +8 %), hence not the default.
        transport_velocity: the background pressure p_b of the transport-velocity
            formulation as a multiple of the stiffness, p_b = value·k (default 0: off;
            ``core.transport``; Adami, Hu & Adams 2013). The particles move with
            ṽ = v + Δt·a_b, a_b the acceleration of a uniform pressure p_b, which pushes
            them from crowded into sparse places, and the momentum equation gets the term
            (1/ρ)∇·(ρ v ⊗ (ṽ − v)). For flows without a free surface only (it would push
            the particles out through it): needs ``pressure_clamp='none'``. Up to
            ``MAX_TRANSPORT_VELOCITY``.
    """

    dim: int
    dx: float
    dt: float
    support_radius: float | None = None
    kernel: Kernel | str = "cubic"
    solver: Solver | str = "sesph"
    chunk_length: int = 50
    skin: float | None = None
    capacity_multiplier: float = 1.25
    boundary_pressure: str = "akinci"
    wheel_motion: str = "free"
    neighbour_backend: str = "auto"
    time_step: str = "fixed"
    pressure_clamp: str | None = None
    pressure_clamp_width: float | None = None
    probes: object = None
    periodic: tuple | None = None
    shifting: float = 0.0
    wall_viscosity: str = "adami"
    viscosity_correction: str = "none"
    transport_velocity: float = 0.0

    def __post_init__(self):
        if isinstance(self.dim, bool) or self.dim not in (2, 3):
            raise ValueError(f"dim={self.dim!r} is not supported: use 2 or 3")
        set_ = functools.partial(object.__setattr__, self)
        set_("dim", int(self.dim))
        set_("dx", positive_float("dx", self.dx, "the particle spacing in metres, e.g. 0.02"))
        set_("dt", positive_float("dt", self.dt, "the time step in seconds"))
        if not isinstance(self.kernel, (Kernel, str)):
            raise ValueError(f"kernel={self.kernel!r}: give a kernel name ('cubic', 'wendland') "
                             "or a Kernel")
        if not isinstance(self.solver, (Solver, str, dict)):
            raise ValueError(f"solver={self.solver!r}: give a solver name ('sesph', 'basic') or "
                             "a Solver")
        set_("kernel", get_kernel(self.kernel))
        set_("solver", get_solver(self.solver))
        # The clamp is applied by the solver (the step hands it the pressure problem): the
        # Config's value, when given, is copied into it; None takes the solver's.
        clamp = self.solver.pressure_clamp if self.pressure_clamp is None else self.pressure_clamp
        width = (self.solver.clamp_width if self.pressure_clamp_width is None
                 else self.pressure_clamp_width)
        if isinstance(width, (int, float, np.floating)) and not isinstance(width, bool):
            width = float(width)
        check_clamp(clamp, width)
        set_("pressure_clamp", clamp)
        set_("pressure_clamp_width", width)
        set_("solver", self.solver.with_pressure_clamp(clamp, width))
        iterations = getattr(self.solver, "iterations", None)
        if iterations is not None:
            positive_int("iterations", iterations, "pressure iterations per step (e.g. 10)",
                         MAX_ITERATIONS)
        if self.support_radius is None:
            set_("support_radius", self.kernel.support_factor * self.dx)
        set_("support_radius", positive_float("support_radius", self.support_radius,
                                              "the kernel support H, e.g. 2·dx"))
        ratio = self.support_radius / self.dx
        if not MIN_SUPPORT_FACTOR * (1 - 1e-9) <= ratio <= MAX_SUPPORT_FACTOR * (1 + 1e-9):
            raise ValueError(
                f"support_radius={self.support_radius:g} m is {ratio:.3g}·dx (dx={self.dx:g} m): "
                f"it must lie between {MIN_SUPPORT_FACTOR:g}·dx and {MAX_SUPPORT_FACTOR:g}·dx "
                f"(default {self.kernel.support_factor:g}·dx for the {self.kernel.name} kernel)")
        if self.skin is None:
            set_("skin", 0.5 * self.dx)
        try:
            skin = float(self.skin)
        except (TypeError, ValueError):
            skin = math.nan
        if not (0 <= skin <= MAX_SKIN_FACTOR * self.dx):
            raise ValueError(f"skin={self.skin!r} must be a distance from 0 to "
                             f"{MAX_SKIN_FACTOR:g}·dx = {MAX_SKIN_FACTOR * self.dx:g} m "
                             "(default dx/2)")
        set_("skin", skin)
        set_("chunk_length", positive_int("chunk_length", self.chunk_length,
                                          "steps per jitted chunk (default 50)", MAX_CHUNK_LENGTH))
        if not isinstance(self.boundary_pressure, str) or (
                self.boundary_pressure not in BOUNDARY_PRESSURE):
            raise ValueError(f"boundary_pressure={self.boundary_pressure!r}: choose one of "
                             f"{sorted(BOUNDARY_PRESSURE)}")
        if not isinstance(self.wheel_motion, str) or self.wheel_motion not in WHEEL_MOTIONS:
            raise ValueError(f"wheel_motion={self.wheel_motion!r}: choose one of {list(WHEEL_MOTIONS)}")
        # The backend is the neighbour package's business (core imports nothing above it):
        # names are checked, and 'auto' resolved, when a case builds its neighbour system.
        if not isinstance(self.neighbour_backend, str) or not self.neighbour_backend:
            raise ValueError(f"neighbour_backend={self.neighbour_backend!r} must be a backend "
                             "name such as 'auto', 'kdtree' or 'jax-md'")
        set_("capacity_multiplier", capacity_multiplier(self.capacity_multiplier))
        if not isinstance(self.time_step, str) or self.time_step not in TIME_STEPS:
            raise ValueError(f"time_step={self.time_step!r}: choose one of {list(TIME_STEPS)} "
                             "('adaptive' is for forward runs; 'fixed' to differentiate)")
        set_("probes", as_probes(self.probes, self.dim))  # None when it holds no probe
        set_("periodic", check_periodic(self.periodic, self.dim))
        set_("shifting", shifting_coefficient(self.shifting))
        if not isinstance(self.wall_viscosity, str) or self.wall_viscosity not in WALL_VISCOSITY:
            raise ValueError(f"wall_viscosity={self.wall_viscosity!r}: choose one of "
                             f"{list(WALL_VISCOSITY)}")
        if (not isinstance(self.viscosity_correction, str)
                or self.viscosity_correction not in VISCOSITY_CORRECTIONS):
            raise ValueError(f"viscosity_correction={self.viscosity_correction!r}: choose one "
                             f"of {list(VISCOSITY_CORRECTIONS)}")
        set_("transport_velocity", transport_velocity_factor(self.transport_velocity))
        if self.transport_velocity and self.pressure_clamp != "none":
            raise ValueError(
                f"transport_velocity={self.transport_velocity:g} with pressure_clamp="
                f"{self.pressure_clamp!r}: the transport velocity's background pressure pushes "
                "particles out through a free surface, so it is for flows without one "
                "(periodic or closed boxes). Set pressure_clamp='none' (the marker of such a "
                "flow) or transport_velocity=0 (off)")

    @property
    def adaptive(self) -> bool:
        """True if each step's dt is chosen from the state (``time_step='adaptive'``)."""
        return self.time_step == "adaptive"

    @property
    def particle_volume(self) -> float:
        """dx^dim, m^dim: the volume of one fluid particle (mass = ρ0 · dx^dim)."""
        return self.dx**self.dim

    def to_dict(self) -> dict:
        """Plain-Python description (for trajectory metadata and re-runs)."""
        return {
            "dim": self.dim,
            "dx": self.dx,
            "dt": self.dt,
            "support_radius": self.support_radius,
            "kernel": self.kernel.name,
            "solver": self.solver.to_dict(),
            "chunk_length": self.chunk_length,
            "skin": self.skin,
            "capacity_multiplier": self.capacity_multiplier,
            "boundary_pressure": self.boundary_pressure,
            "wheel_motion": self.wheel_motion,
            "neighbour_backend": self.neighbour_backend,
            # only when not the default: files of fixed-step runs stay as they were
            **({"time_step": self.time_step} if self.adaptive else {}),
            **({"probes": self.probes.to_dict()} if self.probes is not None else {}),
            **({"pressure_clamp": self.pressure_clamp,
                "pressure_clamp_width": self.pressure_clamp_width}
               if self.pressure_clamp != "hard" else {}),
            **({"periodic": list(self.periodic)} if any(self.periodic) else {}),
            **({"shifting": self.shifting} if self.shifting else {}),
            **({"wall_viscosity": self.wall_viscosity}
               if self.wall_viscosity != "adami" else {}),
            **({"viscosity_correction": self.viscosity_correction}
               if self.viscosity_correction != "none" else {}),
            **({"transport_velocity": self.transport_velocity}
               if self.transport_velocity else {}),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Config":
        d = dict(d)
        d["solver"] = get_solver(d["solver"])
        return cls(**d)


#: Upper bound of ``Config.shifting``: on its own the shift δx = −A·H²·∇C relaxes a lattice
#: perturbation of mode k by a factor |1 − A·λ_k| per step, with λ up to 16 (cubic) and
#: 10.7 (Wendland) on the square lattice at the default supports: past A ≈ 0.12–0.19 the
#: shortest modes grow. With iterative SESPH, which relaxes the density too, less is
#: stable (see ``scenes.vortex.DEFAULT_SHIFTING``).
MAX_SHIFTING = 0.2


def off_or_up_to(name: str, value, upper: float, what: str) -> float:
    """``value`` as a float; ValueError naming ``name``, its range 0 (off, the default) …
    ``upper`` and ``what`` it is, unless it is a number in that range (bools refused)."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        f = math.nan
    if isinstance(value, bool) or not 0.0 <= f <= upper:
        raise ValueError(f"{name}={value!r} must be a number from 0 (off, the default) to "
                         f"{upper:g}: {what}")
    return f


def shifting_coefficient(value) -> float:
    """The particle-shifting coefficient as a float; ValueError unless 0 ≤ value ≤ MAX_SHIFTING."""
    return off_or_up_to("shifting", value, MAX_SHIFTING, "the coefficient A of the shift "
                        "−A·H²·∇C per step (e.g. 0.03 for a Taylor–Green vortex)")


#: Upper bound of ``Config.transport_velocity`` (p_b/k). The background pressure moves a
#: particle by Δt²·a_b = −2Δt²(p_b/ρ0)∇C per step (C the colour of ``core.shifting``): a
#: shift with A·H² = 2Δt²·p_b/ρ0 = 2·(p_b/k)·(cΔt)², which grows with the pressure gain.
#: At iterative SESPH's default gain 0.5 (cubic, H = 2dx) p_b = k is A ≈ 0.48, past the
#: shift's own stability limit (~0.12): measured on the Taylor–Green vortex (50 × 50), cubic
#: SESPH runs up to p_b ≈ 0.3k (energy gained from 0.2k on), Wendland SESPH to 0.12k (blows
#: up at 0.15k), the basic solver (gain 1) gains energy from 0.12k on. 1 bounds the setting,
#: not stability; see
#: ``core.transport.DEFAULT_TRANSPORT_VELOCITY`` for the measured choice.
MAX_TRANSPORT_VELOCITY = 1.0


def transport_velocity_factor(value) -> float:
    """p_b/k of the transport velocity as a float; ValueError unless it is a number from 0
    to MAX_TRANSPORT_VELOCITY."""
    return off_or_up_to("transport_velocity", value, MAX_TRANSPORT_VELOCITY,
                        "the background pressure of the transport-velocity formulation as a "
                        "multiple of the stiffness, p_b = value·k (e.g. 0.1 for a Taylor–Green "
                        "vortex)")


def capacity_multiplier(value) -> float:
    """The neighbour-list headroom factor as a float; ValueError unless 1 ≤ value ≤ 100."""
    try:
        cap = float(value)
    except (TypeError, ValueError):
        cap = math.nan
    if not 1.0 <= cap <= MAX_CAPACITY_MULTIPLIER:
        raise ValueError(f"capacity_multiplier={value!r} must be a number "
                         f"from 1 to {MAX_CAPACITY_MULTIPLIER:g} (default 1.25)")
    return cap


def finite_float(name, value, what) -> float:
    """``float(value)`` if it is a finite number, else ValueError naming it and ``what``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v):
        raise ValueError(f"{name}={value!r} must be a finite number: {what}")
    return v


def positive_float(name, value, what) -> float:
    """``float(value)`` if it is a finite number > 0, else ValueError naming it and ``what``."""
    try:
        v = float(value)
        ok = math.isfinite(v) and v > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{name}={value!r} must be a positive number: {what}")
    return v


def positive_int(name, value, what, upper: int = INT32_MAX) -> int:
    """``int(value)`` if it is a whole number in [1, upper], else ValueError naming it."""
    ok = False
    if not isinstance(value, (bool, str)):
        try:
            v = int(value)
            ok = v == value and 1 <= v <= upper
        except (TypeError, ValueError, OverflowError):
            ok = False
    if not ok:
        raise ValueError(f"{name}={value!r} must be a whole number from 1 to {upper}: {what}")
    return v


def floor_digits(x: float, digits: int = 4) -> str:
    """``x`` > 0 printed with ``digits`` significant digits, rounded *down*: a limit printed
    this way is itself within the limit."""
    if not (math.isfinite(x) and x > 0):
        return f"{x:g}"
    e = math.floor(math.log10(x)) - digits + 1
    m = math.floor(x / 10.0**e * (1 + 1e-12))
    while m * 10.0**e > x:  # guard against the rounding of 10**e
        m -= 1
    return f"{m * 10.0**e:.{digits}g}"


@functools.lru_cache(maxsize=None)
def lattice_gradient_sum(kernel: Kernel, dim: int, h_over_dx: float) -> float:
    """S̃ = dx^(2d+2) Σ_j |∇W_ij|² for a particle inside a full square/cubic lattice."""
    n = int(math.ceil(h_over_dx)) + 1
    axes = [np.arange(-n, n + 1, dtype=float)] * dim
    offsets = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    r = np.linalg.norm(offsets, axis=1)
    r = r[r > 0]
    with jax.ensure_compile_time_eval():
        dw = np.asarray(kernel.derivative(r, h_over_dx, dim))
    return float(np.sum(dw**2))


def pressure_gain(config: Config, stiffness: float, rest_density: float) -> float:
    """α = k·dt²·m²·Σ|∇W|²/ρ0³ = (c·dt/dx)²·S̃ with c = √(k/ρ0).

    The fraction of a particle's own density error that one pressure correction removes
    (the PCISPH diagonal, Solenthaler & Pajarola 2009). It sets the sound-speed time-step
    limit of both solvers.
    """
    c = math.sqrt(stiffness / rest_density)
    s = lattice_gradient_sum(config.kernel, config.dim, config.support_radius / config.dx)
    return (c * config.dt / config.dx) ** 2 * s


def viscous_dt(config: Config, viscosity: float) -> float:
    """The viscous time-step limit VISCOUS_FACTOR·(H/2)²/ν, s (inf without viscosity)."""
    if not viscosity > 0:
        return math.inf
    return VISCOUS_FACTOR * (0.5 * config.support_radius) ** 2 / viscosity


def max_stable_dt(config: Config, stiffness: float, rest_density: float, v_max: float,
                  viscosity: float = 0.0) -> float:
    """The largest dt allowed by the CFL (speed ``v_max``, m/s), sound-speed and viscous
    (kinematic ``viscosity``, m²/s) limits."""
    s = lattice_gradient_sum(config.kernel, config.dim, config.support_radius / config.dx)
    limits = [CFL_FACTOR * config.dx / max(v_max, 1e-12), viscous_dt(config, viscosity)]
    if stiffness > 0:
        c = math.sqrt(stiffness / rest_density)
        limits.append(math.sqrt(MAX_PRESSURE_GAIN / s) * config.dx / c)
    return min(limits)


def adaptive_dt(config: Config, speed, viscosity, stiffness, rest_density):
    """The step of an adaptive run, s (traced; a scalar of ``speed``'s dtype):
    min(``config.dt``, CFL_FACTOR·dx/``speed``, the viscous limit VISCOUS_FACTOR·(H/2)²/ν,
    the sound-speed limit √(MAX_PRESSURE_GAIN/S̃)·dx/c with c = √(k/ρ0)) — the limits of
    ``max_stable_dt``, with the current largest speed (m/s, fluid and moving samples) in
    place of the expected one. ``config.dt`` caps it (the step the run was set up and
    checked for, and the one the default stiffness was matched to); the CFL part is floored
    at MIN_ADAPTIVE_FRACTION·``config.dt`` so a blowing-up run cannot stall.

    Args: ``speed``, m/s; ``viscosity`` ν, m²/s; ``stiffness`` k, Pa; ``rest_density`` ρ0,
    kg/m^dim (scalars, traced: a parameter sweep gets each member's limits).
    """
    dtype = jnp.result_type(speed)
    dt_max = jnp.asarray(config.dt, dtype)
    cfl = jnp.where(speed > 0, CFL_FACTOR * config.dx / jnp.where(speed > 0, speed, 1.0),
                    jnp.inf)
    cfl = jnp.maximum(cfl, MIN_ADAPTIVE_FRACTION * dt_max)
    half_h2 = (0.5 * config.support_radius) ** 2
    visc = jnp.where(viscosity > 0, VISCOUS_FACTOR * half_h2 / jnp.where(viscosity > 0,
                                                                         viscosity, 1.0), jnp.inf)
    s = lattice_gradient_sum(config.kernel, config.dim, config.support_radius / config.dx)
    sound = math.sqrt(MAX_PRESSURE_GAIN / s) * config.dx * jnp.sqrt(rest_density / stiffness)
    return jnp.minimum(jnp.minimum(dt_max, cfl), jnp.minimum(visc, sound)).astype(dtype)


def stiffness_for_gain(config: Config, rest_density: float, gain: float) -> float:
    """The stiffness k (Pa) that gives pressure gain ``gain`` at this dt (inverse of above)."""
    s = lattice_gradient_sum(config.kernel, config.dim, config.support_radius / config.dx)
    c = math.sqrt(gain / s) * config.dx / config.dt
    return rest_density * c * c


def check_time_step(config: Config, stiffness: float, rest_density: float, v_max: float,
                    viscosity: float = 0.0) -> None:
    """Raise ValueError if ``config.dt`` violates the CFL, sound-speed or viscous limit
    (adaptive runs: the sound-speed or viscous limit; their steps keep the CFL limit).

    The limits are printed with 4 significant digits rounded down, so the printed value is
    itself accepted.
    """
    if not (math.isfinite(v_max) and v_max >= 0):
        raise ValueError(f"v_ref={v_max!r} must be a finite speed >= 0 (m/s), the largest flow "
                         "speed expected")
    tol = 1 + 1e-6  # parameters may have passed through float32
    cfl = CFL_FACTOR * config.dx / max(v_max, 1e-12)
    # An adaptive run keeps the CFL limit of its current speed every step: the expected
    # speed does not bound its cap ``dt``; the limits of the parameters still do.
    if config.dt > cfl * tol and not config.adaptive:
        raise ValueError(
            f"dt={config.dt:g} s violates CFL for dx={config.dx:g} m and an expected speed of "
            f"{v_max:.3g} m/s (dt ≤ {floor_digits(cfl)} s): lower dt or coarsen dx"
        )
    if stiffness > 0:
        gain = pressure_gain(config, stiffness, rest_density)
        if gain > MAX_PRESSURE_GAIN * tol:
            limit = max_stable_dt(config, stiffness, rest_density, v_max)
            raise ValueError(
                f"dt={config.dt:g} s exceeds the sound-speed limit of stiffness={stiffness:g} Pa "
                f"(c = {math.sqrt(stiffness / rest_density):.3g} m/s, dt ≤ {floor_digits(limit)} s "
                f"at dx={config.dx:g} m): lower dt or lower the stiffness"
            )
    visc = viscous_dt(config, viscosity)
    if config.dt > visc * tol:
        limit = max_stable_dt(config, stiffness, rest_density, v_max, viscosity)
        raise ValueError(
            f"dt={config.dt:g} s exceeds the viscous limit of viscosity={viscosity:g} m²/s "
            f"(dt ≤ {VISCOUS_FACTOR:g}·(H/2)²/ν = {floor_digits(visc)} s at support_radius "
            f"H={config.support_radius:g} m; largest stable dt {floor_digits(limit)} s): lower "
            "dt (or leave it out to get the stable one) or lower the viscosity"
        )


#: Headroom kept below the dtype's largest finite number by ``check_representable``.
REPRESENTABLE_MARGIN = 1e6
#: What to do about a value too large for float32 (the default float of JAX).
FLOAT64_HINT = 'use dtype float64 (--dtype float64; [numerics] dtype = "float64")'


X64_OFF = ("dtype float64 was asked for but JAX runs with x64 off: enable it first, "
           "jax.config.update('jax_enable_x64', True)")


def range_hint(dtype, requested=None) -> str:
    """What to do about a value beyond ``dtype``'s range: dtype float64, enabling x64 when
    float64 was asked for (``requested``) but JAX gave float32, or smaller units."""
    if np.finfo(np.dtype(dtype)).bits >= 64:
        return "use smaller units or values"
    if requested is not None and np.dtype(requested) == np.float64:
        return X64_OFF + ", or use smaller units or values"
    return FLOAT64_HINT + ", or smaller units or values"


def check_in_range(name: str, value, dtype, unit: str = "", requested=None) -> None:
    """ValueError if the finite number ``value`` is beyond the range of ``dtype``: it would
    be stored as ±inf (float32 holds magnitudes up to 3.4e38). Names the value, the dtype's
    range and what to do (``requested``: the dtype asked for, when JAX gave another)."""
    info = np.finfo(np.dtype(dtype))
    v = float(value)
    if math.isfinite(v) and abs(v) > float(info.max):
        raise ValueError(f"{name}={v:g}{' ' + unit if unit else ''} is beyond the range of "
                         f"{np.dtype(dtype).name}, this case's dtype (magnitudes up to "
                         f"{float(info.max):.3g}): {range_hint(dtype, requested)}")


def check_representable(config: Config | None, dim: int, dtype, *, stiffness: float,
                        rest_density: float, viscosity: float = 0.0, gravity: float = 0.0,
                        speed: float = 0.0, stiffness_from: str | None = None,
                        requested=None) -> None:
    """Raise ValueError if a product the step forms would overflow (or a mass underflow)
    in ``dtype``: ρ0² (p/ρ²), the pressure k·(ρ/ρ0 − 1) summed over the iterations, the
    kernel's value and gradient (1/H^dim, 1/H^(dim+1)), the particle mass ρ0·dx^dim and the
    pressure and viscous accelerations. Each is compared with finfo(dtype).max /
    REPRESENTABLE_MARGIN (and the mass with 1e6·finfo.tiny), naming the parameter to change.

    ``stiffness_from``: when the stiffness was not given but derived (``Numerics.resolve``),
    the words naming it and the inputs it came from, used in place of 'stiffness=…' (the
    user did not give one); ``requested``: the dtype asked for, when JAX gave another.
    """
    info = np.finfo(np.dtype(dtype))
    big, tiny = float(info.max) / REPRESENTABLE_MARGIN, float(info.tiny) * REPRESENTABLE_MARGIN
    name = np.dtype(dtype).name
    hint = ""
    if info.bits < 64:
        hint = (f", or {FLOAT64_HINT}" if requested is None
                or np.dtype(requested) != np.float64 else f" ({X64_OFF})")

    def need(value, what, change):
        if not (math.isfinite(value) and value <= big):
            raise ValueError(f"{change} is not representable in {name}: {what} = {value:.3g} "
                             f"exceeds {big:.3g} ({name}'s largest number {float(info.max):.3g}"
                             f" / {REPRESENTABLE_MARGIN:g}): use smaller units or values{hint}")

    k_name = stiffness_from or f"stiffness={float(stiffness):g}"
    rho = float(rest_density)
    need(4.0 * rho * rho, "(2·ρ0)² in p/ρ²", f"rest_density={rho:g}")
    iterations = getattr(getattr(config, "solver", None), "iterations", 10)
    need(10.0 * float(stiffness) * iterations, "the pressure 10·k summed over the iterations",
         k_name)
    need(float(viscosity), "ν", f"viscosity={float(viscosity):g}")
    need(float(gravity), "|g|", f"gravity={float(gravity):g}")
    if config is None:
        return
    h, dx = config.support_radius, config.dx
    with jax.ensure_compile_time_eval():
        w0 = float(np.asarray(config.kernel.value(0.0, h, dim)))
        r = np.linspace(0.05, 1.0, 20) * h
        dw = float(np.max(np.abs(np.asarray(config.kernel.derivative(r, h, dim)))))
    mass = rho * dx**dim
    need(w0, "the kernel's W(0) ~ 1/H^dim", f"support_radius={h:g} m")
    need(dw, "the kernel gradient ~ 1/H^(dim+1)", f"support_radius={h:g} m")
    if not mass >= tiny:
        raise ValueError(f"rest_density={rho:g} with dx={dx:g} m gives a particle mass "
                         f"ρ0·dx^{dim} = {mass:.3g}, below {name}'s smallest normal number "
                         f"×{REPRESENTABLE_MARGIN:g}: use larger units{hint}")
    need(mass * dw * 100.0, "m·|∇W| summed over the neighbours", f"dx={dx:g} m")
    need(100.0 * mass * 10.0 * float(stiffness) * iterations / rho**2 * dw,
         "the pressure acceleration ~ Σ m·p/ρ²·|∇W|", k_name)
    need(100.0 * float(viscosity) * 2 * (dim + 2) * max(float(speed), 1.0) / dx * dw * dx**dim,
         "the viscous acceleration", f"viscosity={float(viscosity):g}")
