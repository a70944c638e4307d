"""The 2D Taylor–Green vortex: a periodic box [0, L)² with the decaying array of vortices

    u =  U sin(2πx/L) cos(2πy/L),    v = −U cos(2πx/L) sin(2πy/L),
    p = (ρ0 U²/4)(cos 4πx/L + cos 4πy/L),

an exact solution of the incompressible Navier–Stokes equations whose velocity decays as
exp(−8π²νt/L²), so its kinetic energy as E(t) = E(0)·exp(−16π²νt/L²): in units of U and L
a decay rate 16π²/Re with Re = UL/ν (Taylor & Green 1937). The standard viscous benchmark
for periodic SPH; plain SPH breaks it up along the stagnation points' outgoing streamlines
within a fraction of its decay time, which particle shifting (``Config.shifting``) cures
(experiments/taylor_green.py).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Annotated as A

import jax.numpy as jnp
import numpy as np

from ..core.settings import finite_float, positive_float
from .arguments import DIM, DX, LATTICE, REST_DENSITY, SEED, VISCOSITY, Arg
from .checks import physical_values, whole_cells
from .case import make_case
from .geometry import HEXAGONAL_ROW, fluid_block, hexagonal_lattice
from .numerics import Numerics
from .plan import Plan, scene_builder
from .sizing import scene_size

__all__ = ["DEFAULT_CELLS", "DEFAULT_JITTER", "DEFAULT_SHIFTING", "LATTICES", "energy_decay_rate",
           "taylor_green", "taylor_green_fields"]

#: Default particles across the box (dx = L / DEFAULT_CELLS).
DEFAULT_CELLS = 50
#: The shifting coefficient the builder uses unless told otherwise (see ``taylor_green``).
#: Iterative SESPH's pressure loop already pulls the density back each step, so shifting
#: adds to a relaxation that is nearly complete: A ≥ 0.15 overshoots there (density noise
#: ±14 %, energy gained; N = 30, Wendland), 0.03 keeps the noise at ±1.5 %.
DEFAULT_SHIFTING = 0.03
#: Default start jitter, a fraction of dx: a regular lattice strained by the vortex keeps
#: ∇C = 0 by symmetry (so shifting cannot act) while its summation density drifts; a small
#: random offset breaks the symmetry (measured: experiments/taylor_green.py).
DEFAULT_JITTER = 0.1
#: Start lattices: 'square' (the dx lattice) or 'hexagonal' (rows offset by half a spacing,
#: isotropic to second order: its SPH Laplacian response matches the continuum one).
LATTICES = ("square", "hexagonal")
VORTEX_SIZE = Arg("vortex", "float", "side length L of the periodic square, m", "positive")
VORTEX_VELOCITY = Arg("vortex", "float", "peak speed U, m/s (Re = |U|·L/ν)")
JITTER = Arg("vortex", "float", "random start offset per axis, a fraction of dx (0 keeps the "
                                "lattice)", "nonnegative")
VORTEX_DX = DX(default="L/50")
VORTEX_LATTICE = LATTICE(help="start lattice, square or hexagonal")
VORTEX_SEED = SEED(help="seed of the start offsets")


def energy_decay_rate(viscosity: float, size: float = 1.0) -> float:
    """The kinetic energy's decay rate 16π²ν/L², 1/s (E ∝ exp(−rate·t))."""
    return 16.0 * math.pi**2 * float(viscosity) / float(size) ** 2


def taylor_green_fields(x, size: float = 1.0, velocity: float = 1.0,
                        rest_density: float = 1000.0):
    """The vortex at t = 0 at points ``x`` (N, 2), m: velocity (N, 2), m/s, and pressure
    (N,), Pa (the incompressible pressure, zero mean)."""
    x = np.asarray(x, float)
    k = 2.0 * math.pi / size
    sx, cx = np.sin(k * x[:, 0]), np.cos(k * x[:, 0])
    sy, cy = np.sin(k * x[:, 1]), np.cos(k * x[:, 1])
    v = velocity * np.stack([sx * cy, -cx * sy], -1)
    p = 0.25 * rest_density * velocity**2 * (np.cos(2 * k * x[:, 0]) + np.cos(2 * k * x[:, 1]))
    return v, p


