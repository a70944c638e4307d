"""Static configuration (fixes shapes and code paths) and time-step limits."""
from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from .kernels import Kernel, default_float, get_kernel
from .open_boundary import as_open_boundary
from .periodic import check_periodic
from .probes import as_probes
from .settings import (INT32_MAX, MAX_CAPACITY_MULTIPLIER, MAX_CHUNK_LENGTH,  # noqa: F401
                       MAX_ITERATIONS, MAX_SHIFTING, MAX_SKIN_FACTOR, MAX_TRANSPORT_VELOCITY,
                       TIME_STEPS, SchemeSettings, capacity_multiplier, finite_float,
                       normalise_fields, off_or_up_to, positive_float, positive_int,
                       replace_fields, shifting_coefficient, transport_velocity_factor)
from .solvers import get_solver

# (The checks of single values and the settings' bounds live in ``core.settings`` with the
# settings they check; they are re-exported here, where the scenes and runs import them.)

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
#: The adaptive CFL step is never below this fraction of ``Config.dt``: a flow 1 000× faster
#: than the speed the dt was chosen for has blown up (the NaN / escape checks stop it), and
#: the floor keeps the number of steps per simulated second bounded meanwhile.
MIN_ADAPTIVE_FRACTION = 1e-3
#: The kernel support H must lie in [MIN_SUPPORT_FACTOR, MAX_SUPPORT_FACTOR]·dx: below, a
#: particle hardly sees its lattice neighbours; above, neighbour lists grow as (H/dx)^dim.
MIN_SUPPORT_FACTOR = 1.5
MAX_SUPPORT_FACTOR = 8.0


@dataclasses.dataclass(frozen=True)
class Config(SchemeSettings):
    """Static settings of one case; hashable, so a Config can be a ``jit`` static argument.

    The numerical settings (dt, kernel, solver, support_radius, chunk_length, skin,
    capacity_multiplier, boundary_pressure, neighbour_backend, time_step, pressure_clamp,
    pressure_clamp_width, shifting, wall_viscosity, viscosity_correction,
    transport_velocity, adjoint) are ``core.settings.SchemeSettings``: declared, checked
    and documented there once, shared with ``Numerics``. A Config resolves them: the kernel
    and solver to objects, ``support_radius`` None to the kernel's default multiple of dx
    (2·dx cubic, 3·dx Wendland) and ``skin`` None to dx/2; ``dt`` is required. Its own:

    Attributes:
        dim: spatial dimension, 2 or 3.
        dx: particle spacing, m.
        wheel_motion: 'free' (the fluid's torque turns the wheel) or 'prescribed' (ω stays
            at its initial value, e.g. 0 for a wheel held fixed; the torque is still reported).
        probes: a ``core.probes.Probes`` (pressure/velocity probes, water-height gauges)
            read every step into the observables (``Observables.probe_*``), or None (default;
            also what an empty set becomes). ``jaxsph.with_probes(case, probes)`` attaches
            them to a case, taking the gauges' floor and top from its tank.
        periodic: a tuple of ``dim`` bools, True for each periodic axis (default all
            False). Along such an axis the search box is the period (``make_case``'s
            [tank_lower, tank_upper)): positions are wrapped into it after each step and
            every pair displacement is the minimum image (``core.periodic``).
        open_boundary: a ``core.open_boundary.OpenBoundary`` (an inlet and an outlet
            across one axis; the state's fluid then carries each particle's kind), or
            None (default: a closed case).
    """

    dim: int
    dx: float
    wheel_motion: str = "free"
    probes: object = None
    periodic: tuple | None = None
    open_boundary: object = None

    def __post_init__(self):
        if isinstance(self.dim, bool) or self.dim not in (2, 3):
            raise ValueError(f"dim={self.dim!r} is not supported: use 2 or 3")
        # dx first: the skin's check is relative to it
        replace_fields(self, dim=int(self.dim), dx=positive_float(
            "dx", self.dx, "the particle spacing in metres, e.g. 0.02"))
        positive_float("dt", self.dt, "the time step in seconds")  # required here
        normalise_fields(self, dataclasses.fields(SchemeSettings))
        kernel, solver = get_kernel(self.kernel), get_solver(self.solver)
        iterations = getattr(solver, "iterations", None)
        if iterations is not None:
            positive_int("iterations", iterations, "pressure iterations per step (e.g. 10)",
                         MAX_ITERATIONS)
        h = kernel.support_factor * self.dx if self.support_radius is None \
            else self.support_radius
        ratio = h / self.dx
        if not MIN_SUPPORT_FACTOR * (1 - 1e-9) <= ratio <= MAX_SUPPORT_FACTOR * (1 + 1e-9):
            raise ValueError(
                f"support_radius={h:g} m is {ratio:.3g}·dx (dx={self.dx:g} m): "
                f"it must lie between {MIN_SUPPORT_FACTOR:g}·dx and {MAX_SUPPORT_FACTOR:g}·dx "
                f"(default {kernel.support_factor:g}·dx for the {kernel.name} kernel)")
        if not isinstance(self.wheel_motion, str) or self.wheel_motion not in WHEEL_MOTIONS:
            raise ValueError(f"wheel_motion={self.wheel_motion!r}: choose one of {list(WHEEL_MOTIONS)}")
        if self.transport_velocity and self.pressure_clamp != "none":
            raise ValueError(
                f"transport_velocity={self.transport_velocity:g} with pressure_clamp="
                f"{self.pressure_clamp!r}: the transport velocity's background pressure pushes "
                "particles out through a free surface, so it is for flows without one "
                "(periodic or closed boxes). Set pressure_clamp='none' (the marker of such a "
                "flow) or transport_velocity=0 (off)")
        replace_fields(self, kernel=kernel, solver=solver, support_radius=float(h),
                       skin=0.5 * self.dx if self.skin is None else self.skin,
                       probes=as_probes(self.probes, self.dim),  # None when it holds no probe
                       periodic=check_periodic(self.periodic, self.dim),
                       open_boundary=as_open_boundary(self.open_boundary, self.dim))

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
            **({"adjoint": self.adjoint} if self.adjoint != "autodiff" else {}),
            **({"open_boundary": self.open_boundary.to_dict()}
               if self.open_boundary is not None else {}),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Config":
        """The Config of ``to_dict``'s description (also of files written before the adjoint
        moved from the solver's entry to the Config's)."""
        d = dict(d)
        solver = d["solver"]
        if isinstance(solver, dict) and "adjoint" in solver:
            solver = dict(solver)
            d.setdefault("adjoint", solver.pop("adjoint"))
        d["solver"] = get_solver(solver)
        return cls(**d)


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


