"""Scenario builders returning a ``Case``: initial state, default params, config, geometry."""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax.numpy as jnp
import numpy as np

from ..core.config import (CFL_FACTOR, Config, check_time_step, max_stable_dt, positive_float,
    stiffness_for_gain)
from .geometry import akinci_volumes, fluid_block, min_distance, rigid_body, tank_walls
from ..neighbours.system import NeighbourSystem, make_neighbour_system, resolve_backend
from ..core.rigid import WheelState, moving_positions, rotate
from .geometry import paddle_wheel_inertia, paddle_wheel_samples
from ..core.solvers import BasicSESPH, get_solver
from ..core.state import BoundaryState, FluidState, Params, State, validate_params

#: Pressure gain (see ``config.pressure_gain``) used to pick a default stiffness for the
#: iterative solver from dt: each iteration removes about this fraction of the error.
DEFAULT_GAIN = 0.5
#: Default sound speed of the basic solver as a multiple of the expected flow speed
#: (weakly compressible rule of thumb: density error ~ (v/c)² ≈ 1 %).
BASIC_MACH_FACTOR = 10.0


@dataclasses.dataclass
class Case:
    """Everything a run needs. Not a pytree: pass ``case.params`` (a pytree) to transforms.

    Attributes:
        state: initial ``State``.
        params: default ``Params``.
        config: static ``Config``.
        geometry: plain description (tank bounds, column size, particle counts, v_ref …).
        neighbour_system: the jax-md neighbour machinery for this particle set.
        neighbours: a neighbour list allocated for ``state`` (grown when it overflows).
        scenario: builder name and arguments, enough to rebuild the case.
    """

    state: State
    params: Params
    config: Config
    geometry: dict
    neighbour_system: NeighbourSystem
    neighbours: Any
    scenario: dict

    @property
    def n_fluid(self) -> int:
        return int(self.state.fluid.x.shape[0])

    @property
    def n_boundary(self) -> int:
        return int(self.state.boundary.x.shape[0])


