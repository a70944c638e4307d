"""Scenario builders returning a ``Case``: initial state, default params, config, geometry.

Every builder takes its scene's geometry, the physical parameters and the shared numerics
settings (``numerics.Numerics``: as ``numerics=Numerics(...)`` or as keyword arguments of the
same names), and records its own arguments in ``case.scenario``, so that ``rebuild_case`` can
re-create any case from the metadata a trajectory stores. A scene file (``scenefile``) names
one of these builders and gives its arguments.

* ``dambreak``: a water column at the back wall of a closed tank.
* ``waterwheel``: the dam break driving a wheel on a fixed axle (paddle wheel or a mesh).
* ``hydrostatic_tank``: water at rest.
* ``custom``: your own tank, fluid (boxes, meshes), static bodies and optional wheel.

All of them accept ``obstacles``: static bodies (boxes or closed meshes) put into the tank;
fluid within dx/2 of a body is removed.
"""
from __future__ import annotations

import inspect
import math
from pathlib import Path

import numpy as np

from ..core.config import Config, positive_float
from ..core.state import Params
from .case import Case, make_case
from .geometry import (fluid_block, paddle_wheel_inertia, paddle_wheel_samples, remove_overlap,
                       tank_walls)
from .importers import boundary_from_mesh, fluid_from_mesh, load_mesh
from .numerics import BASIC_MACH_FACTOR, DEFAULT_GAIN, Numerics

__all__ = ["BASIC_MACH_FACTOR", "BODY_KEYS", "BUILDERS", "Case", "DEFAULT_GAIN", "FLUID_KEYS",
           "Numerics", "builder_arguments", "custom", "dambreak", "hydrostatic_tank",
           "make_case", "rebuild_case", "waterwheel"]

#: Keys of one static body (an ``obstacles`` entry, a scene file's ``[[obstacle]]``):
#: key → (kind, help). A body is a box (lower, upper) or a closed mesh (mesh, scale, translate).
BODY_KEYS = {
    "lower": ("floats", "box: lower corner, m (dim numbers)"),
    "upper": ("floats", "box: upper corner, m (dim numbers)"),
    "mesh": ("path", "a closed mesh file (OBJ, STL, PLY …) instead of a box; 2D uses its "
                     "cross-section z = 0"),
    "scale": ("float", "mesh: scale factor, applied first (e.g. 0.001 for millimetres)"),
    "translate": ("floats", "mesh: translation applied after scaling, m (3 numbers)"),
    "layers": ("int", "boundary sample layers inside the surface (default: the tank's layers)"),
}
#: Keys of one fluid entry (``custom(fluid=[...])``, a scene file's ``[[fluid]]``): a box
#: filled on the dx lattice, or a closed mesh filled by ``importers.fluid_from_mesh``.
FLUID_KEYS = {
    "lower": ("floats", "box: lower corner, m (dim numbers)"),
    "upper": ("floats", "box: upper corner, m (dim numbers)"),
    "mesh": ("path", "a closed mesh file whose volume is filled with fluid, instead of a box"),
    "scale": BODY_KEYS["scale"],
    "translate": BODY_KEYS["translate"],
    "clearance": ("float", "mesh: drop particles closer than this to its surface, m "
                           "(default dx/2)"),
}
#: The built-in paddle wheel's own arguments (not used with a mesh wheel).
PADDLE_ARGS = ("paddles", "hub_radius", "paddle_length", "paddle_thickness", "wheel_width")
#: The mesh wheel's own arguments.
MESH_ARGS = ("wheel_mesh_scale", "wheel_mesh_translate")


def _magnitude(gravity) -> float:
    """|g| of a magnitude or a vector, m/s²."""
    return float(np.linalg.norm(np.atleast_1d(np.asarray(gravity, float))))


def _snapper(dx):
    """v ↦ v rounded to whole cells of dx (at least one), so walls and fluid share a lattice."""
    def snap(v):
        return max(int(round(v / dx)), 1) * dx
    return snap


def _check_dim(dim):
    if dim not in (2, 3):
        raise ValueError(f"dim={dim!r} is not supported: use 2 or 3")


def _column(dim, dx, width, height, depth, tank_length, tank_height, rest_density) -> dict:
    """Validated dam-break geometry (column a × 2a at the back wall of a closed tank),
    snapped to whole cells of dx so walls and fluid share one lattice."""
    _check_dim(dim)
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
    snap = _snapper(dx)
    return {"dx": dx, "width": width, "height": height, "depth": depth,
            "tank_length": tank_length, "tank_height": tank_height, "snap": snap,
            "col_hi": [snap(width), snap(height)] + ([snap(depth)] if dim == 3 else []),
            "tank_hi": [snap(tank_length), snap(tank_height)] + ([snap(depth)] if dim == 3 else [])}


