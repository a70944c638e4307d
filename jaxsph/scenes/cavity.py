"""The lid-driven cavity: a closed square (2D) or cube (3D) full of fluid whose top wall, the
lid, slides along +x at a prescribed speed (Ghia, Ghia & Shin 1982 for the 2D reference).

The lid's boundary samples stay where they are but carry the velocity (U_lid, 0[, 0]): it
enters the viscous term and the divergence (``make_case(boundary_v=...)``), so the lid drags
the fluid by viscosity alone. Nothing else moves it (no gravity by default), so the flow's
momentum enters only through the lid. With no free surface the state equation runs without
its p ≥ 0 clamp (``pressure_clamp='none'`` by default here): a clamped closed box lets
particles separate into voids wherever the flow expands.
"""
from __future__ import annotations

import math
from typing import Annotated as A

import numpy as np

from ..core.settings import finite_float, positive_float
from .arguments import DIM, DX, GRAVITY, LAYERS, REST_DENSITY, VISCOSITY, Arg
from .checks import check_dim, layer_count, physical_values, whole_cells
from .case import make_case
from .geometry import fluid_block, tank_walls
from .numerics import Numerics
from .plan import Plan, scene_builder
from .sizing import scene_size

__all__ = ["DEFAULT_CELLS", "lid_driven_cavity", "lid_samples"]

#: Default particles across the cavity (dx = size / DEFAULT_CELLS).
DEFAULT_CELLS = 50
SIZE = Arg("cavity", "float", "side length L of the square (cube), m", "positive")
LID_VELOCITY = Arg("cavity", "float", "the lid's speed along x, m/s (Re = |U_lid|·L/ν)")
CAVITY_DX = DX(default="size/50")


def lid_samples(boundary_x, size: float) -> np.ndarray:
    """Which wall samples (M, D) of a cavity [0, size]^D form the lid: those above the top
    face (y > size) and over the fluid (0 < x, z < size), a bool mask (M,). The corner
    columns beyond the side walls stay at rest (they belong to the side walls)."""
    x = np.asarray(boundary_x, float)
    others = np.delete(x, 1, axis=1)
    return (x[:, 1] > size) & np.all((others > 0.0) & (others < size), axis=1)


@scene_builder
def lid_driven_cavity(dim: A[int, DIM] = 2,
                      dx: A[float | None, CAVITY_DX] = None, *,
                      size: A[float, SIZE] = 1.0, lid_velocity: A[float, LID_VELOCITY] = 1.0,
                      layers: A[int, LAYERS] = 3, viscosity: A[float, VISCOSITY] = 0.01,
                      rest_density: A[float, REST_DENSITY] = 1000.0,
                      gravity: A[float | tuple, GRAVITY] = 0.0,
                      numerics: Numerics | None = None, force: bool = False, **settings):
    """Lid-driven cavity: fluid filling [0, size]^dim, the lid (the wall above y = size)
    sliding along x at ``lid_velocity``; Reynolds number Re = |U_lid|·size/ν.

    The defaults are the classic Re = 100 case (unit cavity, U_lid = 1 m/s, ν = 0.01 m²/s;
    Ghia et al. 1982 tabulate the centreline velocities). The fluid starts at rest on the
    dx lattice; the walls are ``layers`` layers of samples, the lid's (``lid_samples``)
    carrying (U_lid, 0[, 0]) and the rest at rest.

    Args:
        dim: 2 (square cavity) or 3 (cube; the lid moves along x, z is spanwise).
        dx: particle spacing, m (default size/50); the cavity is rounded to whole dx.
        size: side length L, m.
        lid_velocity: U_lid, m/s (≠ 0; negative moves along −x).
        layers: wall sample layers (default 3).
        viscosity: kinematic viscosity, m²/s.
        rest_density: kg/m^dim.
        gravity: m/s², default 0; a magnitude along −y or a vector (in a closed box it only
            adds a hydrostatic pressure).
        numerics: as in ``builders.dambreak``; the expected speed ``v_ref`` defaults to
            |U_lid|. ``pressure_clamp`` defaults to 'none' here (no free surface) unless
            given as a keyword or by a ``numerics`` object, whose value is then used as is.
        force: build even above the estimated memory (see ``registry.estimate``).

    ``case.geometry`` records the cavity size, U_lid, Re and the number of lid samples.
    """
    if numerics is None and "pressure_clamp" not in settings:
        settings = {**settings, "pressure_clamp": "none"}
    numerics = Numerics.collect(numerics, settings, caller="lid_driven_cavity()")
    check_dim(dim)
    size = positive_float("size", size, "the cavity's side length in metres")
    dx = size / DEFAULT_CELLS if dx is None else positive_float(
        "dx", dx, "the particle spacing in metres")
    lid_velocity = finite_float("lid_velocity", lid_velocity, "the lid's speed along x, m/s")
    if lid_velocity == 0:
        raise ValueError("lid_velocity=0 leaves the cavity at rest: give the lid's speed along "
                         "x in m/s (e.g. 1.0; negative moves it along −x)")
    rest_density, _ = physical_values(dim, viscosity, rest_density, gravity)
    layers = layer_count(layers)
    side = whole_cells("size", size, dx) * dx
    upper = [side] * dim
    counts = scene_size(dim, dx, numerics, tank_hi=upper, layers=layers,
                        fluid=[{"lower": [0.0] * dim, "upper": upper}])

    def make():
        v_ref = numerics.speed(abs(lid_velocity))
        config, params, _ = numerics.setup(
            dim, dx, v_ref, dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity),
            viscosity=float(viscosity))
        walls = tank_walls([0.0] * dim, upper, dx, layers=layers)
        lid = lid_samples(walls, side)
        wall_v = np.zeros_like(walls)
        wall_v[lid, 0] = lid_velocity
        scenario = {"name": "lid_driven_cavity", "dim": dim, "dx": dx, "size": size,
                    "lid_velocity": lid_velocity, "layers": layers}
        nu = float(viscosity)
        geometry = {"cavity_size": side, "lid_velocity": lid_velocity, "layers": layers,
                    "n_lid_samples": int(lid.sum()),
                    "reynolds_number": abs(lid_velocity) * side / nu if nu > 0 else math.inf}
        return make_case(fluid_block([0.0] * dim, upper, dx), walls, config, params,
                         tank_lower=[0.0] * dim, tank_upper=upper, v_ref=v_ref, scenario=scenario,
                         extra_geometry=geometry, **numerics.case_options(),
                         boundary_v=wall_v)

    return Plan(counts, make, force)