def make_case(fluid_x, boundary_x, config: Config, params: Params, *, tank_lower, tank_upper,
              v_ref: float, scenario: dict | None = None, check_dt: bool = True,
              extra_geometry: dict | None = None, dtype=None, wheel_samples=None, axle=None,
              wheel_angle: float = 0.0, wheel_omega: float = 0.0) -> Case:
    """Validate a particle set and assemble a Case.

    Args:
        fluid_x: (N, D) fluid particle positions, m.
        boundary_x: (M, D) boundary samples of one static body (the tank), m.
        config, params: settings; ``config.dt`` is checked against the CFL limit for
            ``v_ref`` and the sound-speed limit of ``params.stiffness`` unless ``check_dt``
            is False (then you own stability).
        tank_lower, tank_upper: inner faces of the tank, m; fluid must lie inside.
        v_ref: the largest flow speed expected, m/s (for the CFL check).
        dtype: float dtype of the state (default: JAX's default float).
        wheel_samples: optional (M_w, D) body-frame samples of a rigid body turning about a
            fixed axle through ``axle`` (D,) (parallel to z in 3D): any shape, e.g. from
            ``geometry.paddle_wheel_samples`` or sampled from a mesh. Its swept circle must
            stay inside the tank and it must not overlap the fluid at the start.
        wheel_angle, wheel_omega: initial θ (rad) and ω (rad/s) of the wheel; with
            ``config.wheel_motion='prescribed'`` ω stays at ``wheel_omega``.
    """
    config = dataclasses.replace(config,
                                 neighbour_backend=resolve_backend(config.neighbour_backend))
    dim, dx = config.dim, config.dx
    fluid_x = np.asarray(fluid_x, float)
    boundary_x = np.asarray(boundary_x, float)
    if fluid_x.ndim != 2 or fluid_x.shape[1] != dim or fluid_x.shape[0] == 0:
        raise ValueError(f"fluid positions must have shape (N>0, {dim}), got {fluid_x.shape}")
    if boundary_x.ndim != 2 or boundary_x.shape[1] != dim:
        raise ValueError(f"boundary positions must have shape (M, {dim}), got {boundary_x.shape}")
    validate_params(params, dim)
    lo, hi = np.asarray(tank_lower, float), np.asarray(tank_upper, float)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(hi))))
    outside = np.any((fluid_x < lo - tol) | (fluid_x > hi + tol), axis=1)
    if outside.any():
        k = int(np.argmax(outside))
        raise ValueError(
            f"{int(outside.sum())} fluid particles lie outside the tank {lo.tolist()}–{hi.tolist()} m "
            f"(first: {fluid_x[k].tolist()}): shrink the fluid or enlarge the tank"
        )
    near = np.any((fluid_x < lo + 0.5 * dx - tol) | (fluid_x > hi - 0.5 * dx + tol), axis=1)
    gap = min_distance(fluid_x, boundary_x)
    if near.any() or gap < 0.5 * dx - 1e-9:
        where = fluid_x[int(np.argmax(near))].tolist() if near.any() else None
        raise ValueError(
            "fluid overlaps the walls: particle centres must lie at least dx/2 = "
            f"{0.5 * dx:.3g} m inside the tank faces and from every boundary sample "
            f"(closest sample {gap:.3g} m" + (f"; first offender at {where}" if where else "")
            + "): shrink or move the fluid"
        )
    wheel_x, wheel_info = None, {}
    if wheel_samples is not None:
        wheel_x, wheel_info = _check_wheel(wheel_samples, axle, wheel_angle, fluid_x, lo, hi, dx,
                                           dim)
        if config.wheel_motion == "prescribed":
            v_ref = max(v_ref, abs(float(wheel_omega)) * wheel_info["swept_radius"])
    elif config.wheel_motion != "free" or axle is not None:
        raise ValueError("wheel settings given without wheel_samples: pass the wheel's body-frame "
                         "samples, or leave axle/wheel_motion out")
    if check_dt:
        check_time_step(config, float(params.stiffness), float(params.rest_density), v_ref)

    dtype = jnp.result_type(float) if dtype is None else dtype
    h = config.support_radius
    volume = akinci_volumes(boundary_x, config.kernel, h, dim)
    rho0 = float(params.rest_density)
    fluid = FluidState(
        x=jnp.asarray(fluid_x, dtype), v=jnp.zeros(fluid_x.shape, dtype),
        rho=jnp.full(fluid_x.shape[0], rho0, dtype), p=jnp.zeros(fluid_x.shape[0], dtype),
    )
    boundary = BoundaryState(
        x=jnp.asarray(boundary_x, dtype), v=jnp.zeros(boundary_x.shape, dtype),
        volume=jnp.asarray(volume, dtype),
    )
    wheel = body = None
    if wheel_x is not None:
        body = rigid_body(wheel_samples, axle, config.kernel, h, dim, dtype=dtype)
        wheel = WheelState(angle=jnp.asarray(wheel_angle, dtype),
                           angular_velocity=jnp.asarray(wheel_omega, dtype))
    state = State(fluid=fluid, boundary=boundary, time=jnp.asarray(0.0, dtype),
                  step=jnp.asarray(0, jnp.int32), wheel=wheel, wheel_body=body)
    # The search box must hold every particle for the whole run: the closed tank does (the
    # wheel's swept circle lies inside it).
    # The wall table is built from the samples as stored (in the state's dtype), so a run
    # re-created from its trajectory file gets the identical table (``load_case``).
    nsys = make_neighbour_system(fluid_x, np.asarray(boundary.x, float), h, config.skin,
                                 config.capacity_multiplier, x_moving=wheel_x,
                                 backend=config.neighbour_backend)
    nbrs = nsys.allocate(fluid.x, boundary.x, multiplier=config.capacity_multiplier,
                         x_moving=moving_positions(state))
    geometry = {
        "tank_lower": lo.tolist(), "tank_upper": hi.tolist(), "v_ref": float(v_ref),
        "n_fluid": int(fluid_x.shape[0]), "n_boundary": int(boundary_x.shape[0]),
        "search_box_origin": nsys.origin.tolist(), "search_box": nsys.box.tolist(),
        **(extra_geometry or {}),
    }
    if wheel_x is not None:
        geometry["wheel"] = {**geometry.get("wheel", {}), **wheel_info}
    return Case(state=state, params=params, config=config, geometry=geometry,
                neighbour_system=nsys, neighbours=nbrs, scenario=scenario or {})