# --------------------------------------------------------------------------- bodies and fluid
def _path(p) -> str:
    """An absolute path (what a case records, so a rebuild works from any directory)."""
    return str(Path(p).expanduser().resolve())


def _entry(spec, keys: dict, what: str, index: int, dim: int) -> dict:
    """One body or fluid entry, checked and normalised (floats, absolute mesh path)."""
    label = f"{what} #{index + 1}"
    if not isinstance(spec, dict):
        raise ValueError(f"{label} must be a table (dict) of {sorted(keys)}, got {spec!r}")
    unknown = sorted(set(spec) - set(keys))
    if unknown:
        raise ValueError(f"{label}: unknown key(s) {', '.join(unknown)}; allowed: "
                         f"{', '.join(keys)}")
    box, mesh = ("lower" in spec or "upper" in spec), "mesh" in spec
    if box == mesh:
        raise ValueError(f"{label}: give either a box (lower and upper) or a mesh, "
                         f"got {sorted(spec)}")
    out = {}
    if box:
        extra = sorted(set(spec) & {"scale", "translate", "clearance"})
        if extra or "lower" not in spec or "upper" not in spec:
            raise ValueError(f"{label}: a box needs lower and upper ({dim} numbers each, m)"
                             + (f" and takes no {', '.join(extra)}" if extra else ""))
        lo, hi = (np.asarray(spec[k], float).reshape(-1) for k in ("lower", "upper"))
        if lo.shape != (dim,) or hi.shape != (dim,) or not np.all(np.isfinite([lo, hi])):
            raise ValueError(f"{label}: lower={spec['lower']!r} and upper={spec['upper']!r} must "
                             f"be {dim} finite numbers each (m)")
        if np.any(hi <= lo):
            raise ValueError(f"{label}: upper={hi.tolist()} must exceed lower={lo.tolist()} on "
                             "every axis")
        out.update(lower=lo.tolist(), upper=hi.tolist())
    else:
        out["mesh"] = _path(spec["mesh"])
        out["scale"] = positive_float(f"{label} scale", spec.get("scale", 1.0),
                                      "the mesh's scale factor")
        if spec.get("translate") is not None:
            t = np.asarray(spec["translate"], float).reshape(-1)
            if t.shape != (3,) or not np.all(np.isfinite(t)):
                raise ValueError(f"{label}: translate={spec['translate']!r} must be 3 finite "
                                 "numbers (m; meshes are 3D even for a 2D scene)")
            out["translate"] = t.tolist()
        if spec.get("clearance") is not None:
            out["clearance"] = float(spec["clearance"])
    if spec.get("layers") is not None:
        if int(spec["layers"]) != spec["layers"] or spec["layers"] < 1:
            raise ValueError(f"{label}: layers={spec['layers']!r} must be a whole number >= 1")
        out["layers"] = int(spec["layers"])
    return out


def _entries(specs, keys, what, dim) -> list:
    if specs is None:
        return []
    if isinstance(specs, dict):
        raise ValueError(f"{what}: give a list of tables (dicts), not one table")
    return [_entry(s, keys, what, i, dim) for i, s in enumerate(specs)]


def _placed_mesh(entry):
    """The trimesh of a mesh entry, scaled then translated."""
    mesh = load_mesh(entry["mesh"])
    if entry.get("scale", 1.0) != 1.0:
        mesh.apply_scale(float(entry["scale"]))
    if entry.get("translate") is not None:
        mesh.apply_translation(np.asarray(entry["translate"], float))
    return mesh


def _body_samples(body, dim, dx, layers) -> np.ndarray:
    """Layered boundary samples (M, dim) inside a box or mesh body, m."""
    layers = body.get("layers", layers)
    if "mesh" in body:
        return boundary_from_mesh(body["mesh"], dx, layers=layers, dim=dim,
                                  scale=body.get("scale", 1.0), translate=body.get("translate"))
    lo, hi = np.asarray(body["lower"]), np.asarray(body["upper"])
    x = fluid_block(lo, hi, dx)  # cell centres inside the box
    if len(x) == 0:
        raise ValueError(f"the box {lo.tolist()}–{hi.tolist()} m is thinner than dx={dx:g} m")
    # Only the outer `layers` cells: a fluid particle at the surface sees a full kernel
    # support of samples, and the hollow core costs nothing.
    depth = np.minimum((x - lo).min(axis=1), (hi - x).min(axis=1))
    return x[depth <= layers * dx + 1e-9 * dx]