def _hexagonal(size: float, dx: float) -> tuple[int, int]:
    """The hexagonal lattice filling the periodic square [0, size)² at about ``dx``: rows
    √3/2 apart (an even number of them, so the offset rows match across the period),
    columns 1 apart, in units of the spacing. Returns its columns and rows (nx, ny); its
    points are ``hexagonal_lattice(nx, ny, size / nx, size / ny)`` and its spacing
    √(size²/(nx·ny)), whose square is each particle's area."""
    b = dx * HEXAGONAL_ROW  # row spacing; column spacing a = dx²/b
    nx = int(round(size / (dx * dx / b)))
    ny = 2 * max(1, int(round(size / b / 2.0)))
    return nx, ny


def _seed(seed) -> int:
    """``seed`` as an int >= 0 (whole-number floats too), else ValueError naming it."""
    ok = isinstance(seed, (int, np.integer, float, np.floating)) and not isinstance(seed, bool)
    if ok:
        try:
            ok = math.isfinite(float(seed)) and float(seed).is_integer() and int(seed) >= 0
        except (OverflowError, ValueError):
            ok = False
    if not ok:
        raise ValueError(f"seed={seed!r} must be a whole number >= 0: the seed of the start "
                         "offsets' random numbers (default 0; any other whole number draws "
                         "another jittered lattice)")
    return int(seed)