def _check_wheel(samples, axle, angle, fluid_x, lo, hi, dx, dim):
    """Validate a rigid wheel against the tank and the fluid; world positions + a summary."""
    samples = np.asarray(samples, float)
    if samples.ndim != 2 or samples.shape[1] != dim or samples.shape[0] == 0:
        raise ValueError(f"wheel samples must have shape (M>0, {dim}), got {samples.shape}")
    if axle is None:
        raise ValueError("a wheel needs its axle position (axle=[x, y] or [x, y, z], m)")
    c = np.asarray(axle, float).reshape(-1)
    if c.shape != (dim,) or not np.all(np.isfinite(c)):
        raise ValueError(f"axle={np.asarray(axle).tolist()} must be {dim} finite coordinates (m)")
    if np.any(c[:2] <= lo[:2]) or np.any(c[:2] >= hi[:2]):
        raise ValueError(f"axle {c.tolist()} lies outside the tank {lo.tolist()}–{hi.tolist()} m: "
                         "move it inside")
    # The body turns: everything its samples sweep (plus the dx/2 of solid beyond the
    # outermost samples) must stay clear of the walls' inner faces.
    swept = float(np.max(np.linalg.norm(samples[:, :2], axis=1))) + 0.5 * dx
    room = float(np.min(np.concatenate([c[:2] - lo[:2], hi[:2] - c[:2]])))
    if swept > room + 1e-9:
        raise ValueError(
            f"the wheel sweeps a circle of radius {swept:.4g} m about the axle {c.tolist()}, but "
            f"the nearest wall face is {room:.4g} m away: shorten the paddles (or the body), or "
            "move the axle")
    if dim == 3:
        z = samples[:, 2] + c[2]
        if z.min() - 0.5 * dx < lo[2] - 1e-9 or z.max() + 0.5 * dx > hi[2] + 1e-9:
            raise ValueError(
                f"the wheel spans z = {z.min() - 0.5 * dx:.4g}…{z.max() + 0.5 * dx:.4g} m, outside "
                f"the channel depth {lo[2]:.4g}…{hi[2]:.4g} m: narrow the wheel or centre it")
    world = c + np.asarray(rotate(jnp.asarray(samples), float(angle)))
    gap = min_distance(fluid_x, world)
    if gap < 0.5 * dx - 1e-9:
        raise ValueError(
            f"the wheel overlaps the fluid at the start (closest fluid particle {gap:.3g} m from a "
            f"wheel sample; at least dx/2 = {0.5 * dx:.3g} m needed): move the wheel or the water, "
            "or remove the fluid inside it (geometry.remove_overlap)")
    return world, {"axle": c.tolist(), "swept_radius": swept, "n_samples": int(len(samples))}


def _magnitude(gravity) -> float:
    """|g| of a magnitude or a vector, m/s²."""
    return float(np.linalg.norm(np.atleast_1d(np.asarray(gravity, float))))


def _settings(dim, dx, v_ref, *, dt, stiffness, solver, iterations, tolerance, kernel,
              support_radius, chunk_length, rest_density, boundary_pressure="akinci",
              skin=None, wheel_motion="free", neighbour_backend="auto"):
    """Pick a consistent (config, stiffness): fill in whatever the caller left as None."""
    if isinstance(solver, str):
        solver = solver.lower()
        options = {} if solver == "basic" else {"iterations": iterations, "tolerance": tolerance}
        solver_obj = get_solver(solver, **options)
    else:
        solver_obj = get_solver(solver)
    base = dict(dim=dim, dx=dx, support_radius=support_radius, kernel=kernel, solver=solver_obj,
                chunk_length=chunk_length, boundary_pressure=boundary_pressure, skin=skin,
                wheel_motion=wheel_motion, neighbour_backend=neighbour_backend)
    cfl_dt = CFL_FACTOR * dx / v_ref
    basic = isinstance(solver_obj, BasicSESPH)
    if stiffness is None:
        if basic:
            stiffness = rest_density * (BASIC_MACH_FACTOR * v_ref) ** 2
        else:
            probe = Config(dt=dt or cfl_dt, **base)
            stiffness = stiffness_for_gain(probe, rest_density, DEFAULT_GAIN)
    if dt is None:
        probe = Config(dt=cfl_dt, **base)
        dt = max_stable_dt(probe, float(stiffness), rest_density, v_ref)
    return Config(dt=dt, **base), float(stiffness)