def _clear_of(fluid_x, body, dim, dx) -> np.ndarray:
    """The fluid particles (N, dim) at least dx/2 outside ``body``'s surface: each particle
    stands for a cell of dx^dim, so a centre closer than dx/2 puts water inside the solid."""
    fluid_x = np.asarray(fluid_x, float)
    margin = 0.5 * dx - 1e-10  # make_case accepts a gap of dx/2 − 1e-9
    if "mesh" not in body:
        lo, hi = np.asarray(body["lower"]), np.asarray(body["upper"])
        outside = np.linalg.norm(np.maximum(np.maximum(lo - fluid_x, fluid_x - hi), 0.0), axis=1)
        return fluid_x[outside >= margin]
    import trimesh

    mesh = _placed_mesh(body)
    lo, hi = mesh.bounds[0][:dim] - dx, mesh.bounds[1][:dim] + dx
    near = np.all((fluid_x >= lo) & (fluid_x <= hi), axis=1)  # exact distances only near it
    pts = fluid_x[near] if dim == 3 else np.column_stack([fluid_x[near], np.zeros(near.sum())])
    depth = np.concatenate([trimesh.proximity.signed_distance(mesh, pts[k:k + 50_000])
                            for k in range(0, len(pts), 50_000)] or [np.zeros(0)])
    keep = ~near
    keep[np.flatnonzero(near)[-depth >= margin]] = True  # signed distance is > 0 inside
    return fluid_x[keep]


def _place_bodies(fluid_x, walls, bodies, dim, dx, layers, tank_hi):
    """Static samples (walls + bodies) and the fluid with the bodies' room carved out."""
    if not bodies:
        return fluid_x, walls
    hi = np.asarray(tank_hi, float)
    solid = [walls]
    for k, body in enumerate(bodies):
        x = _body_samples(body, dim, dx, layers)
        if np.any(x < -1e-9) or np.any(x > hi + 1e-9):
            raise ValueError(f"obstacle #{k + 1} reaches outside the tank [0, {hi.tolist()}] m: "
                             "move or shrink it")
        # Overlapping bodies: the later one's samples on top of earlier ones are dropped.
        solid.append(remove_overlap(x, np.concatenate(solid[1:]), 0.5 * dx) if k else x)
        fluid_x = _clear_of(fluid_x, body, dim, dx)
    if len(fluid_x) == 0:
        raise ValueError("the obstacles leave no fluid: move them out of the water")
    return fluid_x, np.concatenate(solid)


def _fluid(entries, dim, dx) -> np.ndarray:
    """Fluid particles (N, dim) of boxes and meshes; where entries overlap, the later one's
    particles closer than dx/2 to earlier ones are dropped."""
    parts = []
    for k, e in enumerate(entries):
        if "mesh" in e:
            x = fluid_from_mesh(e["mesh"], dx, dim=dim, clearance=e.get("clearance"),
                                scale=e.get("scale", 1.0), translate=e.get("translate"))
        else:
            x = fluid_block(e["lower"], e["upper"], dx)
            if len(x) == 0:
                raise ValueError(f"fluid #{k + 1}: the box is thinner than dx={dx:g} m")
        parts.append(remove_overlap(x, np.concatenate(parts), 0.5 * dx) if parts else x)
    return np.concatenate(parts)


