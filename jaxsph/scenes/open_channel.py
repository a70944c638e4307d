"""An open channel (a flume): a stream of prescribed depth and speed over a flat floor, fed
by an inflow buffer and drained by an outflow buffer (``core.open_boundary``); the builder
``channel`` and the stream's plan that ``river.river_wheel`` puts a wheel into.

The channel is [0, length) along x between the inlet plane x = 0 and the outlet plane
x = length, over a floor whose top face is y = 0 (in 3D between side walls at z = 0 and
z = stream_width). The stream starts uniform — depth ``stream_depth``, speed
``stream_speed`` everywhere — so a run measures how well the boundaries hold it: its
depth, its discharge, and whatever the outlet reflects back upstream. The floor runs under
both buffers and one support beyond; the parking lot of the particles out of the domain
lies under the floor, H + skin clear of it (``OpenBoundary.park_positions``).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Annotated as A

import jax.numpy as jnp
import numpy as np

from ..core.config import positive_float
from ..core.open_boundary import (FLUID, INLET, OUTFLOWS, OUTLET, PARKED, PROFILES,
                                   OpenBoundary, inflow_velocity)
from .arguments import DIM, DX, GRAVITY, LAYERS, OBSTACLES, REST_DENSITY, VISCOSITY, Arg
from .bodies import BODY_KEYS, _entries, _place_bodies
from .case import Case, make_case
from .checks import check_dim, gravity_magnitude, layer_count, physical_values, whole_cells
from .geometry import fluid_block
from .numerics import Numerics
from .plan import Plan, scene_builder
from .sizing import placed_mesh, scene_size
from .wheels import check_wheel_clear_of_bodies

__all__ = ["DEFAULT_SPARE", "StreamPlan", "channel", "plan_stream"]

#: Spare capacity (parked particles) as a fraction of the particles in the domain and its
#: buffers: what the stream may gain over its start (a rising depth, the outlet lagging).
DEFAULT_SPARE = 0.25

# the arguments of the open channels (channel, river_wheel): [channel] length, [stream] …
OPEN_LENGTH = Arg("channel", "float", "the open channel's length from the inlet plane "
                                      "(x = 0) to the outlet plane, m", "positive")
STREAM_DEPTH = Arg("stream", "float", "the stream's depth h at the inlet (the water starts "
                                      "at it), m", "positive")
STREAM_SPEED = Arg("stream", "float", "the inflow speed U along +x (the water starts at "
                                      "it), m/s", "positive")
STREAM_WIDTH = Arg("stream", "float", "3D only: the channel's width between its side "
                                      "walls, m", "positive")
SPARE = Arg("stream", "float", "parked capacity: a fraction of the particles in the domain "
                               "and its buffers (what the stream may gain over its start)",
            "positive")
OUTFLOW = Arg("stream", "str", "how the outlet buffer moves: inflow (at U, a gate drawn "
                               "away at the stream's speed), frozen (each particle at its "
                               "speed when it crossed) or characteristic (at U + c(d − h)/h, "
                               "d the depth at the outlet: waves leave)", choices=OUTFLOWS)
PROFILE = Arg("stream", "str", "the inflow's velocity over its depth: uniform, or power "
                               "(u = U (1 + 1/n) (y/h)^(1/n), mean U)", choices=PROFILES)
EXPONENT = Arg("stream", "float", "n of the power profile (7: the 1/7 law of a turbulent "
                                  "stream)", "positive")


def _floor(x_lo, x_hi, dx, layers, dim, width):
    """Wall samples under the face y = 0 from x_lo to x_hi (in 3D also under the side
    walls): ``layers`` rows at spacing dx, (M, D), m."""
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


@dataclasses.dataclass(frozen=True)
class StreamPlan:
    """An open channel checked and sized, not yet sampled (``plan_stream``).

    Attributes:
        dim, dx: dimension and spacing (m, the lengths below are whole dx).
        length, depth, speed, width: the channel (m, m, m/s; width 3D only, else None).
        layers, spare, outflow: as the builder took them.
        reach: H + skin, m; buffer: each buffer's length, m (whole dx, ≥ reach).
        config, params: the numerics resolved for the expected speed ``v_ref`` (m/s).
        n_stream, n_parked: the stream's particles (domain and buffers) and the parked ones.
        n_walls: the floor's (and side walls') samples for a box ``top`` high.
        top: the side walls' and the search box's top, m.
        bodies: the static obstacles in the stream, checked entries (boxes lower/upper or
            meshes), each between the planes.
        profile, profile_exponent: the inflow's profile over the depth
            (``OpenBoundary.profile``).
    """

    dim: int
    dx: float
    length: float
    depth: float
    speed: float
    width: float | None
    layers: int
    spare: float
    outflow: str
    reach: float
    buffer: float
    config: object
    params: object
    v_ref: float
    n_stream: int
    n_parked: int
    n_walls: int
    top: float
    bodies: tuple = ()
    profile: str = "uniform"
    profile_exponent: float = 7.0

    @property
    def x_range(self) -> tuple[float, float]:
        """The floor's and the parking lot's extent along x, m: a support beyond each
        buffer's end."""
        return -self.buffer - self.reach, self.length + self.buffer + self.reach

    def open_boundary(self) -> OpenBoundary:
        """The inlet and outlet (``core.open_boundary.OpenBoundary``) of this channel."""
        spacing = 1.05 * self.reach
        x_lo, x_hi = self.x_range
        row = max(int((x_hi - x_lo) // spacing), 1)
        plane = max(int(self.width // spacing), 1) if self.dim == 3 else 1
        park_top = -(self.layers * self.dx) - 1.5 * self.reach
        origin = [x_lo + 0.5 * spacing, park_top] + ([0.5 * spacing] if self.dim == 3 else [])
        return OpenBoundary(axis=0, x_in=0.0, x_out=self.length, inlet_length=self.buffer,
                            outlet_length=self.buffer, surface=self.depth,
                            park_origin=tuple(origin), park_spacing=spacing, park_row=row,
                            park_plane=plane, outflow=self.outflow,
                            profile=self.profile, profile_exponent=self.profile_exponent)

    def scenario(self) -> dict:
        """The builder arguments that rebuild this channel (``case.scenario``)."""
        return {"dim": self.dim, "dx": self.dx, "length": self.length,
                "stream_depth": self.depth, "stream_speed": self.speed,
                **({"stream_width": self.width} if self.dim == 3 else {}),
                "layers": self.layers, "spare": self.spare, "outflow": self.outflow,
                "inflow_profile": self.profile, "profile_exponent": self.profile_exponent,
                **({"obstacles": list(self.bodies)} if self.bodies else {})}

    def size(self, numerics: Numerics, wheel=None) -> dict:
        """``sizing.scene_size`` of this channel (its fluid count: the stream and the
        parked capacity; a wheel plan adds its samples)."""
        return scene_size(self.dim, self.dx, numerics, tank_hi=None, layers=self.layers,
                          n_fluid=self.n_stream + self.n_parked, n_boundary=self.n_walls,
                          bodies=self.bodies, wheel=wheel)

    def stream(self) -> np.ndarray:
        """The stream's particles from the inlet buffer's start to the outlet buffer's end
        on the dx lattice, (n_stream, dim), m."""
        z = [self.width] if self.dim == 3 else []
        return fluid_block([-self.buffer, 0.0] + [0.0] * (self.dim - 2),
                           [self.length + self.buffer, self.depth] + z, self.dx)

    def make(self, stream: np.ndarray, numerics: Numerics, *, name: str, scenario: dict,
             geometry: dict | None = None, **wheel) -> Case:
        """The case of this channel holding the particles ``stream`` (the plan's
        ``stream()``, less any the wheel displaces; (N, dim), m) less the obstacles' room,
        all moving at U, plus the parked capacity; ``wheel``: ``make_case``'s wheel
        keywords (no obstacle may stand in the circle it sweeps)."""
        dim, dx = self.dim, self.dx
        x_lo, x_hi = self.x_range
        walls = _floor(x_lo - 0.5 * self.reach, x_hi + 0.5 * self.reach, dx, self.layers, dim,
                       self.width)
        if dim == 3:
            walls = np.concatenate([walls, _side_walls(x_lo - 0.5 * self.reach,
                                                       x_hi + 0.5 * self.reach, dx,
                                                       self.layers, self.width, self.top)])
        # the obstacles as every builder places them (plan_stream checked where they lie)
        room = [self.length, self.top] + ([self.width] if dim == 3 else [])
        n_walls = len(walls)
        stream, walls = _place_bodies(stream, walls, list(self.bodies), dim, dx, self.layers,
                                      room)
        if wheel and self.bodies:
            check_wheel_clear_of_bodies(wheel["wheel_samples"], wheel["axle"],
                                        walls[n_walls:], dx)
        s = stream[:, 0]
        kind = np.where(s < 0, INLET, np.where(s >= self.length, OUTLET, FLUID)).astype(np.int8)
        ob = self.open_boundary()
        n_all = len(stream) + self.n_parked
        park = ob.park_positions(n_all)
        x = np.concatenate([stream, park[len(stream):]])
        kind = np.concatenate([kind, np.full(self.n_parked, PARKED, np.int8)])
        z = [self.width] if dim == 3 else []
        lower = [x_lo - self.reach, float(np.min(park[:, 1])) - 0.5 * dx] + (
            [0.0] if dim == 3 else [])
        upper = [x_hi + self.reach, self.top] + z
        config = dataclasses.replace(self.config, open_boundary=ob)
        case = make_case(x, walls, config, self.params, tank_lower=lower, tank_upper=upper,
                         v_ref=self.v_ref, scenario={"name": name, **scenario},
                         extra_geometry={"floor": 0.0, "depth": self.depth,
                                         "length": self.length,
                                         "buffer": self.buffer, "capacity": n_all,
                                         "parked": self.n_parked, **(geometry or {})},
                         **wheel, **numerics.case_options())
        dtype = case.state.fluid.x.dtype
        u = np.asarray(inflow_velocity(ob, self.speed, jnp.asarray(x, dtype)))
        v = np.where((kind == PARKED)[:, None], 0.0, u)  # the stream starts at the inflow's
        fluid = dataclasses.replace(case.state.fluid, v=jnp.asarray(v, dtype),
                                    kind=jnp.asarray(kind))
        return dataclasses.replace(case, state=dataclasses.replace(case.state, fluid=fluid))


def plan_stream(dim, dx, length, stream_depth, stream_speed, stream_width, layers, spare,
                outflow, physical: dict, numerics: Numerics, *, obstacles=(),
                profile="uniform", profile_exponent=7.0, top=None, v_ref=None,
                wheel_motion: str = "free") -> StreamPlan:
    """Check an open channel's arguments (each error names the argument) and size it.

    ``obstacles``: static bodies in the stream (as ``dambreak``'s), each H + skin clear of
    the inlet and outlet planes, above the floor and, in 3D, between the side walls;
    ``top``: the search box's top, m (default: the stream's depth plus two supports);
    ``v_ref``: the expected peak speed, m/s (default U + √(g·depth), the stream's plus its
    surface waves'; ``numerics.v_ref`` wins); ``wheel_motion``: the wheel's, if any.
    """
    check_dim(dim)
    dx = positive_float("dx", dx, "the particle spacing in metres")
    length = positive_float("length", length, "the channel's length in metres")
    depth = positive_float("stream_depth", stream_depth, "the stream's depth in metres")
    speed = positive_float("stream_speed", stream_speed, "the inflow speed in m/s")
    width = positive_float("stream_width", stream_width, "the channel's width in metres (3D)")
    layers = layer_count(layers)
    spare = positive_float("spare", spare, f"a fraction > 0 of the stream (e.g. {DEFAULT_SPARE})")
    if outflow not in OUTFLOWS:
        raise ValueError(f"outflow={outflow!r}: choose one of {', '.join(OUTFLOWS)}")
    if profile not in PROFILES:
        raise ValueError(f"inflow_profile={profile!r}: choose one of {', '.join(PROFILES)}")
    profile_exponent = positive_float("profile_exponent", profile_exponent,
                                      "the power profile's n, in [1, 100] (7: the 1/7 law)")
    if not 1.0 <= profile_exponent <= 100.0:
        raise ValueError(f"profile_exponent={profile_exponent!r} must lie in [1, 100] (7: the "
                         "1/7 law)")
    _, g_abs = physical_values(dim, physical["viscosity"], physical["rest_density"],
                               physical["gravity"])
    # the inflow's top speed (a power profile's at the surface) plus its surface waves'
    top_speed = speed * (1.0 + 1.0 / profile_exponent) if profile == "power" else speed
    v_ref = numerics.speed(max(top_speed + math.sqrt(g_abs * depth), v_ref or 0.0))
    config, params, _ = numerics.setup(dim, dx, v_ref, {**physical, "inflow_speed": speed},
                                       wheel_motion=wheel_motion,
                                       viscosity=float(physical["viscosity"]),
                                       gravity=gravity_magnitude(physical["gravity"], dim))
    reach = config.support_radius + config.skin
    n_buffer = int(math.ceil(reach / dx - 1e-9)) + 1
    buffer = n_buffer * dx
    n_len, n_depth = whole_cells("length", length, dx), whole_cells("stream_depth", depth, dx)
    length, depth = n_len * dx, n_depth * dx
    n_z = whole_cells("stream_width", width, dx) if dim == 3 else 1
    width = n_z * dx if dim == 3 else None
    top = depth + 2 * reach if top is None else max(float(top), depth + 2 * reach)
    n_stream = (n_len + 2 * n_buffer) * n_depth * n_z
    n_parked = int(math.ceil(spare * n_stream))
    bodies = _entries(obstacles, BODY_KEYS, "obstacle", dim)
    for k, body in enumerate(bodies):
        if "mesh" in body:
            lo, hi = (np.asarray(b, float)[:dim] for b in placed_mesh(body).bounds)
        else:
            lo, hi = np.asarray(body["lower"], float), np.asarray(body["upper"], float)
        inside = [(0, reach, length - reach, "stay H + skin inside the inlet (x = 0) and "
                   f"outlet (x = {length:g} m) planes"), (1, 0.0, np.inf, "stand on or above "
                   "the floor (y = 0)")] + ([(2, 0.0, width, f"lie between the side walls "
                                              f"(z = 0 … {width:g} m)")] if dim == 3 else [])
        for axis, a, b, what in inside:
            if lo[axis] < a - 1e-9 or hi[axis] > b + 1e-9:
                raise ValueError(f"obstacle #{k + 1} spans {'xyz'[axis]} = {lo[axis]:.4g}…"
                                 f"{hi[axis]:.4g} m: it must {what}; move or shrink it")
        top = max(top, float(hi[1]) + reach)
    top = whole_cells("height", top, dx) * dx
    x_lo, x_hi = -buffer - reach, length + buffer + reach
    n_floor_x = whole_cells("channel length", x_hi - x_lo + reach, dx)
    n_walls = n_floor_x * layers * ((n_z + 2 * layers) if dim == 3 else 1)
    if dim == 3:
        n_walls += n_floor_x * whole_cells("height", top, dx) * 2 * layers
    return StreamPlan(dim, dx, length, depth, speed, width, layers, spare, outflow, reach,
                      buffer, config, params, v_ref, n_stream, n_parked, n_walls, top,
                      tuple(bodies), profile, profile_exponent)


@scene_builder
def channel(dim: A[int, DIM] = 2, dx: A[float, DX] = 0.02, *,
            length: A[float, OPEN_LENGTH] = 1.0, stream_depth: A[float, STREAM_DEPTH] = 0.2,
            stream_speed: A[float, STREAM_SPEED] = 0.5,
            stream_width: A[float, STREAM_WIDTH] = 0.2, layers: A[int, LAYERS] = 3,
            spare: A[float, SPARE] = DEFAULT_SPARE, outflow: A[str, OUTFLOW] = "inflow",
            inflow_profile: A[str, PROFILE] = "uniform",
            profile_exponent: A[float, EXPONENT] = 7.0,
            obstacles: A[tuple, OBSTACLES] = (), viscosity: A[float, VISCOSITY] = 1e-6,
            rest_density: A[float, REST_DENSITY] = 1000.0,
            gravity: A[float | tuple, GRAVITY] = 9.81,
            numerics: Numerics | None = None, force: bool = False, **settings):
    """A uniform stream ``stream_depth`` deep at ``stream_speed`` through an open channel
    ``length`` long.

    Args:
        dim: 2 or 3.
        dx: particle spacing, m.
        length: from the inlet plane (x = 0) to the outlet plane, m.
        stream_depth: the stream's depth (the inlet buffer's; the water starts at it), m.
        stream_speed: the inflow speed U along +x (the water starts at it), m/s.
        stream_width: 3D: the channel's width between its side walls, m.
        layers: wall sample layers of the floor (and side walls).
        spare: parked capacity as a fraction of the particles in domain and buffers.
        outflow: how the outlet buffer moves, 'inflow', 'frozen' or 'characteristic'
            (``core.open_boundary``).
        inflow_profile: the inflow's velocity over the depth, 'uniform' or 'power'
            (u = U (1 + 1/n) (y/h)^(1/n), mean U; n = ``profile_exponent``); the water
            starts with it everywhere.
        obstacles: static bodies in the stream — boxes ``{"lower": [..], "upper": [..]}``
            or closed meshes, as in ``dambreak`` (a weir, a pier, a sill): layered samples,
            the water in their room left out; each must stay H + skin inside the inlet and
            outlet planes, on or above the floor and (3D) between the side walls.
        viscosity: kinematic viscosity, m²/s.
        rest_density: ρ0, kg/m^dim.
        gravity: a magnitude along −y or a vector, m/s².
        numerics: the numerics (``Numerics``), or its fields as loose keywords, as in
            every builder.
        force: build even beyond the memory available.

    The buffers are ceil((H + skin)/dx) + 1 layers long; the expected speed for the CFL step
    is U + √(g·depth), the stream's plus its surface waves'. Lengths are rounded to whole
    dx.
    """
    numerics = Numerics.collect(numerics, settings, caller="channel()")
    physical = dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity)
    plan = plan_stream(dim, dx, length, stream_depth, stream_speed, stream_width, layers, spare,
                       outflow, physical, numerics, obstacles=obstacles,
                       profile=inflow_profile, profile_exponent=profile_exponent)

    def make():
        return plan.make(plan.stream(), numerics, name="channel", scenario=plan.scenario())

    return Plan(plan.size(numerics), make, force)