def _tank_case(dim, dx, fluid_hi, tank_hi, v_ref, scenario, layers, geometry, settings,
               physical, check_dt, dtype, wheel: dict | None = None) -> Case:
    """A fluid block [0, fluid_hi] in a closed layered tank [0, tank_hi]: shared by builders.

    ``wheel``: optional ``make_case`` wheel arguments (wheel_samples, axle, …)."""
    config, k = _settings(dim, dx, v_ref, rest_density=physical["rest_density"], **settings)
    params = Params.create(dim, stiffness=k, dtype=dtype, **physical)
    lower = [0.0] * dim
    return make_case(fluid_block(lower, fluid_hi, dx), tank_walls(lower, tank_hi, dx, layers=layers),
                     config, params, tank_lower=lower, tank_upper=tank_hi, v_ref=v_ref,
                     scenario=scenario, check_dt=check_dt, dtype=dtype, extra_geometry=geometry,
                     **(wheel or {}))


def _column(dim, dx, width, height, depth, tank_length, tank_height, rest_density) -> dict:
    """Validated dam-break geometry (column a × 2a at the back wall of a closed tank),
    snapped to whole cells of dx so walls and fluid share one lattice."""
    if dim not in (2, 3):
        raise ValueError(f"dim={dim!r} is not supported: use 2 or 3")
    width = positive_float("width", width, "the column width in metres")
    height = positive_float("height", height, "the column height in metres")
    if dx is None:
        dx = width / (50 if dim == 2 else 12)
    dx = positive_float("dx", dx, "the particle spacing in metres")
    if not rest_density > 0:
        raise ValueError(f"rest_density={rest_density!r} must be > 0 (e.g. 1000 kg/m^dim)")
    if dim == 2 and depth is not None:
        raise ValueError("depth is a 3D setting: leave it out for dim=2")
    depth = width if depth is None and dim == 3 else depth
    tank_length = 5.0 * width if tank_length is None else tank_length
    tank_height = 1.25 * height if tank_height is None else tank_height

    def snap(v):
        return max(int(round(v / dx)), 1) * dx

    return {"dx": dx, "width": width, "height": height, "depth": depth,
            "tank_length": tank_length, "tank_height": tank_height, "snap": snap,
            "col_hi": [snap(width), snap(height)] + ([snap(depth)] if dim == 3 else []),
            "tank_hi": [snap(tank_length), snap(tank_height)] + ([snap(depth)] if dim == 3 else [])}