# --------------------------------------------------------------------------- wheels
def _wheel(dim, dx, snap, tank_hi, *, scale, default_axle, layers, rest_density, paddles,
           hub_radius, paddle_length, paddle_thickness, axle, wheel_width, wheel_mesh,
           wheel_mesh_scale, wheel_mesh_translate, wheel_density, wheel_inertia):
    """Body-frame samples (M_w, dim), axle (dim,), inertia (kg·m², 2D per unit depth), the
    wheel's geometry summary and its scenario arguments: a paddle wheel or a mesh."""
    if wheel_mesh is not None:
        given = [n for n, v in zip(PADDLE_ARGS, (paddles, hub_radius, paddle_length,
                                                 paddle_thickness, wheel_width)) if v is not None]
        if given:
            raise ValueError(f"wheel_mesh replaces the built-in paddle wheel: leave out "
                             f"{', '.join(given)}")
        entry = _entry({"mesh": wheel_mesh, "scale": 1.0 if wheel_mesh_scale is None
                        else wheel_mesh_scale, "translate": wheel_mesh_translate},
                       BODY_KEYS, "wheel_mesh", 0, dim)
        world = _body_samples(entry, dim, dx, layers)
        if axle is None:  # the centre of the mesh's bounding box (z too: the body's middle)
            axle = _placed_mesh(entry).bounds.mean(axis=0)[:dim]
        axle = [float(a) for a in np.asarray(axle, float).reshape(-1)]
        if len(axle) != dim:
            raise ValueError(f"axle={axle} must be {dim} coordinates (m)")
        samples = world - np.asarray(axle)
        if wheel_inertia is None:
            density = positive_float("wheel_density",
                                     0.5 * rest_density if wheel_density is None else wheel_density,
                                     "the wheel's solid density, kg/m^dim")
            # The solid's cells on the dx lattice: I = ρ_w Σ dx^dim (r² + dx²/6) about the
            # axle — each square cell's own polar moment is dx^dim·dx²/6 (exact for a box).
            cells = fluid_from_mesh(entry["mesh"], dx, dim=dim, clearance=0.0,
                                    scale=entry["scale"], translate=entry.get("translate"))
            r2 = np.sum((cells[:, :2] - np.asarray(axle[:2])) ** 2, axis=1) + dx * dx / 6.0
            wheel_inertia = density * dx**dim * float(r2.sum())
        elif wheel_density is not None:
            raise ValueError("give wheel_inertia or wheel_density, not both")
        geometry = {"mesh": entry["mesh"], "scale": entry["scale"],
                    "translate": entry.get("translate")}
        scenario = {"wheel_mesh": entry["mesh"], "wheel_mesh_scale": entry["scale"],
                    "wheel_mesh_translate": entry.get("translate"), "axle": axle}
        return samples, axle, wheel_inertia, geometry, scenario

    given = [n for n, v in zip(MESH_ARGS, (wheel_mesh_scale, wheel_mesh_translate)) if v is not None]
    if given:
        raise ValueError(f"{', '.join(given)} go with wheel_mesh: give the mesh or leave them out")
    paddles = 6 if paddles is None else paddles
    if int(paddles) != paddles or paddles < 1:
        raise ValueError(f"paddles={paddles!r} must be a whole number >= 1")
    paddles = int(paddles)
    hub_radius = positive_float("hub_radius", 0.1 * scale if hub_radius is None else hub_radius,
                                "the hub radius in metres")
    paddle_length = positive_float(
        "paddle_length", 0.4 * scale if paddle_length is None else paddle_length,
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
        axle = default_axle(tip)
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
    geometry = {"paddles": paddles, "hub_radius": hub_radius, "paddle_length": paddle_length,
                "paddle_thickness": paddle_thickness, "tip_radius": tip, "width": wheel_width}
    scenario = {"paddles": paddles, "hub_radius": hub_radius, "paddle_length": paddle_length,
                "paddle_thickness": paddle_thickness, "axle": axle, "wheel_width": wheel_width}
    return samples, axle, wheel_inertia, geometry, scenario


def _check_wheel_clear_of_bodies(samples, axle, solid_bodies, dx):
    """A body in the wheel's swept circle would be hit by the turning wheel."""
    if solid_bodies is None or len(solid_bodies) == 0:
        return
    swept = float(np.max(np.linalg.norm(samples[:, :2], axis=1))) + 0.5 * dx
    r = np.linalg.norm(solid_bodies[:, :2] - np.asarray(axle[:2]), axis=1)
    if np.any(r < swept + 0.5 * dx):
        raise ValueError(f"an obstacle lies in the circle of radius {swept:.4g} m the wheel sweeps "
                         f"about its axle {list(axle)}: move the obstacle or the axle")


# --------------------------------------------------------------------------- assembly
def _assemble(dim, dx, fluid_x, tank_hi, v_ref, layers, numerics: Numerics, physical: dict,
              scenario: dict, geometry: dict, bodies=(), wheel: dict | None = None,
              wheel_motion: str = "free") -> Case:
    """A fluid set in a closed layered tank [0, tank_hi] with static bodies and an optional
    wheel (``make_case`` arguments wheel_samples, axle, …): shared by all builders."""
    config, k = numerics.resolve(dim, dx, v_ref, rest_density=physical["rest_density"],
                                 wheel_motion=wheel_motion)
    dtype = numerics.state_dtype
    params = Params.create(dim, stiffness=k, dtype=dtype, **physical)
    lower = [0.0] * dim
    walls = tank_walls(lower, tank_hi, dx, layers=layers)
    fluid_x, solid = _place_bodies(fluid_x, walls, list(bodies), dim, dx, layers, tank_hi)
    if bodies:
        geometry = {**geometry, "obstacle_samples": int(len(solid) - len(walls))}
        if wheel is not None:
            _check_wheel_clear_of_bodies(wheel["wheel_samples"], wheel["axle"], solid[len(walls):],
                                         dx)
    return make_case(fluid_x, solid, config, params, tank_lower=lower, tank_upper=tank_hi,
                     v_ref=v_ref, scenario=scenario, check_dt=numerics.check_dt, dtype=dtype,
                     extra_geometry=geometry, **(wheel or {}))


# --------------------------------------------------------------------------- builders
def dambreak(dim: int = 2, dx: float | None = None, *, width: float = 1.0, height: float = 2.0,
             depth: float | None = None, tank_length: float | None = None,
             tank_height: float | None = None, layers: int = 3, obstacles=(),
             viscosity: float = 1e-6, rest_density: float = 1000.0, gravity=9.81,
             numerics: Numerics | None = None, **settings) -> Case:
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
        obstacles: static bodies, each a dict: a box ``{"lower": [..], "upper": [..]}`` (m)
            or a closed mesh ``{"mesh": path, "scale": 1.0, "translate": [x, y, z]}``, and
            optionally ``"layers"`` (see ``BODY_KEYS``); fluid within dx/2 of one is removed.
        viscosity (m²/s), rest_density (kg/m^dim), gravity (m/s², a magnitude along −y or a
            vector): physical parameters.
        numerics: a ``Numerics``; any of its fields may also be given as keyword arguments
            (``settings``), which win: dt (s, default the largest stable one), stiffness (Pa,
            None → chosen from dt: iterative SESPH pressure gain 0.5 per iteration; basic:
            sound speed 10× the Ritter front speed 2√(g·height)), solver ('sesph' with
            ``iterations`` fixed iterations and optional ``tolerance``, 'basic', or a Solver),
            kernel ('cubic', 'wendland'), support_radius (m, default 2·dx), chunk_length,
            boundary_pressure ('akinci' default, energy-consistent; or 'mirror'), skin (m,
            default dx/2), capacity_multiplier, neighbour_backend ('auto', 'kdtree',
            'jax-md'), v_ref (m/s), check_dt (default True), dtype (state dtype, default
            JAX's default float; float64 needs x64 enabled).
    """
    numerics = Numerics.collect(numerics, settings, caller="dambreak()")
    g = _column(dim, dx, width, height, depth, tank_length, tank_height, rest_density)
    dx, width, height, depth, tank_length, tank_height = (
        g["dx"], g["width"], g["height"], g["depth"], g["tank_length"], g["tank_height"])
    col_hi, tank_hi = g["col_hi"], g["tank_hi"]
    bodies = _entries(obstacles, BODY_KEYS, "obstacle", dim)
    v_ref = numerics.speed(2.0 * math.sqrt(_magnitude(gravity) * height))
    scenario = {"name": "dambreak", "dim": dim, "dx": dx, "width": width, "height": height,
                "depth": depth, "tank_length": tank_length, "tank_height": tank_height,
                "layers": layers, **({"obstacles": bodies} if bodies else {})}
    return _assemble(
        dim, dx, fluid_block([0.0] * dim, col_hi, dx), tank_hi, v_ref, layers, numerics,
        dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity), scenario,
        {"column_width": col_hi[0], "column_height": col_hi[1], "layers": layers}, bodies)


def hydrostatic_tank(dim: int = 2, dx: float = 0.05, *, width: float = 1.0,
                     fill: float = 1.0, layers: int = 3, obstacles=(), viscosity: float = 1e-6,
                     rest_density: float = 1000.0, gravity=9.81,
                     numerics: Numerics | None = None, **settings) -> Case:
    """Water at rest, ``width`` wide (and deep in 3D) and ``fill`` high, in a closed tank.

    The analytic pressure is p = ρ0·g·(fill − y). The lid sits at 1.5·fill, above the water,
    so nothing can leave the search box. Lengths in m; other arguments (obstacles, physics,
    numerics) as in ``dambreak``; the expected speed is that of a free fall over the fill
    height, √(2·g·fill).
    """
    numerics = Numerics.collect(numerics, settings, caller="hydrostatic_tank()")
    _check_dim(dim)
    dx = positive_float("dx", dx, "the particle spacing in metres")
    snap = _snapper(dx)
    w, f = snap(width), snap(fill)
    col_hi = [w, f] + ([w] if dim == 3 else [])
    tank_hi = [w, snap(1.5 * fill)] + ([w] if dim == 3 else [])
    bodies = _entries(obstacles, BODY_KEYS, "obstacle", dim)
    v_ref = numerics.speed(math.sqrt(2.0 * _magnitude(gravity) * fill))
    scenario = {"name": "hydrostatic_tank", "dim": dim, "dx": dx, "width": width,
                "fill": fill, "layers": layers, **({"obstacles": bodies} if bodies else {})}
    return _assemble(
        dim, dx, fluid_block([0.0] * dim, col_hi, dx), tank_hi, v_ref, layers, numerics,
        dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity), scenario,
        {"fill_height": f, "layers": layers}, bodies)


def waterwheel(dim: int = 2, dx: float | None = None, *, width: float = 1.0,
               height: float = 2.0, depth: float | None = None,
               tank_length: float | None = None, tank_height: float | None = None,
               layers: int = 3, obstacles=(), paddles: int | None = None,
               hub_radius: float | None = None, paddle_length: float | None = None,
               paddle_thickness: float | None = None, axle=None,
               wheel_width: float | None = None, wheel_mesh=None,
               wheel_mesh_scale: float | None = None, wheel_mesh_translate=None,
               wheel_density: float | None = None, wheel_inertia: float | None = None,
               wheel_friction: float = 0.0, wheel_load: float = 0.0, wheel_motion: str = "free",
               wheel_omega: float = 0.0, wheel_angle: float = 0.0, viscosity: float = 1e-6,
               rest_density: float = 1000.0, gravity=9.81, numerics: Numerics | None = None,
               **settings) -> Case:
    """Waterwheel: a dam-break column (a × 2a) at the back wall surges into a wheel.

    The closed channel and the column are those of ``dambreak`` (same arguments and
    coordinates). The wheel — by default a hub plus ``paddles`` flat radial paddles, sampled
    with layers of boundary samples in its own frame; or any closed mesh — turns on a fixed
    axle (the z axis in 3D) under the fluid's pressure and viscous torque:
    I ω̇ = τ − c_f ω − τ_load.

    Args (lengths in m, defaults scale with the column width a):
        paddles: number of paddles (≥ 1, default 6; paddle 0 points down at θ = 0).
        hub_radius: default 0.1·a. paddle_length: from the hub surface, default 0.4·a.
        paddle_thickness: default 3·dx (≥ 2·dx so fluid on the two faces never interact);
            rounded to whole dx.
        axle: [x, y] (3D: [x, y, z]); default x = 2·a, y = tip radius + 0.1·a, z = depth/2
            (mesh wheel: the centre of the mesh's bounding box).
        wheel_width: 3D only, the paddles' extent along the axle (default depth − 4·dx).
        wheel_mesh: a closed mesh file (placed in the scene's coordinates, scaled by
            ``wheel_mesh_scale`` then moved by ``wheel_mesh_translate``, 3 numbers) sampled
            into ``layers`` layers of body-frame samples about the axle, instead of the
            paddle wheel (then leave the paddle arguments out).
        wheel_density: solid density in kg/m^dim (default 0.5·rest_density) → the inertia
            from the geometry (``geometry.paddle_wheel_inertia``; a mesh: ρ_w Σ dx^dim
            (r² + dx²/6) over its cells on the dx lattice), unless ``wheel_inertia`` (kg·m², per unit depth in 2D) is given.
        wheel_friction: axle friction c_f (N·m·s); wheel_load: load torque τ_load (N·m),
            acting against the counter-clockwise sense (the surge along the floor drives the
            lower paddles, so the wheel turns counter-clockwise, ω > 0).
        wheel_motion: 'free', or 'prescribed' to hold ω at ``wheel_omega`` (0: fixed wheel).
        wheel_omega, wheel_angle: initial ω (rad/s) and θ (rad).
        Everything else (obstacles, physics, numerics) as in ``dambreak``.
    """
    numerics = Numerics.collect(numerics, settings, caller="waterwheel()")
    if dim == 2 and wheel_width is not None:
        raise ValueError("wheel_width is a 3D setting: leave it out for dim=2")
    g = _column(dim, dx, width, height, depth, tank_length, tank_height, rest_density)
    dx, width, height, depth, tank_length, tank_height = (
        g["dx"], g["width"], g["height"], g["depth"], g["tank_length"], g["tank_height"])
    col_hi, tank_hi = g["col_hi"], g["tank_hi"]
    bodies = _entries(obstacles, BODY_KEYS, "obstacle", dim)

    def default_axle(tip):
        return [2.0 * width, tip + 0.1 * width] + ([0.5 * tank_hi[2]] if dim == 3 else [])

    samples, axle, inertia, wheel_geometry, wheel_args = _wheel(
        dim, dx, g["snap"], tank_hi, scale=width, default_axle=default_axle, layers=layers,
        rest_density=rest_density, paddles=paddles, hub_radius=hub_radius,
        paddle_length=paddle_length, paddle_thickness=paddle_thickness, axle=axle,
        wheel_width=wheel_width, wheel_mesh=wheel_mesh, wheel_mesh_scale=wheel_mesh_scale,
        wheel_mesh_translate=wheel_mesh_translate, wheel_density=wheel_density,
        wheel_inertia=wheel_inertia)
    v_ref = numerics.speed(2.0 * math.sqrt(_magnitude(gravity) * height))
    scenario = {"name": "waterwheel", "dim": dim, "dx": dx, "width": width, "height": height,
                "depth": depth, "tank_length": tank_length, "tank_height": tank_height,
                "layers": layers, **wheel_args, "wheel_omega": float(wheel_omega),
                "wheel_angle": float(wheel_angle), **({"obstacles": bodies} if bodies else {})}
    return _assemble(
        dim, dx, fluid_block([0.0] * dim, col_hi, dx), tank_hi, v_ref, layers, numerics,
        dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity,
             wheel_inertia=inertia, wheel_friction=wheel_friction, wheel_load=wheel_load),
        scenario, {"column_width": col_hi[0], "column_height": col_hi[1], "layers": layers,
                   "wheel": wheel_geometry}, bodies,
        wheel=dict(wheel_samples=samples, axle=axle, wheel_angle=wheel_angle,
                   wheel_omega=wheel_omega), wheel_motion=wheel_motion)


def custom(dim: int = 2, dx: float | None = None, *, tank_length: float | None = None,
           tank_height: float | None = None, depth: float | None = None, layers: int = 3,
           fluid=(), obstacles=(), paddles: int | None = None, hub_radius: float | None = None,
           paddle_length: float | None = None, paddle_thickness: float | None = None,
           axle=None, wheel_width: float | None = None, wheel_mesh=None,
           wheel_mesh_scale: float | None = None, wheel_mesh_translate=None,
           wheel_density: float | None = None, wheel_inertia: float | None = None,
           wheel_friction: float = 0.0, wheel_load: float = 0.0, wheel_motion: str = "free",
           wheel_omega: float = 0.0, wheel_angle: float = 0.0, viscosity: float = 1e-6,
           rest_density: float = 1000.0, gravity=9.81, numerics: Numerics | None = None,
           **settings) -> Case:
    """Your own scene: fluid boxes and meshes, static bodies and an optional wheel in a
    closed tank [0, tank_length] × [0, tank_height] (× [0, depth] in 3D), lengths in m.

    Args:
        dx: particle spacing, m (required); the tank is rounded to whole dx.
        tank_length, tank_height (required), depth (3D only, required there): the tank's
            inner size, m. layers: boundary sample layers per wall and body (default 3).
        fluid: at least one entry, each a dict: a box ``{"lower": [..], "upper": [..]}``
            filled on the dx lattice, or a closed mesh ``{"mesh": path, "scale", "translate",
            "clearance"}`` filled by ``importers.fluid_from_mesh`` (see ``FLUID_KEYS``).
        obstacles: static bodies as in ``dambreak``.
        axle / wheel_mesh: give either to add a wheel — the built-in paddle wheel about
            ``axle`` (its arguments as in ``waterwheel``; hub_radius default 0.1 m,
            paddle_length 0.4 m) or a mesh. Wheel physics (wheel_density, wheel_inertia,
            wheel_friction, wheel_load, wheel_motion, wheel_omega, wheel_angle) as in
            ``waterwheel``.
        viscosity, rest_density, gravity, numerics: as in ``dambreak``; the expected flow
            speed (``v_ref``) defaults to the dam-break front speed 2√(g·h) of the highest
            fluid particle, h its height above the floor.
    """
    numerics = Numerics.collect(numerics, settings, caller="custom()")
    _check_dim(dim)
    if dx is None:
        raise ValueError("a custom scene needs dx, the particle spacing in metres")
    dx = positive_float("dx", dx, "the particle spacing in metres")
    if tank_length is None or tank_height is None:
        raise ValueError("a custom scene needs tank_length and tank_height (m): the tank's "
                         "inner size")
    if (dim == 3) != (depth is not None):
        raise ValueError("depth (m) is the tank's extent along z: give it for dim=3, and only "
                         "then")
    if not rest_density > 0:
        raise ValueError(f"rest_density={rest_density!r} must be > 0 (e.g. 1000 kg/m^dim)")
    snap = _snapper(dx)
    sizes = [("tank_length", tank_length), ("tank_height", tank_height)] + (
        [("depth", depth)] if dim == 3 else [])
    tank_hi = [snap(positive_float(n, v, "the tank's inner size in metres")) for n, v in sizes]
    entries = _entries(fluid, FLUID_KEYS, "fluid", dim)
    if not entries:
        raise ValueError("a custom scene needs fluid: at least one box (lower, upper) or mesh")
    fluid_x = _fluid(entries, dim, dx)
    bodies = _entries(obstacles, BODY_KEYS, "obstacle", dim)
    h = float(np.max(fluid_x[:, 1])) + 0.5 * dx
    estimate = 2.0 * math.sqrt(_magnitude(gravity) * max(h, 0.0))
    if numerics.v_ref is None and not estimate > 0:
        raise ValueError("no gravity, so no flow speed to expect: give v_ref (m/s)")
    v_ref = numerics.speed(estimate)
    scenario = {"name": "custom", "dim": dim, "dx": dx, "tank_length": tank_length,
                "tank_height": tank_height, "depth": depth, "layers": layers, "fluid": entries,
                **({"obstacles": bodies} if bodies else {})}
    geometry = {"layers": layers}
    physical = dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity,
                    wheel_friction=wheel_friction, wheel_load=wheel_load)
    wheel = None
    if axle is not None or wheel_mesh is not None:
        def default_axle(tip):
            raise ValueError("the paddle wheel of a custom scene needs its axle: axle = [x, y] "
                             "(3D: [x, y, z]), m")

        samples, axle, inertia, wheel_geometry, wheel_args = _wheel(
            dim, dx, snap, tank_hi, scale=1.0, default_axle=default_axle, layers=layers,
            rest_density=rest_density, paddles=paddles, hub_radius=hub_radius,
            paddle_length=paddle_length, paddle_thickness=paddle_thickness, axle=axle,
            wheel_width=wheel_width, wheel_mesh=wheel_mesh, wheel_mesh_scale=wheel_mesh_scale,
            wheel_mesh_translate=wheel_mesh_translate, wheel_density=wheel_density,
            wheel_inertia=wheel_inertia)
        physical["wheel_inertia"] = inertia
        scenario.update(wheel_args, wheel_omega=float(wheel_omega), wheel_angle=float(wheel_angle))
        geometry["wheel"] = wheel_geometry
        wheel = dict(wheel_samples=samples, axle=axle, wheel_angle=wheel_angle,
                     wheel_omega=wheel_omega)
    else:
        stray = [n for n, v in (("paddles", paddles), ("hub_radius", hub_radius),
                                ("paddle_length", paddle_length),
                                ("paddle_thickness", paddle_thickness),
                                ("wheel_width", wheel_width), ("wheel_density", wheel_density),
                                ("wheel_mesh_scale", wheel_mesh_scale),
                                ("wheel_mesh_translate", wheel_mesh_translate))
                 if v is not None] + [n for n, v in (("wheel_omega", wheel_omega),
                                                     ("wheel_angle", wheel_angle)) if v != 0]
        if stray:
            raise ValueError(f"{', '.join(stray)} describe a wheel, but the scene has none: give "
                             "its axle (built-in paddle wheel) or wheel_mesh")
        if wheel_inertia is not None:  # e.g. a stored run's params: harmless without a wheel
            physical["wheel_inertia"] = wheel_inertia
    return _assemble(dim, dx, fluid_x, tank_hi, v_ref, layers, numerics, physical, scenario,
                     geometry, bodies, wheel=wheel, wheel_motion=wheel_motion)


BUILDERS = {"dambreak": dambreak, "hydrostatic_tank": hydrostatic_tank, "waterwheel": waterwheel,
            "custom": custom}


def builder_arguments(name: str) -> dict:
    """The keyword arguments builder ``name`` takes: name → default (``inspect.Parameter.empty``
    if required), its own ones plus every ``Numerics`` field."""
    if name not in BUILDERS:
        raise ValueError(f"unknown builder {name!r}: choose one of {sorted(BUILDERS)}")
    own = {p.name: p.default for p in inspect.signature(BUILDERS[name]).parameters.values()
           if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL) and p.name != "numerics"}
    defaults = Numerics()
    return {**own, **{n: getattr(defaults, n) for n in Numerics.names()}}


def rebuild_case(scenario: dict, config: dict, params: dict) -> Case:
    """Re-create a Case from the metadata a trajectory stores (``Trajectory.scenario`` etc.).

    Works for every builder (and so for every scene file): the builder named in the scenario
    gets back its recorded arguments, the numerics that reproduce ``config`` exactly and each
    stored parameter or config value it takes by name (e.g. wheel_inertia, wheel_motion), so
    the stored values win over the builder's defaults.

    Args:
        scenario: builder name and geometry arguments (``case.scenario``).
        config: ``Config.to_dict()``; params: the run's parameters (SI, as stored).
    """
    args = dict(scenario)
    name = args.pop("name", None)
    if name not in BUILDERS:
        raise ValueError(f"cannot rebuild scenario {name!r}: known builders are {sorted(BUILDERS)}")
    cfg = Config.from_dict(config)
    # check_dt off: the stored dt already ran (or was deliberately unchecked).
    numerics = Numerics.from_config(cfg, stiffness=params["stiffness"], check_dt=False)
    takes = builder_arguments(name)
    stored = {**{k: v for k, v in params.items() if k != "stiffness"},
              **{k: v for k, v in cfg.to_dict().items() if k not in Numerics.names()}}
    extra = {k: v for k, v in stored.items() if k in takes and k not in args}
    return BUILDERS[name](**args, **extra, numerics=numerics)
