"""An open channel (a flume): a stream of prescribed depth and speed over a flat floor, fed
by an inflow buffer and drained by an outflow buffer (``core.open_boundary``).

The channel is [0, length) along x between the inlet plane x = 0 and the outlet plane
x = length, over a floor whose top face is y = 0 (in 3D between side walls at z = 0 and
z = width). The stream starts uniform — depth ``depth``, speed ``speed`` everywhere — so a
run measures how well the boundaries hold it: its depth, its discharge, and whatever the
outlet reflects back upstream. The floor runs under both buffers and one support beyond;
the parking lot of the particles out of the domain lies under the floor, H + skin clear
of it (``OpenBoundary.park_positions``).
"""
from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from ..core.config import positive_float
from ..core.open_boundary import FLUID, INLET, OUTLET, PARKED, OpenBoundary
from .case import Case, make_case
from .checks import check_dim, gravity_magnitude, layer_count, physical_values, whole_cells
from .geometry import fluid_block
from .numerics import Numerics

__all__ = ["channel"]

#: Spare capacity (parked particles) as a fraction of the particles in the domain and its
#: buffers: what the stream may gain over its start (a rising depth, the outlet lagging).
DEFAULT_SPARE = 0.25


def _floor(x_lo, x_hi, dx, layers, dim, width):
    """Wall samples under the face y = 0 from x_lo to x_hi (and in 3D side walls at z = 0
    and z = width up to ``top``): ``layers`` rows at spacing dx, (M, D), m."""
    n_x = whole_cells("channel length", x_hi - x_lo, dx)
    xs = x_lo + (np.arange(n_x) + 0.5) * dx
    ys = -(np.arange(layers) + 0.5) * dx
    if dim == 2:
        return np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    n_z = whole_cells("width", width, dx)
    zs = (np.arange(-layers, n_z + layers) + 0.5) * dx  # the floor under the side walls too
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)


def _side_walls(x_lo, x_hi, dx, layers, width, top):
    """3D: the walls at z < 0 and z > width, from the floor to ``top``, (M, 3), m."""
    n_x, n_y = whole_cells("channel length", x_hi - x_lo, dx), whole_cells("height", top, dx)
    xs = x_lo + (np.arange(n_x) + 0.5) * dx
    ys = (np.arange(n_y) + 0.5) * dx
    zs = np.concatenate([-(np.arange(layers) + 0.5) * dx, width + (np.arange(layers) + 0.5) * dx])
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)