def dambreak(dim: int = 2, dx: float | None = None, *, width: float = 1.0, height: float = 2.0,
             depth: float | None = None, tank_length: float | None = None,
             tank_height: float | None = None, layers: int = 3, viscosity: float = 1e-6,
             stiffness: float | None = None, rest_density: float = 1000.0,
             gravity: float = 9.81, dt: float | None = None, solver="sesph",
             iterations: int = 10, tolerance: float | None = None, kernel="cubic",
             support_radius: float | None = None, chunk_length: int = 50,
             boundary_pressure: str = "akinci", skin: float | None = None,
             neighbour_backend: str = "auto",
             check_dt: bool = True, dtype=None) -> Case:
    """Dam break: a water column (width a, height 2a by default) at the back wall of a closed tank.

    Coordinates: the back wall's inner face is x = 0, the floor y = 0; in 3D the column spans
    the full tank depth z ∈ [0, depth]. Lengths in m, times in s.

    Args:
        dim: 2 or 3.
        dx: particle spacing, m (default width/50 in 2D, width/12 in 3D).
        width, height: water column a × 2a (Martin & Moyce 1952 use height = 2·width).
        depth: 3D only, tank and column depth (default = width).
        tank_length: default 5·width (the front can run 4a before the far wall);
            tank_height: default 1.25·height; both rounded to whole dx.
        layers: boundary sample layers per wall (default 3).
        viscosity (m²/s), stiffness (Pa), rest_density, gravity (m/s²): physical parameters.
            ``stiffness`` None → chosen from dt (iterative SESPH: pressure gain 0.5 per
            iteration; basic: sound speed 10× the Ritter front speed 2√(g·height)).
        dt: time step, s (default: the largest stable one).
        solver: 'sesph' (iterative, ``iterations`` fixed iterations, optional ``tolerance``)
            or 'basic', or a Solver instance.
        kernel: 'cubic' or 'wendland'; support_radius: H, m (default 2·dx).
        boundary_pressure: 'akinci' (default, energy-consistent) or 'mirror' (see Config).
        skin: neighbour-list skin, m (default 0.5·dx; see Config).
        neighbour_backend: 'auto', 'kdtree' or 'jax-md' (see Config).
        check_dt: reject a dt above the CFL / sound-speed limit (default True).
        dtype: state dtype (default JAX's default float; float64 needs x64 enabled).
    """
    g = _column(dim, dx, width, height, depth, tank_length, tank_height, rest_density)
    dx, width, height, depth, tank_length, tank_height = (
        g["dx"], g["width"], g["height"], g["depth"], g["tank_length"], g["tank_height"])
    col_hi, tank_hi = g["col_hi"], g["tank_hi"]
    v_ref = 2.0 * math.sqrt(_magnitude(gravity) * height)
    scenario = {"name": "dambreak", "dim": dim, "dx": dx, "width": width, "height": height,
                "depth": depth, "tank_length": tank_length, "tank_height": tank_height,
                "layers": layers}
    return _tank_case(
        dim, dx, col_hi, tank_hi, v_ref, scenario, layers,
        {"column_width": col_hi[0], "column_height": col_hi[1], "layers": layers},
        dict(dt=dt, stiffness=stiffness, solver=solver, iterations=iterations,
             tolerance=tolerance, kernel=kernel, support_radius=support_radius,
             chunk_length=chunk_length, boundary_pressure=boundary_pressure, skin=skin,
             neighbour_backend=neighbour_backend),
        dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity),
        check_dt, dtype)


def hydrostatic_tank(dim: int = 2, dx: float = 0.05, *, width: float = 1.0,
                     fill: float = 1.0, layers: int = 3, viscosity: float = 1e-6,
                     stiffness: float | None = None, rest_density: float = 1000.0,
                     gravity: float = 9.81, dt: float | None = None, solver="sesph",
                     iterations: int = 10, tolerance: float | None = None, kernel="cubic",
                     support_radius: float | None = None, chunk_length: int = 50,
                     boundary_pressure: str = "akinci", skin: float | None = None,
                     neighbour_backend: str = "auto",
                     check_dt: bool = True, dtype=None) -> Case:
    """Water at rest, ``width`` wide (and deep in 3D) and ``fill`` high, in a closed tank.

    The analytic pressure is p = ρ0·g·(fill − y). The lid sits at 1.5·fill, above the water,
    so nothing can leave the search box. Arguments as in ``dambreak``.
    """
    if dim not in (2, 3):
        raise ValueError(f"dim={dim!r} is not supported: use 2 or 3")
    dx = positive_float("dx", dx, "the particle spacing in metres")

    def snap(v):
        return max(int(round(v / dx)), 1) * dx

    w, f = snap(width), snap(fill)
    col_hi = [w, f] + ([w] if dim == 3 else [])
    tank_hi = [w, snap(1.5 * fill)] + ([w] if dim == 3 else [])
    v_ref = math.sqrt(2.0 * _magnitude(gravity) * fill)
    scenario = {"name": "hydrostatic_tank", "dim": dim, "dx": dx, "width": width,
                "fill": fill, "layers": layers}
    return _tank_case(
        dim, dx, col_hi, tank_hi, v_ref, scenario, layers, {"fill_height": f, "layers": layers},
        dict(dt=dt, stiffness=stiffness, solver=solver, iterations=iterations,
             tolerance=tolerance, kernel=kernel, support_radius=support_radius,
             chunk_length=chunk_length, boundary_pressure=boundary_pressure, skin=skin,
             neighbour_backend=neighbour_backend),
        dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity),
        check_dt, dtype)


