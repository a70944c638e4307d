"""Circular Couette flow (Taylor–Couette at low Reynolds number): fluid between an inner
cylinder of layered samples turning at a prescribed ω about the origin and a fixed outer
cylinder, no gravity. The curved, moving-wall counterpart of the plane channels: the steady
flow u_θ(r) = A r + B/r and the torque on the inner cylinder are exact, so the run measures
the viscous operator together with the no-slip rule of a *rotating, curved* body.

The inner cylinder is the case's wheel (``wheel_motion='prescribed'``, ``wheel_omega=ω``):
the loads on it are the wheel's observables (``wheel_torque``, with its pressure and
viscous parts), what the waterwheel's torque is made of. The outer cylinder is the case's
static wall. 2D only (the plane of the flow; per unit depth).

Fluid starts at rest on concentric rings at radii R1 + (k + ½)·dx (``lattice='rings'``) or
on the same rings jittered by ±0.15·dx (``lattice='jittered'``): the issue's two starts.
No free surface: the state equation runs without its p ≥ 0 clamp by default, and the
stiffness defaults to a sound speed 10× the inner wall's speed, as for the channels (the
iterative solver's own stiff default, gain 0.5 per iteration, turns the rings into shells
that slip past each other: torque 2.4× the exact one, a flat profile between two jumps).
The rings stay ordered in this laminar shear, where the plain viscous operator reads 0.78
(cubic) – 0.94 (Wendland) of the viscosity: the builder turns on
``viscosity_correction='isotropic'`` (``core.isotropy``), which reads 1.00–1.04.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Annotated as A

import numpy as np

from ..core.config import Config
from ..core.settings import finite_float, positive_float
from .arguments import DIM, DX, LATTICE, LAYERS, REST_DENSITY, SEED, VISCOSITY, Arg
from .checks import layer_count, physical_values
from .case import make_case
from .numerics import BASIC_MACH_FACTOR, Numerics
from .plan import Plan, scene_builder
from .sizing import scene_size

__all__ = ["TC_LATTICES", "taylor_couette", "taylor_couette_profile", "taylor_couette_torque"]

#: Fluid starts: 'rings' (concentric rings, spacing dx along and across them) or
#: 'jittered' (the same rings, each particle moved by up to ±0.15·dx on each axis).
TC_LATTICES = ("rings", "jittered")
#: Default fluid rings across the gap (dx = gap / this).
DEFAULT_RINGS = 16
#: Jitter of ``lattice='jittered'``, as a fraction of dx (uniform in ±this on each axis).
JITTER = 0.15
INNER_RADIUS = Arg("cylinders", "float", "the rotating inner cylinder's radius R1, m", "positive")
OUTER_RADIUS = Arg("cylinders", "float", "the fixed outer cylinder's radius R2, m", "positive")
INNER_OMEGA = Arg("wheel", "float", "the inner cylinder's angular velocity ω, rad/s")
TC_DX = DX(default="(R2 − R1)/16")
TC_LATTICE = LATTICE(help="start lattice, rings or jittered")
TC_SEED = SEED(help="seed of the jittered lattice's offsets")
TC_LAYERS = LAYERS(default="enough for the support")


def taylor_couette_profile(r, inner_radius: float, outer_radius: float, omega: float):
    """Steady u_θ(r) = A r + B/r, m/s, of the inner cylinder (radius R1, m) turning at
    ``omega`` (rad/s) inside the fixed outer one (R2): A = −ωR1²/(R2² − R1²),
    B = ωR1²R2²/(R2² − R1²). ``r``: array of radii, m; returns its shape."""
    r = np.asarray(r, float)
    r1, r2 = float(inner_radius), float(outer_radius)
    a = -omega * r1**2 / (r2**2 - r1**2)
    b = omega * r1**2 * r2**2 / (r2**2 - r1**2)
    return a * r + b / r


def taylor_couette_torque(inner_radius: float, outer_radius: float, omega: float,
                          viscosity: float, rest_density: float) -> float:
    """Steady torque of the fluid on the inner cylinder per unit depth, N·m/m:
    −4πμωR1²R2²/(R2² − R1²), μ = ρ0ν (it opposes ω; the outer wall feels the opposite)."""
    r1, r2 = float(inner_radius), float(outer_radius)
    mu = float(rest_density) * float(viscosity)
    return -4.0 * math.pi * mu * omega * r1**2 * r2**2 / (r2**2 - r1**2)


def _rings(r_lo: float, count: int, dx: float, step: float) -> np.ndarray:
    """``count`` concentric rings of samples at spacing ≈ dx, radii r_lo + k·step; (M, 2)."""
    out = []
    for k in range(count):
        r = r_lo + k * step
        n = max(3, int(round(2.0 * math.pi * r / dx)))
        # Stagger alternate rings by half a spacing: a hexagon-like packing across rings.
        a = 2.0 * math.pi * (np.arange(n) + 0.5 * (k % 2)) / n
        out.append(r * np.stack([np.cos(a), np.sin(a)], -1))
    return np.concatenate(out) if out else np.zeros((0, 2))


@scene_builder
def taylor_couette(dim: A[int, DIM] = 2,
                   dx: A[float | None, TC_DX] = None, *,
                   inner_radius: A[float, INNER_RADIUS] = 1e-3,
                   outer_radius: A[float, OUTER_RADIUS] = 2e-3,
                   wheel_omega: A[float, INNER_OMEGA] = 5.0,
                   viscosity: A[float, VISCOSITY] = 1e-5,
                   rest_density: A[float, REST_DENSITY] = 1000.0,
                   lattice: A[str, TC_LATTICE] = "rings",
                   seed: A[int, TC_SEED] = 0,
                   layers: A[int | None, TC_LAYERS] = None,
                   numerics: Numerics | None = None, force: bool = False, **settings):
    """Circular Couette flow between an inner cylinder (radius R1) turning at ``wheel_omega`` and
    a fixed outer cylinder (R2), fluid at rest at t = 0, no gravity.

    The defaults: R1 = 1 mm, R2 = 2 mm, ω = 5 rad/s (ωR1 = 5 mm/s), ν = 1e-5 m²/s, so
    Re = ωR1(R2 − R1)/ν = 0.5 and the viscous time (R2 − R1)²/ν = 0.1 s; ν = 5e-7 gives
    Re = 10. The slowest start-up mode decays like e^(−π²νt/(R2−R1)²): one viscous time
    is within 1e-4 of the steady flow. Compare with ``taylor_couette_profile`` and
    ``taylor_couette_torque``.

    Args:
        dim: 2 (the flow's plane; 3D with a periodic axis is not built yet).
        dx: particle spacing, m (default (R2 − R1)/16): the gap holds round((R2 − R1)/dx)
            fluid rings.
        inner_radius, outer_radius: R1 < R2, the cylinders' surfaces, m. Samples lie dx/2,
            3dx/2, … inside the inner and outside the outer surface.
        wheel_omega: the inner cylinder's held angular velocity ω, rad/s (≠ 0; the
            cylinder is the case's wheel, ``wheel_motion='prescribed'``).
        viscosity (m²/s), rest_density (kg/m²).
        lattice: 'rings' or 'jittered' (``TC_LATTICES``); seed: the jitter's random seed.
        layers: sample rings of each cylinder (default: enough to cover H).
        numerics: as in ``builders.dambreak``; ``pressure_clamp`` defaults to 'none',
            ``viscosity_correction`` to 'isotropic' (``core.isotropy``: without it the
            rings' lattice gives the shear 0.78–0.85 of the viscosity, cubic spline) and
            the stiffness to ρ0·(10·ωR1)².
        force: build even above the estimated memory.

    ``case.geometry`` records the radii, ω, Re, the viscous time, the analytic torque
    ('torque_analytic', N·m/m) and the sample counts.
    """
    if dim != 2:
        raise ValueError(f"dim={dim!r}: taylor_couette is built in 2D (the flow's plane; its "
                         "loads are per unit depth). A 3D cylinder with a periodic axis is "
                         "not available yet")
    if numerics is None:
        # No free surface: no clamp. The rings stay ordered in this laminar shear, where
        # the plain viscous term's response depends on the direction (0.78 of the torque).
        settings = {"pressure_clamp": "none", "viscosity_correction": "isotropic", **settings}
    numerics = Numerics.collect(numerics, settings, caller="taylor_couette()")
    r1 = positive_float("inner_radius", inner_radius, "the inner cylinder's radius R1, m")
    r2 = positive_float("outer_radius", outer_radius, "the outer cylinder's radius R2, m")
    if r2 <= r1:
        raise ValueError(f"outer_radius={r2:g} m must exceed inner_radius={r1:g} m: the fluid "
                         "fills the gap between them")
    omega = finite_float("wheel_omega", wheel_omega,
                         "the inner cylinder's angular velocity, rad/s")
    if omega == 0:
        raise ValueError("wheel_omega=0 leaves the fluid at rest: give the inner cylinder's "
                         "angular velocity in rad/s (e.g. 5)")
    gap = r2 - r1
    dx = gap / DEFAULT_RINGS if dx is None else positive_float(
        "dx", dx, "the particle spacing in metres")
    n_rings = int(round(gap / dx))
    if n_rings < 4:
        raise ValueError(f"the gap R2 − R1 = {gap:g} m is only {gap / dx:.3g}·dx at dx={dx:g} m: "
                         f"give at least 4 rings across it (dx ≤ {gap / 4:g} m)")
    if lattice not in TC_LATTICES:
        raise ValueError(f"lattice={lattice!r}: choose one of {list(TC_LATTICES)}")
    rest_density, _ = physical_values(dim, viscosity, rest_density, 0.0)
    nu = float(viscosity)
    if not nu > 0:
        raise ValueError(f"viscosity={viscosity!r}: circular Couette flow needs ν > 0 (m²/s)")
    step = gap / n_rings  # the rings' radial spacing (dx rounded to fill the gap)
    probe = Config(dim=dim, dx=step, dt=1.0, support_radius=numerics.support_radius,
                   kernel=numerics.kernel, skin=numerics.skin)
    layers = (max(int(math.ceil(probe.support_radius / step - 1e-9)), 1) if layers is None
              else layer_count(layers))
    if r1 - layers * step <= 0:
        raise ValueError(f"inner_radius={r1:g} m holds fewer than {layers} sample rings at "
                         f"dx={step:.3g} m: enlarge it or refine dx")
    r_out = r2 + layers * step
    counts = scene_size(dim, step, numerics, tank_hi=[2 * r_out, 2 * r_out],
                        layers=layers, n_fluid=int(math.pi * (r2**2 - r1**2) / step**2))

    def make():
        fluid = _rings(r1 + 0.5 * step, n_rings, step, step)
        if lattice == "jittered":
            rng = np.random.default_rng(seed)
            fluid = fluid + rng.uniform(-JITTER, JITTER, fluid.shape) * step
        inner = _rings(r1 - (layers - 0.5) * step, layers, step, step)
        outer = _rings(r2 + 0.5 * step, layers, step, step)
        speed = abs(omega) * r1
        v_ref = numerics.speed(speed)
        chosen = numerics  # with the weakly compressible stiffness when none was given
        if chosen.stiffness is None:
            chosen = dataclasses.replace(
                chosen, stiffness=rest_density * (BASIC_MACH_FACTOR * v_ref) ** 2)
        # The disk's mean area per particle sets the Config's dx (mass ρ0·dx²).
        dx_eff = math.sqrt(math.pi * (r2**2 - r1**2) / len(fluid))
        config, params, _ = chosen.setup(
            dim, dx_eff, v_ref,
            dict(viscosity=nu, rest_density=rest_density, gravity=np.zeros(dim)),
            viscosity=nu, wheel_motion="prescribed")
        scenario = {"name": "taylor_couette", "dim": dim, "dx": dx, "inner_radius": r1,
                    "outer_radius": r2, "wheel_omega": omega, "viscosity": nu,
                    "rest_density": rest_density, "lattice": lattice, "seed": int(seed),
                    "layers": layers}
        torque = taylor_couette_torque(r1, r2, omega, nu, rest_density)
        geometry = {"inner_radius": r1, "outer_radius": r2, "wheel_omega": omega,
                    "lattice": lattice,
                    "layers": layers, "rings": n_rings, "ring_spacing": step,
                    "steady_speed": speed, "reynolds_number": speed * gap / nu,
                    "viscous_time": gap**2 / nu, "torque_analytic": torque,
                    "n_inner_samples": int(len(inner)), "n_outer_samples": int(len(outer))}
        box = r_out + step
        return make_case(fluid, outer, config, params, tank_lower=[-box, -box],
                         tank_upper=[box, box], v_ref=v_ref, scenario=scenario,
                         extra_geometry=geometry, wheel_samples=inner, axle=[0.0, 0.0],
                         wheel_omega=omega, **chosen.case_options())

    return Plan(counts, make, force)