def lattice_gradient_sum(kernel: Kernel, dim: int, h_over_dx: float) -> float:
    """S̃ = dx^(2d+2) Σ_j |∇W_ij|² for a particle inside a full square/cubic lattice (the
    kernel evaluated in JAX's default float dtype, cached per dtype: ``default_float``)."""
    return _lattice_gradient_sum(kernel, int(dim), float(h_over_dx), default_float())


@functools.lru_cache(maxsize=None)
def _lattice_gradient_sum(kernel: Kernel, dim: int, h_over_dx: float, dtype: str) -> float:
    n = int(math.ceil(h_over_dx)) + 1
    axes = [np.arange(-n, n + 1, dtype=float)] * dim
    offsets = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    r = np.linalg.norm(offsets, axis=1)
    r = r[r > 0]
    dw = kernel.host_derivative(r, h_over_dx, dim)  # a constant, even when asked under jit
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
    """The largest dt allowed by the CFL (speed ``v_max``, m/s), sound-speed (a solver that
    uses the stiffness only: ``Solver.uses_stiffness``) and viscous (kinematic
    ``viscosity``, m²/s) limits."""
    s = lattice_gradient_sum(config.kernel, config.dim, config.support_radius / config.dx)
    limits = [CFL_FACTOR * config.dx / max(v_max, 1e-12), viscous_dt(config, viscosity)]
    if stiffness > 0 and config.solver.uses_stiffness:
        c = math.sqrt(stiffness / rest_density)
        limits.append(math.sqrt(MAX_PRESSURE_GAIN / s) * config.dx / c)
    return min(limits)


def adaptive_dt(config: Config, speed, viscosity, stiffness, rest_density):
    """The step of an adaptive run, s (traced; a scalar of ``speed``'s dtype):
    min(``config.dt``, CFL_FACTOR·dx/``speed``, the viscous limit VISCOUS_FACTOR·(H/2)²/ν,
    the sound-speed limit √(MAX_PRESSURE_GAIN/S̃)·dx/c with c = √(k/ρ0), for a solver that
    uses k: ``Solver.uses_stiffness``) — the limits of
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
    sound = (math.sqrt(MAX_PRESSURE_GAIN / s) * config.dx * jnp.sqrt(rest_density / stiffness)
             if config.solver.uses_stiffness else jnp.inf)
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
    if stiffness > 0 and config.solver.uses_stiffness:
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


def _kernel_magnitudes(kernel, h: float, dim: int) -> tuple[float, float]:
    """(W(0), max |dW/dr| over 0.05…1 H) for ``check_representable``, as floats: one
    compiled program, called as such (eagerly, op by op, they were a dozen compilations in
    every fresh process; an executable's call stays concrete under an outer trace). A
    check's magnitudes, never part of a state; cached per default float dtype."""
    return _compiled_magnitudes(kernel, float(h), int(dim), default_float())


@functools.lru_cache(maxsize=None)
def _compiled_magnitudes(kernel, h: float, dim: int, dtype: str) -> tuple[float, float]:
    def magnitudes():
        r = jnp.linspace(0.05, 1.0, 20) * h
        return kernel.value(jnp.zeros(()), h, dim), jnp.max(jnp.abs(kernel.derivative(r, h, dim)))
    w0, dw = jax.jit(magnitudes).lower().compile()()
    return float(w0), float(dw)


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
    w0, dw = _kernel_magnitudes(config.kernel, h, dim)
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