def waterwheel(dim: int = 2, dx: float | None = None, *, width: float = 1.0,
               height: float = 2.0, depth: float | None = None,
               tank_length: float | None = None, tank_height: float | None = None,
               layers: int = 3, paddles: int = 6, hub_radius: float | None = None,
               paddle_length: float | None = None, paddle_thickness: float | None = None,
               axle=None, wheel_width: float | None = None, wheel_density: float | None = None,
               wheel_inertia: float | None = None, wheel_friction: float = 0.0,
               wheel_load: float = 0.0, wheel_motion: str = "free", wheel_omega: float = 0.0,
               wheel_angle: float = 0.0, viscosity: float = 1e-6,
               stiffness: float | None = None, rest_density: float = 1000.0,
               gravity: float = 9.81, dt: float | None = None, solver="sesph",
               iterations: int = 10, tolerance: float | None = None, kernel="cubic",
               support_radius: float | None = None, chunk_length: int = 50,
               boundary_pressure: str = "akinci", skin: float | None = None,
               neighbour_backend: str = "auto",
               check_dt: bool = True, dtype=None) -> Case:
    """Waterwheel: a dam-break column (a × 2a) at the back wall surges into a paddle wheel.

    The closed channel and the column are those of ``dambreak`` (same arguments and
    coordinates). The wheel — a hub plus ``paddles`` flat radial paddles, sampled with
    layers of boundary samples in its own frame — turns on a fixed axle (the z axis in 3D)
    under the fluid's pressure and viscous torque: I ω̇ = τ − c_f ω − τ_load.

    Args (lengths in m, defaults scale with the column width a):
        paddles: number of paddles (≥ 1, default 6; paddle 0 points down at θ = 0).
        hub_radius: default 0.1·a. paddle_length: from the hub surface, default 0.4·a.
        paddle_thickness: default 3·dx (≥ 2·dx so fluid on the two faces never interact);
            rounded to whole dx.
        axle: [x, y] (3D: [x, y, z]); default x = 2·a, y = tip radius + 0.1·a, z = depth/2.
        wheel_width: 3D only, the paddles' extent along the axle (default depth − 4·dx).
        wheel_density: solid density in kg/m^dim (default 0.5·rest_density) → the inertia
            from the geometry (``geometry.paddle_wheel_inertia``), unless ``wheel_inertia``
            (kg·m², per unit depth in 2D) is given.
        wheel_friction: axle friction c_f (N·m·s); wheel_load: load torque τ_load (N·m),
            acting against the counter-clockwise sense (the surge along the floor drives the
            lower paddles, so the wheel turns counter-clockwise, ω > 0).
        wheel_motion: 'free', or 'prescribed' to hold ω at ``wheel_omega`` (0: fixed wheel).
        wheel_omega, wheel_angle: initial ω (rad/s) and θ (rad).
        Everything else as in ``dambreak``.
    """
    if dim == 2 and wheel_width is not None:
        raise ValueError("wheel_width is a 3D setting: leave it out for dim=2")
    g = _column(dim, dx, width, height, depth, tank_length, tank_height, rest_density)
    dx, width, height, depth, tank_length, tank_height = (
        g["dx"], g["width"], g["height"], g["depth"], g["tank_length"], g["tank_height"])
    col_hi, tank_hi, snap = g["col_hi"], g["tank_hi"], g["snap"]
    if int(paddles) != paddles or paddles < 1:
        raise ValueError(f"paddles={paddles!r} must be a whole number >= 1")
    paddles = int(paddles)

    hub_radius = positive_float("hub_radius", 0.1 * width if hub_radius is None else hub_radius,
                                "the hub radius in metres")
    paddle_length = positive_float(
        "paddle_length", 0.4 * width if paddle_length is None else paddle_length,
        "the paddle length from the hub surface, in metres")
    paddle_thickness = positive_float(
        "paddle_thickness", 3 * dx if paddle_thickness is None else paddle_thickness,
        "the paddle thickness in metres (at least 2·dx)")
    if paddle_thickness < 1.5 * dx:
        raise ValueError(
            f"paddle_thickness={paddle_thickness:g} m rounds to fewer than 2 sample layers "
            f"(2·dx = {2 * dx:g} m): fluid on the two faces would interact through the paddle")
    paddle_thickness = snap(paddle_thickness)
    tip = hub_radius + paddle_length
    if axle is None:
        axle = [2.0 * width, tip + 0.1 * width] + ([0.5 * tank_hi[2]] if dim == 3 else [])
    axle = [float(a) for a in np.asarray(axle, float).reshape(-1)]
    if dim == 3:
        wheel_width = tank_hi[2] - 4 * dx if wheel_width is None else wheel_width
        wheel_width = snap(positive_float("wheel_width", wheel_width,
                                          "the wheel's extent along the axle, in metres"))
    if wheel_inertia is None:
        density = 0.5 * rest_density if wheel_density is None else wheel_density
        density = positive_float("wheel_density", density, "the wheel's solid density, kg/m^dim")
        wheel_inertia = paddle_wheel_inertia(dim, density, paddles, hub_radius, paddle_length,
                                             paddle_thickness, wheel_width)
    elif wheel_density is not None:
        raise ValueError("give wheel_inertia or wheel_density, not both")
    samples = paddle_wheel_samples(dim, dx, paddles, hub_radius, paddle_length,
                                   paddle_thickness, wheel_width, phase=-0.5 * math.pi)
    v_ref = 2.0 * math.sqrt(_magnitude(gravity) * height)
    wheel_geometry = {"paddles": paddles, "hub_radius": hub_radius,
                      "paddle_length": paddle_length, "paddle_thickness": paddle_thickness,
                      "tip_radius": tip, "width": wheel_width}
    scenario = {"name": "waterwheel", "dim": dim, "dx": dx, "width": width, "height": height,
                "depth": depth, "tank_length": tank_length, "tank_height": tank_height,
                "layers": layers, "paddles": paddles, "hub_radius": hub_radius,
                "paddle_length": paddle_length, "paddle_thickness": paddle_thickness,
                "axle": axle, "wheel_width": wheel_width, "wheel_omega": float(wheel_omega),
                "wheel_angle": float(wheel_angle)}
    return _tank_case(
        dim, dx, col_hi, tank_hi, v_ref, scenario, layers,
        {"column_width": col_hi[0], "column_height": col_hi[1], "layers": layers,
         "wheel": wheel_geometry},
        dict(dt=dt, stiffness=stiffness, solver=solver, iterations=iterations,
             tolerance=tolerance, kernel=kernel, support_radius=support_radius,
             chunk_length=chunk_length, boundary_pressure=boundary_pressure, skin=skin,
             wheel_motion=wheel_motion, neighbour_backend=neighbour_backend),
        dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity,
             wheel_inertia=wheel_inertia, wheel_friction=wheel_friction, wheel_load=wheel_load),
        check_dt, dtype,
        wheel=dict(wheel_samples=samples, axle=axle, wheel_angle=wheel_angle,
                   wheel_omega=wheel_omega))