def channel(dim: int = 2, dx: float = 0.02, *, length: float = 1.0, depth: float = 0.2,
            speed: float = 0.5, width: float = 0.2, layers: int = 3,
            spare: float = DEFAULT_SPARE, outflow: str = "inflow", viscosity: float = 1e-6,
            rest_density: float = 1000.0, gravity: float = 9.81,
            numerics: Numerics | None = None, **settings) -> Case:
    """A uniform stream ``depth`` deep at ``speed`` through an open channel ``length`` long.

    Args:
        dim: 2 or 3.
        dx: particle spacing, m.
        length: from the inlet plane (x = 0) to the outlet plane, m.
        depth: the stream's depth (the inlet buffer's; the fluid starts at it), m.
        speed: the inflow speed U along +x (the fluid starts at it), m/s.
        width: 3D: the channel's width between its side walls, m.
        layers: wall sample layers of the floor (and side walls).
        spare: parked capacity as a fraction of the particles in domain and buffers.
        outflow: how the outlet buffer moves, 'inflow' or 'frozen' (``OpenBoundary``).
        viscosity, rest_density, gravity: the physics (m²/s, kg/m^dim, m/s²).
        numerics, **settings: the numerics (``Numerics``), as in every builder.

    The buffers are ceil((H + skin)/dx) layers long; the expected speed for the CFL step
    is U + √(g·depth), the stream's plus its surface waves'.
    """
    numerics = Numerics.collect(numerics, settings, caller="channel()")
    check_dim(dim)
    dx = positive_float("dx", dx, "the particle spacing in metres")
    length = positive_float("length", length, "the channel's length in metres")
    depth = positive_float("depth", depth, "the stream's depth in metres")
    speed = positive_float("speed", speed, "the inflow speed in m/s")
    width = positive_float("width", width, "the channel's width in metres (3D)")
    layers = layer_count(layers)
    if not (isinstance(spare, (int, float)) and spare > 0):
        raise ValueError(f"spare={spare!r} must be a fraction > 0 (e.g. {DEFAULT_SPARE})")
    _, g_abs = physical_values(dim, viscosity, rest_density, gravity)
    physical = dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity)
    v_ref = numerics.speed(speed + math.sqrt(g_abs * depth))
    config, params, _ = numerics.setup(dim, dx, v_ref, physical, viscosity=float(viscosity),
                                       gravity=gravity_magnitude(gravity, dim))
    reach = config.support_radius + config.skin
    n_buffer = int(math.ceil(reach / dx - 1e-9)) + 1
    buffer = n_buffer * dx
    n_len, n_depth = whole_cells("length", length, dx), whole_cells("depth", depth, dx)
    length, depth = n_len * dx, n_depth * dx
    if dim == 3:
        width = whole_cells("width", width, dx) * dx
    z = [width] if dim == 3 else []
    # the stream from the inlet buffer's start to the outlet buffer's end, all at U
    stream = fluid_block([-buffer, 0.0] + [0.0] * (dim - 2), [length + buffer, depth] + z, dx)
    s = stream[:, 0]
    kind = np.where(s < 0, INLET, np.where(s >= length, OUTLET, FLUID)).astype(np.int8)
    n_parked = int(math.ceil(spare * len(stream)))
    # the parking lot: under the floor, H + skin clear of its lowest layer
    spacing = 1.05 * reach
    x_lo, x_hi = -buffer - reach, length + buffer + reach
    row = max(int((x_hi - x_lo) // spacing), 1)
    plane = max(int(width // spacing), 1) if dim == 3 else 1
    park_top = -(layers * dx) - 1.5 * reach
    origin = [x_lo + 0.5 * spacing, park_top] + ([0.5 * spacing] if dim == 3 else [])
    u = [speed] + [0.0] * (dim - 1)
    ob = OpenBoundary(axis=0, x_in=0.0, x_out=length, inlet_length=buffer,
                      outlet_length=buffer, inflow_velocity=tuple(u), surface=depth,
                      park_origin=tuple(origin),
                      park_spacing=spacing, park_row=row, park_plane=plane,
                      outflow=outflow)
    n_all = len(stream) + n_parked
    park = ob.park_positions(n_all)
    x = np.concatenate([stream, park[len(stream):]])
    kind = np.concatenate([kind, np.full(n_parked, PARKED, np.int8)])
    walls = _floor(x_lo - 0.5 * reach, x_hi + 0.5 * reach, dx, layers, dim, width)
    top = depth + 2 * reach  # the side walls rise above the stream
    if dim == 3:
        walls = np.concatenate([walls, _side_walls(x_lo - 0.5 * reach, x_hi + 0.5 * reach, dx,
                                                   layers, width, top)])
    lower = [x_lo - reach, float(np.min(park[:, 1])) - 0.5 * dx] + ([0.0] if dim == 3 else [])
    upper = [x_hi + reach, top] + z
    config = dataclasses.replace(config, open_boundary=ob)
    scenario = {"name": "channel", "dim": dim, "dx": dx, "length": length, "depth": depth,
                "speed": speed, **({"width": width} if dim == 3 else {}), "layers": layers,
                "spare": spare, "outflow": outflow}
    case = make_case(x, walls, config, params, tank_lower=lower, tank_upper=upper,
                     v_ref=v_ref, scenario=scenario,
                     extra_geometry={"depth": depth, "length": length, "buffer": buffer,
                                     "capacity": n_all, "parked": n_parked},
                     **numerics.case_options())
    dtype = case.state.fluid.x.dtype
    v = np.where((kind == PARKED)[:, None], 0.0, np.asarray(u)[None, :])
    fluid = dataclasses.replace(case.state.fluid, v=jnp.asarray(v, dtype),
                                kind=jnp.asarray(kind))
    return dataclasses.replace(case, state=dataclasses.replace(case.state, fluid=fluid))
