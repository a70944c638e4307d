"""Static configuration (fixes shapes and code paths) and time-step limits."""
from __future__ import annotations

import dataclasses
import functools
import math

import jax
import numpy as np

from .kernels import Kernel, get_kernel
from .physics import BOUNDARY_PRESSURE
from .solvers import Solver, get_solver

#: Courant factor on the particle speed: dt ≤ CFL_FACTOR · dx / v_max.
CFL_FACTOR = 0.4
#: Bound on the pressure-correction gain α = (c·dt/dx)²·S̃ (see ``pressure_gain``); above ~1
#: the fixed-point pressure iteration (and the explicit basic solver) stops being stable.
MAX_PRESSURE_GAIN = 1.0
#: 'free': the wheel turns under the fluid's torque; 'prescribed': ω is held at its start value.
WHEEL_MOTIONS = ("free", "prescribed")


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
            the SPH tutorial) or 'akinci' (p_i/ρ_i², energy-consistent; Akinci et al. 2012).
            The same rule applies to the walls and the wheel.
        wheel_motion: 'free' (the fluid's torque turns the wheel) or 'prescribed' (ω stays
            at its initial value, e.g. 0 for a wheel held fixed; the torque is still reported).
        neighbour_backend: builder of the fluid neighbour rows: 'kdtree' (scipy's cKDTree
            on the host, called from jit: fastest on CPUs), 'jax-md' (jax-md's cell list,
            on the device: for GPUs), or 'auto' (resolved at construction: 'kdtree' when
            JAX runs on the CPU).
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

    def __post_init__(self):
        if self.dim not in (2, 3):
            raise ValueError(f"dim={self.dim!r} is not supported: use 2 or 3")
        set_ = functools.partial(object.__setattr__, self)
        set_("dx", positive_float("dx", self.dx, "the particle spacing in metres, e.g. 0.02"))
        set_("dt", positive_float("dt", self.dt, "the time step in seconds"))
        set_("kernel", get_kernel(self.kernel))
        set_("solver", get_solver(self.solver))
        if self.support_radius is None:
            set_("support_radius", self.kernel.support_factor * self.dx)
        set_("support_radius", positive_float("support_radius", self.support_radius,
                                              "the kernel support H, e.g. 2·dx"))
        if self.skin is None:
            set_("skin", 0.5 * self.dx)
        if not (self.skin >= 0 and math.isfinite(self.skin)):
            raise ValueError(f"skin={self.skin!r} must be >= 0 (metres)")
        set_("skin", float(self.skin))
        if int(self.chunk_length) != self.chunk_length or self.chunk_length < 1:
            raise ValueError(f"chunk_length={self.chunk_length!r} must be a positive integer")
        set_("chunk_length", int(self.chunk_length))
        if self.boundary_pressure not in BOUNDARY_PRESSURE:
            raise ValueError(f"boundary_pressure={self.boundary_pressure!r}: choose one of "
                             f"{sorted(BOUNDARY_PRESSURE)}")
        if self.wheel_motion not in WHEEL_MOTIONS:
            raise ValueError(f"wheel_motion={self.wheel_motion!r}: choose one of {list(WHEEL_MOTIONS)}")
        # The backend is the neighbour package's business (core imports nothing above it):
        # names are checked, and 'auto' resolved, when a case builds its neighbour system.
        if not isinstance(self.neighbour_backend, str) or not self.neighbour_backend:
            raise ValueError(f"neighbour_backend={self.neighbour_backend!r} must be a backend "
                             "name such as 'auto', 'kdtree' or 'jax-md'")
        if not self.capacity_multiplier >= 1.0:
            raise ValueError(f"capacity_multiplier={self.capacity_multiplier!r} must be >= 1")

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
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Config":
        d = dict(d)
        d["solver"] = get_solver(d["solver"])
        return cls(**d)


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


def max_stable_dt(config: Config, stiffness: float, rest_density: float, v_max: float) -> float:
    """The largest dt allowed by the CFL (speed ``v_max``, m/s) and sound-speed limits."""
    s = lattice_gradient_sum(config.kernel, config.dim, config.support_radius / config.dx)
    limits = [CFL_FACTOR * config.dx / max(v_max, 1e-12)]
    if stiffness > 0:
        c = math.sqrt(stiffness / rest_density)
        limits.append(math.sqrt(MAX_PRESSURE_GAIN / s) * config.dx / c)
    return min(limits)


def stiffness_for_gain(config: Config, rest_density: float, gain: float) -> float:
    """The stiffness k (Pa) that gives pressure gain ``gain`` at this dt (inverse of above)."""
    s = lattice_gradient_sum(config.kernel, config.dim, config.support_radius / config.dx)
    c = math.sqrt(gain / s) * config.dx / config.dt
    return rest_density * c * c


def check_time_step(config: Config, stiffness: float, rest_density: float, v_max: float) -> None:
    """Raise ValueError if ``config.dt`` violates the CFL or sound-speed limit."""
    cfl = CFL_FACTOR * config.dx / max(v_max, 1e-12)
    if config.dt > cfl * (1 + 1e-6):  # tolerance: parameters may have passed through float32
        raise ValueError(
            f"dt={config.dt:g} s violates CFL for dx={config.dx:g} m and an expected speed of "
            f"{v_max:.3g} m/s (dt ≤ {cfl:.3g} s): lower dt or coarsen dx"
        )
    if stiffness > 0:
        gain = pressure_gain(config, stiffness, rest_density)
        if gain > MAX_PRESSURE_GAIN * (1 + 1e-6):
            limit = max_stable_dt(config, stiffness, rest_density, v_max)
            raise ValueError(
                f"dt={config.dt:g} s exceeds the sound-speed limit of stiffness={stiffness:g} Pa "
                f"(c = {math.sqrt(stiffness / rest_density):.3g} m/s, dt ≤ {limit:.3g} s at "
                f"dx={config.dx:g} m): lower dt or lower the stiffness"
            )