BUILDERS = {"dambreak": dambreak, "hydrostatic_tank": hydrostatic_tank, "waterwheel": waterwheel}


def rebuild_case(scenario: dict, config: dict, params: dict) -> Case:
    """Re-create a Case from the metadata a trajectory stores (``Trajectory.scenario`` etc.).

    Args:
        scenario: builder name and geometry arguments (``case.scenario``).
        config: ``Config.to_dict()``; params: the run's parameters (SI, as stored).
    """
    args = dict(scenario)
    name = args.pop("name", None)
    if name not in BUILDERS:
        raise ValueError(f"cannot rebuild scenario {name!r}: known builders are {sorted(BUILDERS)}")
    cfg = Config.from_dict(config)
    if name == "waterwheel":
        args.update(wheel_inertia=params["wheel_inertia"], wheel_friction=params["wheel_friction"],
                    wheel_load=params["wheel_load"], wheel_motion=cfg.wheel_motion)
    return BUILDERS[name](
        **args, viscosity=params["viscosity"], stiffness=params["stiffness"],
        rest_density=params["rest_density"], gravity=params["gravity"], dt=cfg.dt,
        solver=cfg.solver, kernel=cfg.kernel.name, support_radius=cfg.support_radius,
        chunk_length=cfg.chunk_length, boundary_pressure=cfg.boundary_pressure, skin=cfg.skin,
        neighbour_backend=cfg.neighbour_backend)