@scene_builder
def taylor_green(dim: A[int, DIM] = 2, dx: A[float | None, VORTEX_DX] = None, *,
                 vortex_size: A[float, VORTEX_SIZE] = 1.0,
                 vortex_velocity: A[float, VORTEX_VELOCITY] = 1.0,
                 lattice: A[str, VORTEX_LATTICE] = "square",
                 jitter: A[float, JITTER] = DEFAULT_JITTER,
                 seed: A[int, VORTEX_SEED] = 0,
                 viscosity: A[float, VISCOSITY] = 0.01,
                 rest_density: A[float, REST_DENSITY] = 1000.0,
                 numerics: Numerics | None = None, force: bool = False, **settings):
    """The Taylor–Green vortex in the periodic box [0, L)², L = ``vortex_size``, peak speed
    U = ``vortex_velocity``; Re = UL/ν (the defaults: the classic Re = 100 with L = 1 m,
    U = 1 m/s, ν = 0.01 m²/s).

    The particles start on a ``lattice`` ('square' at dx, or 'hexagonal' at the same
    particle area), each moved by a uniform random offset of up to ``jitter``·dx per axis
    (seeded by ``seed``; 0 keeps the lattice), with the vortex's velocity there. The pressure p = (ρ0U²/4)(cos 4πx/L +
    cos 4πy/L) is put into the state equation by compressing the lattice to the density
    ρ = ρ0(1 + p/k): each particle moves by ξ = −(A/(4πk/L))·(sin 4πx/L, sin 4πy/L) with A =
    ρ0U²/4, whose −∇·ξ = p/k (a fraction ~U²/(8c²) of dx, ~1e-3 at the basic solver's
    default sound speed 10U), so the weakly compressible solver starts from the vortex's
    pressure, not from a pressure wave; the state's p and ρ hold p and ρ0(1 + p/k).

    Settings the case needs, used unless given (as keywords; a ``numerics`` object is used
    as is): ``pressure_clamp='none'`` (no free surface: the vortex's pressure is negative
    in places) and ``shifting=DEFAULT_SHIFTING`` (without it the vortex breaks up by
    t ≈ 0.15 L/U; see experiments/taylor_green.py). The expected speed ``v_ref`` is U.

    Args:
        dim: 2 (the vortex is two-dimensional; 3 raises ValueError).
        dx: particle spacing, m (default L/50); rounded so that L is a whole number of dx.
        vortex_size: L, the period of the box, m.
        vortex_velocity: U, the vortex's peak speed, m/s (≠ 0).
        lattice: 'square' or 'hexagonal'.
        jitter: random displacement of the start positions, a fraction of dx in [0, 0.4].
        seed: the jitter's random seed (an integer).
        viscosity: kinematic viscosity, m²/s.
        rest_density: kg/m².
        numerics: as in ``builders.dambreak``.
        force: as in ``builders.dambreak``.

    ``case.geometry`` records L, U, Re, the lattice and the theoretical energy decay rate
    (``energy_decay_rate``, 1/s).
    """
    if dim != 2 or isinstance(dim, bool):
        raise ValueError(f"dim={dim!r}: the Taylor–Green vortex here is two-dimensional "
                         "(dim=2)")
    if numerics is None:
        settings = {"pressure_clamp": "none", "shifting": DEFAULT_SHIFTING, **settings}
    numerics = Numerics.collect(numerics, settings, caller="taylor_green()")
    size = positive_float("vortex_size", vortex_size, "the periodic box's side length L, m")
    speed = finite_float("vortex_velocity", vortex_velocity, "the vortex's peak speed U, m/s")
    if speed == 0:
        raise ValueError("vortex_velocity=0 leaves the box at rest: give the vortex's peak "
                         "speed U in m/s (e.g. 1.0)")
    if lattice not in LATTICES:
        raise ValueError(f"lattice={lattice!r}: choose one of {list(LATTICES)}")
    dx = size / DEFAULT_CELLS if dx is None else positive_float(
        "dx", dx, "the particle spacing in metres")
    n = whole_cells("vortex_size", size, dx)
    dx = size / n
    if lattice == "square":
        n_fluid = n * n
    else:
        nx, ny = _hexagonal(size, dx)
        n_fluid, dx = nx * ny, math.sqrt(size * size / (nx * ny))
    jitter = finite_float("jitter", jitter, "the start offset as a fraction of dx, e.g. 0.1")
    if not 0.0 <= jitter <= 0.4:
        raise ValueError(f"jitter={jitter!r} must lie in [0, 0.4] (a fraction of dx): larger "
                         "offsets let particles start closer than dx/5")
    seed = _seed(seed)
    rest_density, _ = physical_values(dim, viscosity, rest_density, 0.0)
    upper = [size, size]
    counts = scene_size(dim, dx, numerics, tank_hi=upper, layers=0, n_fluid=n_fluid)

    def make():
        if lattice == "square":
            x = fluid_block([0.0, 0.0], [size, size], dx)
        else:
            x = hexagonal_lattice(nx, ny, size / nx, size / ny)
        if jitter:
            rng = np.random.default_rng(seed)
            x = np.mod(x + rng.uniform(-jitter, jitter, x.shape) * dx, size)
        v_ref = numerics.speed(abs(speed))
        config, params, k = numerics.setup(
            dim, dx, v_ref, dict(viscosity=viscosity, rest_density=rest_density, gravity=0.0),
            viscosity=float(viscosity))
        config = dataclasses.replace(config, periodic=(True, True))
        amplitude = 0.25 * rest_density * speed**2
        if k > 0:  # compress the lattice to the vortex's pressure (ξ above; wrapped by make_case)
            x = x - amplitude / (4.0 * math.pi / size * k) * np.sin(4.0 * math.pi / size * x)
            x = np.mod(x, size)
        v, p = taylor_green_fields(x, size, speed, rest_density)
        nu = float(viscosity)
        scenario = {"name": "taylor_green", "dim": dim, "dx": dx, "vortex_size": size,
                    "vortex_velocity": speed, "lattice": lattice, "jitter": jitter,
                    "seed": int(seed)}
        geometry = {"vortex_size": size, "vortex_velocity": speed, "lattice": lattice,
                    "reynolds_number": abs(speed) * size / nu if nu > 0 else math.inf,
                    "energy_decay_rate": energy_decay_rate(nu, size)}
        case = make_case(x, np.zeros((0, dim)), config, params, tank_lower=[0.0, 0.0],
                         tank_upper=upper, v_ref=v_ref, scenario=scenario,
                         extra_geometry=geometry, **numerics.case_options())
        fluid = case.state.fluid
        rho = rest_density * (1.0 + p / k) if k > 0 else np.full(len(p), rest_density)
        fluid = dataclasses.replace(fluid, v=jnp.asarray(v, fluid.v.dtype),
                                    p=jnp.asarray(p, fluid.p.dtype),
                                    rho=jnp.asarray(rho, fluid.rho.dtype))
        return dataclasses.replace(case, state=dataclasses.replace(case.state, fluid=fluid))

    return Plan(counts, make, force)
