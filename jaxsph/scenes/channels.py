"""Plane channel flows between two walls, periodic along the channel: the start-up of plane
Poiseuille flow (a body force drives fluid at rest) and of plane Couette flow (the upper wall
set moving at t = 0), the viscous benchmarks of Morris, Fox & Zhu (1997).

The channel is [0, length) along x (periodic: ``make_case(periodic=...)``), the walls' inner
faces at y = 0 and y = width; in 3D z is periodic too, over [0, depth). The fluid starts at
rest; its exact evolution is a Fourier series in τ = νt/width² (``poiseuille_profile``,
``couette_profile``), so the flow measures the effective viscosity of the SPH operator
together with the walls' no-slip condition.

The lattice matters for that measurement: the response of the SPH Laplacian to a shear
depends on the shear's direction relative to the lattice rows (a square lattice sheared along
its rows reads about 0.68 ν with the cubic spline at H = 2dx). A hexagonal lattice (rows
along x, every other row shifted by half a spacing) has an isotropic response, the
continuum value the viscous term is calibrated to (``physics.viscous_calibration``), and is
the 2D default here; 3D uses the cubic lattice.

No free surface: the state equation runs without its p ≥ 0 clamp by default
(``pressure_clamp='none'``), like the lid-driven cavity. The stiffness defaults to a sound
speed of 10 × the flow speed (``numerics.BASIC_MACH_FACTOR``) for both solvers, as in Morris
et al. The iterative solver's usual default (pressure gain 0.5 per iteration at this dt) is
~10⁶ times stiffer: it turns the lattice's residual density error (~3e-4 at the walls) into
a pressure of ~0.5 Pa, and the wall samples' corrugation turns that into a drag along the
wall ~10³ times the viscous stress ρFL — measured: the Poiseuille flow's mean speed peaks
at 0.32 u_max at τ = 0.09 and falls to 0.06 u_max by τ = 0.225 (cubic, 40 rows), and with
Wendland C2 the flow goes unstable. A given ``stiffness`` is used as is.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Annotated as A

import numpy as np

from ..core.config import Config
from ..core.settings import finite_float, positive_float
from .arguments import DEPTH, DIM, DX, LATTICE, LAYERS, REST_DENSITY, VISCOSITY, Arg
from .checks import check_dim, layer_count, physical_values
from .case import make_case
from .geometry import HEXAGONAL_ROW, hexagonal_lattice
from .numerics import BASIC_MACH_FACTOR, Numerics
from .plan import Plan, scene_builder
from .sizing import scene_size

__all__ = ["LATTICES", "channel_lattice", "couette", "couette_profile", "poiseuille",
           "poiseuille_profile"]

#: Particle arrangements: 'hexagonal' (2D only; isotropic viscous response, the 2D default)
#: or 'square' (the dx grid; cubic in 3D, the 3D default).
LATTICES = ("hexagonal", "square")
#: Default fluid rows across the channel (the particle spacing is about width / this).
DEFAULT_ROWS = 40
#: Terms of the start-up series: the slowest neglected one is e^(−(2n+1)²π²τ)/(2n+1)³ small.
SERIES_TERMS = 400
# the arguments as both channels mean them (``arguments``: what each is)
CHANNEL_DX = DX(default="width/40, rounded to whole rows")
CHANNEL_WIDTH = Arg("column", "float", "the distance between the walls, m", "positive")
CHANNEL_LENGTH = Arg("channel", "float", "the period along x, m", "positive",
                     default="max(width/4, 4·(H + skin))")
CHANNEL_DEPTH = DEPTH(help="3D only: the period along z, m", default="the length")
CHANNEL_LATTICE = LATTICE(help="start lattice, hexagonal or square",
                          default="hexagonal in 2D, square in 3D")
CHANNEL_LAYERS = LAYERS(default="enough for the support")
BODY_FORCE = Arg("channel", "float", "the driving force along x, m/s² (u_max = F·width²/(8ν))")
WALL_VELOCITY = Arg("channel", "float", "the upper wall's speed along x, m/s")


def poiseuille_profile(eta, tau, terms: int = SERIES_TERMS):
    """Start-up plane Poiseuille flow u/u_max at η = y/L, τ = νt/L² (Morris et al. 1997):
    4η(1−η) − Σ_n 32/(π³(2n+1)³) sin((2n+1)πη) e^(−(2n+1)²π²τ), u_max = F L²/(8ν).
    ``eta``: array (any shape); ``tau`` ≥ 0 a scalar; returns the shape of ``eta``."""
    eta = np.asarray(eta, float)
    k = 2 * np.arange(terms) + 1.0
    series = (32.0 / (math.pi**3 * k**3) * np.exp(-k * k * math.pi**2 * tau)
              * np.sin(np.multiply.outer(eta, k) * math.pi))
    return 4.0 * eta * (1.0 - eta) - series.sum(-1)


def couette_profile(eta, tau, terms: int = 4 * SERIES_TERMS):
    """Start-up plane Couette flow u/V0 at η = y/L, τ = νt/L² (the wall at η = 1 moving at
    V0 from τ = 0): η + Σ_{n≥1} 2(−1)^n/(nπ) sin(nπη) e^(−n²π²τ). Converges slowly near
    η = 1 at small τ (hence more terms). Shapes as ``poiseuille_profile``."""
    eta = np.asarray(eta, float)
    n = np.arange(1, terms + 1, dtype=float)
    series = (2.0 * (-1.0) ** n / (n * math.pi) * np.exp(-n * n * math.pi**2 * tau)
              * np.sin(np.multiply.outer(eta, n) * math.pi))
    return eta + series.sum(-1)


def channel_lattice(dim: int, dx: float, width: float, length: float, depth: float | None,
                    lattice: str, support: float, layers: int | None):
    """Fluid and wall samples of a periodic channel, and the lattice's particle spacing.

    Returns ``(fluid (N, D), lower wall (M_lo, D), upper wall (M_hi, D), dx_eff, length,
    depth, layers)``: rows of samples parallel to the walls, ``round(width / b)`` fluid rows
    of spacing b between the faces y = 0 and y = width (centres at (j + ½)b), ``layers``
    rows of wall samples beyond each face continuing the same lattice, and the period(s)
    rounded to whole columns. ``dx_eff`` = √(area per particle) (the Config's dx: mass
    ρ0·dx_eff^D); for the hexagonal lattice b = (√3/2)·a with a the spacing along x, so
    that a·b ≈ dx². ``support``: the kernel support H in m, or a callable dx_eff ↦ H;
    ``layers`` None: enough rows to cover it.
    """
    if lattice == "hexagonal":
        rows = max(int(round(width / (dx * HEXAGONAL_ROW))), 1)
        b = width / rows
        cols = max(int(round(length / (2.0 * b / math.sqrt(3.0)))), 1)
        a = length / cols
        dx_eff = math.sqrt(a * b)
    else:
        rows = max(int(round(width / dx)), 1)
        b = width / rows
        cols = max(int(round(length / b)), 1)
        a = b
        dx_eff = b
    length = cols * a
    if layers is None:
        h = support(dx_eff) if callable(support) else support
        layers = max(int(math.ceil(h / b - 1e-9)), 1)
    if lattice == "hexagonal":
        xy = hexagonal_lattice(cols, rows + 2 * layers, a, b, first_row=-layers)
    else:
        I, J = np.meshgrid(np.arange(cols), np.arange(-layers, rows + layers), indexing="ij")
        xy = np.stack([(I + 0.5) * a, (J + 0.5) * b], -1).reshape(-1, 2)
    if dim == 3:
        depth_cells = max(int(round(depth / b)), 1)
        depth = depth_cells * b
        z = (np.arange(depth_cells) + 0.5) * b
        xy = np.concatenate([np.column_stack([xy, np.full(len(xy), zk)]) for zk in z])
    y = xy[:, 1]
    fluid = xy[(y > 0) & (y < width)]
    lower, upper = xy[y < 0], xy[y > width]
    return fluid, lower, upper, dx_eff, length, depth, layers


def _channel(flow: str, dim, dx, width, length, depth, lattice, layers, viscosity,
             rest_density, body_force, wall_velocity, numerics, force,
             settings) -> Plan:
    """The shared plan of ``poiseuille`` (flow='poiseuille') and ``couette``."""
    caller = f"{flow}()"
    if numerics is None and "pressure_clamp" not in settings:
        settings = {**settings, "pressure_clamp": "none"}
    numerics = Numerics.collect(numerics, settings, caller=caller)
    check_dim(dim)
    width = positive_float("width", width, "the channel's width L between the walls, m")
    dx = width / DEFAULT_ROWS if dx is None else positive_float(
        "dx", dx, "the particle spacing in metres")
    if width / dx < 4:
        raise ValueError(f"width={width:g} m is only {width / dx:.3g}·dx at dx={dx:g} m: give "
                         f"at least 4 rows across the channel (dx ≤ {width / 4:g} m)")
    lattice = ("hexagonal" if dim == 2 else "square") if lattice is None else lattice
    if lattice not in LATTICES:
        raise ValueError(f"lattice={lattice!r}: choose one of {list(LATTICES)}")
    if lattice == "hexagonal" and dim != 2:
        raise ValueError("lattice='hexagonal' is a 2D lattice: use lattice='square' in 3D")
    rest_density, _ = physical_values(dim, viscosity, rest_density, 0.0)
    if layers is not None:
        layers = layer_count(layers)
    probe = Config(dim=dim, dx=dx, dt=1.0, support_radius=numerics.support_radius,
                   kernel=numerics.kernel, skin=numerics.skin)
    support, skin = probe.support_radius, probe.skin
    # The period must hold both a particle's support and the list's skin on either side.
    shortest = 2.0 * (support + skin) * 1.05
    length = max(width / 4.0, 2.0 * shortest) if length is None else positive_float(
        "length", length, "the channel's period along x, m")
    if dim == 3:
        depth = length if depth is None else positive_float(
            "depth", depth, "the channel's period along z, m")
    elif depth is not None:  # (it was silently ignored)
        raise ValueError(f"depth={depth!r} is a 3D setting (the period along z): leave it out "
                         "for dim=2")
    for name, value in (("length", length), ("depth", depth if dim == 3 else None)):
        if value is not None and value < shortest:
            raise ValueError(f"{name}={value:g} m is shorter than 2·(H + skin) = "
                             f"{shortest:.3g} m: a periodic axis must hold two supports")
    n_rows = width / dx
    counts = scene_size(dim, dx, numerics,
                        tank_hi=[length, width] + ([depth] if dim == 3 else []),
                        layers=layers or 4,
                        n_fluid=int(n_rows * length / dx * ((depth / dx) if dim == 3 else 1)))

    def make():
        # the lattice rounds the period (length, depth) and picks the wall layers
        nonlocal length, depth, layers, numerics
        fluid, lower, upper, dx_eff, length, depth, layers = channel_lattice(
            dim, dx, width, length, depth, lattice,
            numerics.support_radius or (lambda d: probe.kernel.support_factor * d), layers)
        walls = np.concatenate([lower, upper])
        wall_v = np.zeros_like(walls)
        wall_v[len(lower):, 0] = wall_velocity
        nu = float(viscosity)
        if flow == "poiseuille":
            speed = abs(body_force) * width**2 / (8.0 * nu) if nu > 0 else math.inf
            if not math.isfinite(speed) or speed == 0:
                raise ValueError(f"body_force={body_force!r} with viscosity={viscosity!r} gives "
                                 "no steady speed u_max = F·L²/(8ν): give both > 0")
        else:
            speed = abs(wall_velocity)
        v_ref = numerics.speed(speed)
        if numerics.stiffness is None:
            # Weakly compressible, for both solvers: sound speed BASIC_MACH_FACTOR × v_ref (see
            # the module note on why not the iterative solver's stiff default).
            numerics = dataclasses.replace(
                numerics, stiffness=rest_density * (BASIC_MACH_FACTOR * v_ref) ** 2)
        gravity = np.zeros(dim)
        gravity[0] = body_force
        config, params, _ = numerics.setup(
            dim, dx_eff, v_ref,
            dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity),
            viscosity=nu)
        scenario = {"name": flow, "dim": dim, "dx": dx, "width": width, "length": length,
                    "lattice": lattice, "layers": layers, "viscosity": nu,
                    "rest_density": rest_density}
        if dim == 3:
            scenario["depth"] = depth
        if flow == "poiseuille":
            scenario["body_force"] = float(body_force)
        else:
            scenario["wall_velocity"] = float(wall_velocity)
        geometry = {"channel_width": width, "channel_length": length, "lattice": lattice,
                    "layers": layers, "steady_speed": speed, "n_lower_wall": int(len(lower)),
                    "n_upper_wall": int(len(upper)),
                    "reynolds_number": speed * width / nu if nu > 0 else math.inf,
                    "viscous_time": width**2 / nu if nu > 0 else math.inf}
        # make_case wants fluid centres dx/2 inside the tank faces; a hexagonal row sits
        # b/2 = 0.465·dx from the wall face, so the case's tank box reaches that much further
        # (the walls' samples, not the box, are what the fluid feels).
        margin = max(0.0, 0.5 * config.dx - float(fluid[:, 1].min())) * (1 + 1e-6)
        lower_box = [0.0, -margin] + ([0.0] if dim == 3 else [])
        upper_box = [length, width + margin] + ([depth] if dim == 3 else [])
        periodic = (True, False) + ((True,) if dim == 3 else ())
        return make_case(fluid, walls, config, params, tank_lower=lower_box,
                         tank_upper=upper_box, v_ref=v_ref, scenario=scenario,
                         extra_geometry=geometry, boundary_v=wall_v, periodic=periodic,
                         **numerics.case_options())

    return Plan(counts, make, force)


@scene_builder
def poiseuille(dim: A[int, DIM] = 2, dx: A[float | None, CHANNEL_DX] = None, *,
               width: A[float, CHANNEL_WIDTH] = 1e-3,
               length: A[float | None, CHANNEL_LENGTH] = None,
               depth: A[float | None, CHANNEL_DEPTH] = None,
               lattice: A[str | None, CHANNEL_LATTICE] = None,
               layers: A[int | None, CHANNEL_LAYERS] = None,
               viscosity: A[float, VISCOSITY] = 1e-6,
               rest_density: A[float, REST_DENSITY] = 1000.0,
               body_force: A[float, BODY_FORCE] = 2e-4, numerics: Numerics | None = None,
               force: bool = False, **settings):
    """Start-up of plane Poiseuille flow: fluid at rest between two walls at rest (inner
    faces y = 0 and y = width), driven along x by a uniform body force from t = 0.

    The defaults are Morris et al.'s (1997) case: L = 1 mm, ν = 1e-6 m²/s, F = 2e-4 m/s², so
    u_max = F L²/(8ν) = 2.5e-5 m/s, Re = u_max L/ν = 0.025 and τ = νt/L² = t in seconds.
    Compare ``case.state`` velocities with ``poiseuille_profile(y/width, ν t/width²)``.

    Args:
        dim: 2 or 3 (3D: z periodic too).
        dx: particle spacing, m (default width/40): the fluid rows are rounded to a whole
            number across the width, the period to whole columns; ``case.config.dx`` is
            the lattice's √(area per particle), within a few % of dx.
        width: L, the distance between the walls' inner faces, m.
        length: the period along x, m (default max(L/4, 4·(H + skin))).
        depth: along z (3D, default ``length``).
        lattice: 'hexagonal' (2D default) or 'square' (3D default; see the module note).
        layers: wall sample rows beyond each face (default: enough to cover H).
        viscosity: kinematic viscosity, m²/s.
        rest_density: kg/m^dim.
        body_force: F along +x, m/s².
        numerics: as in ``builders.dambreak``; ``v_ref`` defaults to u_max and
            ``pressure_clamp`` to 'none' (unless given).
        force: build even above the estimated memory.

    ``case.geometry`` records the width, period, lattice, u_max ('steady_speed'), Re and the
    viscous time L²/ν (s).
    """
    body_force = finite_float("body_force", body_force, "the driving force along x, m/s²")
    return _channel("poiseuille", dim, dx, width, length, depth, lattice, layers, viscosity,
                    rest_density, body_force, 0.0, numerics, force, settings)


@scene_builder
def couette(dim: A[int, DIM] = 2, dx: A[float | None, CHANNEL_DX] = None, *,
            width: A[float, CHANNEL_WIDTH] = 1e-3,
            length: A[float | None, CHANNEL_LENGTH] = None,
            depth: A[float | None, CHANNEL_DEPTH] = None,
            lattice: A[str | None, CHANNEL_LATTICE] = None,
            layers: A[int | None, CHANNEL_LAYERS] = None,
            viscosity: A[float, VISCOSITY] = 1e-6,
            rest_density: A[float, REST_DENSITY] = 1000.0,
            wall_velocity: A[float, WALL_VELOCITY] = 2.5e-5, numerics: Numerics | None = None,
            force: bool = False, **settings):
    """Start-up of plane Couette flow: fluid at rest between two walls (inner faces y = 0
    and y = width); from t = 0 the upper wall's samples move along x at ``wall_velocity``
    (``make_case(boundary_v=...)``), the lower ones stay at rest.

    The defaults are Morris et al.'s (1997) case: L = 1 mm, ν = 1e-6 m²/s, V0 = 2.5e-5 m/s,
    Re = 0.025, τ = t in seconds. Compare with ``couette_profile(y/width, ν t/width²)``.
    Arguments as ``poiseuille`` with ``wall_velocity`` (V0, m/s, ≠ 0) instead of the body
    force (there is none).
    """
    wall_velocity = finite_float("wall_velocity", wall_velocity,
                                 "the upper wall's speed along x, m/s")
    if wall_velocity == 0:
        raise ValueError("wall_velocity=0 leaves the channel at rest: give the upper wall's "
                         "speed along x in m/s (e.g. 2.5e-5)")
    return _channel("couette", dim, dx, width, length, depth, lattice, layers, viscosity,
                    rest_density, 0.0, wall_velocity, numerics, force, settings)
