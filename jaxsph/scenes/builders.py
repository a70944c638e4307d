"""Scenario builders returning a ``Case``: initial state, default params, config, geometry.

Every builder takes its scene's geometry, the physical parameters and the shared numerics
settings (``numerics.Numerics``: as ``numerics=Numerics(...)`` or as keyword arguments of the
same names), and records its own arguments in ``case.scenario``, so that
``registry.rebuild_case`` can re-create any case from the metadata a trajectory stores. A
scene file (``scenefile``) names one of the builders of ``registry.BUILDERS`` and gives its
arguments. The checks every builder shares are in ``checks``, the size guard in ``sizing``.

* ``dambreak``: a water column at the back wall of a closed tank.
* ``waterwheel``: the dam break driving a wheel on a fixed axle (paddle wheel or a mesh).
* ``hydrostatic_tank``: water at rest.
* ``custom``: your own tank, fluid (boxes, meshes), static bodies and optional wheel.
* ``lid_driven_cavity`` (module ``cavity``): a closed box full of fluid driven by its sliding
  lid (the one builder without ``obstacles``).
* ``taylor_green`` (module ``vortex``): the 2D Taylor–Green vortex in a periodic box (no
  walls, no ``obstacles`` either).
* ``poiseuille``, ``couette`` (module ``channels``): start-up flows in a channel periodic
  along x between two walls (no ``obstacles``).
* ``taylor_couette`` (module ``taylor_couette``): circular Couette flow between a rotating
  inner cylinder (the case's wheel, prescribed ω) and a fixed outer one (no ``obstacles``).

The others accept ``obstacles``: static bodies (boxes or closed meshes) put into the tank;
fluid within dx/2 of a body is removed.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..core.config import finite_float, floor_digits, positive_float, positive_int
from .case import Case, make_case
from .checks import (MAX_LAYERS, MIN_CELLS, check_dim, gravity_magnitude, layer_count,
                     physical_values, snapper, whole_cells)
from .geometry import (fluid_block, paddle_wheel_inertia, paddle_wheel_samples, remove_overlap,
                       tank_walls)
from .importers import boundary_from_mesh, fluid_from_mesh
from .numerics import BASIC_MACH_FACTOR, DEFAULT_GAIN, Numerics
from .sizing import box_cells, placed_mesh, size_guard

__all__ = ["BASIC_MACH_FACTOR", "BODY_KEYS", "Case", "DEFAULT_GAIN", "FLUID_KEYS", "MIN_CELLS",
           "Numerics", "custom", "dambreak", "hydrostatic_tank", "make_case", "waterwheel"]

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


#: Most paddles of the built-in wheel (before the overlap check, which is stricter).
MAX_PADDLES = 10_000


def _column(dim, dx, width, height, depth, tank_length, tank_height, rest_density) -> dict:
    """Validated dam-break geometry (column a × 2a at the back wall of a closed tank),
    snapped to whole cells of dx so walls and fluid share one lattice (at least MIN_CELLS
    across every dimension)."""
    check_dim(dim)
    width = positive_float("width", width, "the column width in metres")
    height = positive_float("height", height, "the column height in metres")
    if dx is None:
        dx = width / (50 if dim == 2 else 12)
    dx = positive_float("dx", dx, "the particle spacing in metres")
    positive_float("rest_density", rest_density, "the rest density, e.g. 1000 kg/m^dim")
    if dim == 2 and depth is not None:
        raise ValueError("depth is a 3D setting: leave it out for dim=2")
    if dim == 3:
        depth = width if depth is None else positive_float("depth", depth,
                                                           "the tank depth in metres")
    tank_length = 5.0 * width if tank_length is None else positive_float(
        "tank_length", tank_length, "the inner tank length in metres")
    tank_height = 1.25 * height if tank_height is None else positive_float(
        "tank_height", tank_height, "the inner tank height in metres")
    snap = snapper(dx)
    z = [whole_cells("depth", depth, dx) * dx] if dim == 3 else []
    col = [whole_cells("width", width, dx), whole_cells("height", height, dx)]
    tank = [whole_cells("tank_length", tank_length, dx), whole_cells("tank_height", tank_height, dx)]
    for (what, size, n_col), (tank_name, tank_size, n_tank) in zip(
            [("width", width, col[0]), ("height", height, col[1])],
            [("tank_length", tank_length, tank[0]), ("tank_height", tank_height, tank[1])]):
        if n_col > n_tank:
            raise ValueError(f"the column ({what}={size:g} m) reaches outside the tank "
                             f"({tank_name}={tank_size:g} m at dx={dx:g} m): enlarge "
                             f"{tank_name} or shrink the column")
    return {"dx": dx, "width": width, "height": height, "depth": depth,
            "tank_length": tank_length, "tank_height": tank_height, "snap": snap,
            "col_hi": [whole_cells("width", width, dx) * dx, whole_cells("height", height, dx) * dx] + z,
            "tank_hi": [whole_cells("tank_length", tank_length, dx) * dx,
                        whole_cells("tank_height", tank_height, dx) * dx] + z}


# --------------------------------------------------------------------------- bodies and fluid
def _path(p) -> str:
    """An absolute path (what a case records, so a rebuild works from any directory)."""
    return str(Path(p).expanduser().resolve())


def _entry(spec, keys: dict, what: str, index: int, dim: int, arg: str | None = None) -> dict:
    """One body or fluid entry, checked and normalised (floats, absolute mesh path);
    ``arg`` names the builder argument it came in (in messages, when not ``what``)."""
    label = f"{what} #{index + 1}" + (f" (in {arg})" if arg and arg != what else "")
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
            c = finite_float(f"{label} clearance", spec["clearance"], "a distance in metres")
            if c < 0:
                raise ValueError(f"{label}: clearance={c!r} must be >= 0 (m)")
            out["clearance"] = c
    if spec.get("layers") is not None:
        out["layers"] = positive_int(f"{label} layers", spec["layers"],
                                     "boundary sample layers inside the body", MAX_LAYERS)
    return out


def _entries(specs, keys, what, dim) -> list:
    arg = {"obstacle": "obstacles"}.get(what, what)
    if specs is None:
        return []
    if isinstance(specs, dict):
        raise ValueError(f"{arg}: give a list of tables (dicts), not one table")
    if isinstance(specs, (str, bytes)) or not isinstance(specs, (list, tuple)):
        raise ValueError(f"{arg}={specs!r} must be a list of tables (dicts) of "
                         f"{', '.join(keys)}")
    return [_entry(s, keys, what, i, dim, arg) for i, s in enumerate(specs)]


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

    mesh = placed_mesh(body)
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
           wheel_mesh_scale, wheel_mesh_translate, wheel_density, wheel_inertia,
           sized_by_width: bool = False) -> dict:
    """The wheel, checked but not yet sampled: a dict with ``count`` (estimated samples),
    ``radius`` (an upper bound of the swept radius, m), ``axle`` (dim,), ``geometry`` and
    ``scenario`` (its summary and arguments) and ``build()`` → (body-frame samples (M_w, dim),
    inertia kg·m², 2D per unit depth): a paddle wheel or a mesh."""
    if wheel_inertia is not None and wheel_density is not None:
        raise ValueError("give wheel_inertia or wheel_density, not both")
    if wheel_inertia is None:
        density = positive_float("wheel_density",
                                 0.5 * rest_density if wheel_density is None else wheel_density,
                                 "the wheel's solid density, kg/m^dim")
    if wheel_mesh is not None:
        given = [n for n, v in zip(PADDLE_ARGS, (paddles, hub_radius, paddle_length,
                                                 paddle_thickness, wheel_width)) if v is not None]
        if given:
            raise ValueError(f"wheel_mesh replaces the built-in paddle wheel: leave out "
                             f"{', '.join(given)}")
        entry = _entry({"mesh": wheel_mesh, "scale": 1.0 if wheel_mesh_scale is None
                        else wheel_mesh_scale, "translate": wheel_mesh_translate},
                       BODY_KEYS, "wheel_mesh", 0, dim)
        bounds = np.asarray(placed_mesh(entry).bounds, float)
        from_mesh = axle is None
        if from_mesh:  # the centre of the mesh's bounding box (z too: the body's middle)
            axle = bounds.mean(axis=0)[:dim]
        axle = _axle(axle, dim)
        corners = np.abs(bounds[:, :2] - np.asarray(axle[:2]))
        radius = float(np.linalg.norm(corners.max(axis=0))) + 0.5 * dx

        def build():
            samples = _body_samples(entry, dim, dx, layers) - np.asarray(axle)
            inertia = wheel_inertia
            if inertia is None:
                # The solid's cells on the dx lattice: I = ρ_w Σ dx^dim (r² + dx²/6) about the
                # axle — each square cell's own polar moment is dx^dim·dx²/6 (exact for a box).
                cells = fluid_from_mesh(entry["mesh"], dx, dim=dim, clearance=0.0,
                                        scale=entry["scale"], translate=entry.get("translate"))
                r2 = np.sum((cells[:, :2] - np.asarray(axle[:2])) ** 2, axis=1) + dx * dx / 6.0
                inertia = density * dx**dim * float(r2.sum())
            return samples, inertia

        geometry = {"mesh": entry["mesh"], "scale": entry["scale"],
                    "translate": entry.get("translate")}
        scenario = {"wheel_mesh": entry["mesh"], "wheel_mesh_scale": entry["scale"],
                    "wheel_mesh_translate": entry.get("translate"), "axle": axle}
        extent = (bounds[1, :dim] - bounds[0, :dim]) / dx + 1
        return {"count": box_cells(extent), "radius": radius, "axle": axle,
                "geometry": geometry, "scenario": scenario, "build": build, "default_axle": False,
                "mesh": entry, "mesh_bounds": bounds, "axle_from_mesh": from_mesh}

    given = [n for n, v in zip(MESH_ARGS, (wheel_mesh_scale, wheel_mesh_translate)) if v is not None]
    if given:
        raise ValueError(f"{', '.join(given)} go with wheel_mesh: give the mesh or leave them out")
    lengths_default = hub_radius is None or paddle_length is None
    paddles = positive_int("paddles", 6 if paddles is None else paddles,
                           "the number of paddles (default 6)", MAX_PADDLES)
    hub_radius = positive_float("hub_radius", 0.1 * scale if hub_radius is None else hub_radius,
                                "the hub radius in metres")
    paddle_length = positive_float(
        "paddle_length", 0.4 * scale if paddle_length is None else paddle_length,
        "the paddle length from the hub surface, in metres")
    thickness_default = paddle_thickness is None
    paddle_thickness = positive_float(
        "paddle_thickness", 3 * dx if paddle_thickness is None else paddle_thickness,
        "the paddle thickness in metres (at least 2·dx)")
    if paddle_thickness < 1.5 * dx:
        raise ValueError(
            f"paddle_thickness={paddle_thickness:g} m rounds to fewer than 2 sample layers "
            f"(2·dx = {2 * dx:g} m): fluid on the two faces would interact through the paddle")
    tip = hub_radius + paddle_length
    for name, value in (("hub_radius", hub_radius), ("paddle_length", paddle_length),
                        ("paddle_thickness", paddle_thickness)):
        if not value / dx < 1e6:
            raise ValueError(f"{name}={value:g} m is {value / dx:.3g}·dx at dx={dx:g} m: far "
                             "too large a wheel for this tank; shorten it")
    paddle_thickness = snap(paddle_thickness)
    # Adjacent paddles must stand apart at their tips by at least dx (room for a row of
    # fluid particles between them): 2·R·sin(π/N) − t ≥ dx.
    if paddles > 1 and 2 * tip * math.sin(math.pi / paddles) - paddle_thickness < dx * (1 - 1e-6):
        ratio = (paddle_thickness + dx) / (2 * tip)
        most = 1 if ratio > 1 else max(1, int(math.floor(math.pi / math.asin(ratio) + 1e-9)))
        raise ValueError(
            f"paddles={paddles}: adjacent paddles would overlap (at the tip radius {tip:.4g} m "
            f"they stand {2 * tip * math.sin(math.pi / paddles):.3g} m apart, less than the "
            f"paddle thickness {paddle_thickness:.3g} m + dx={dx:g} m): at most {most} paddles "
            f"fit with hub_radius={hub_radius:g} m, paddle_length={paddle_length:g} m and "
            f"paddle_thickness={paddle_thickness:g} m at dx={dx:g} m"
            + (f"; or lower dx to ≤ {floor_digits(2 * tip * math.sin(math.pi / paddles) / 4)} m "
               "(the default thickness is 3·dx)" if thickness_default else "")
            + (f" (hub_radius and paddle_length default to 0.1 and 0.4 × width={scale:g} m)"
               if sized_by_width and lengths_default else ""))
    defaulted = axle is None
    axle = _axle(default_axle(tip) if defaulted else axle, dim)
    if dim == 3:
        if wheel_width is None:
            wheel_width = tank_hi[2] - 4 * dx
            if wheel_width < 0.5 * dx:
                raise ValueError(
                    f"the default wheel_width (depth − 4·dx = {wheel_width:.3g} m) leaves no wheel "
                    f"at dx={dx:g} m in a channel {tank_hi[2]:g} m deep: lower dx to ≤ "
                    f"{floor_digits(tank_hi[2] / 5)} m, or give wheel_width")
        wheel_width = snap(positive_float("wheel_width", wheel_width,
                                          "the wheel's extent along the axle, in metres"))
        if not wheel_width / dx < 1e6:
            raise ValueError(f"wheel_width={wheel_width:g} m is far wider than the channel")
    if wheel_inertia is None:
        wheel_inertia = paddle_wheel_inertia(dim, density, paddles, hub_radius, paddle_length,
                                             paddle_thickness, wheel_width)
    n_r, n_t = max(1, round(paddle_length / dx)), max(1, round(paddle_thickness / dx))
    radial = hub_radius + (n_r - 0.5) * paddle_length / n_r
    radius = max(math.hypot(radial, 0.5 * (n_t - 1) * dx), hub_radius) + 0.5 * dx
    # The samples themselves (cheap: a few thousand points even in 3D), so the count that
    # the run's start line and the memory estimate give is the one the case will have (a
    # disc-area estimate said 218 where the wheel has 200 samples).
    samples = paddle_wheel_samples(dim, dx, paddles, hub_radius, paddle_length,
                                   paddle_thickness, wheel_width, phase=-0.5 * math.pi)
    count = int(len(samples))

    def build():
        return samples, wheel_inertia

    geometry = {"paddles": paddles, "hub_radius": hub_radius, "paddle_length": paddle_length,
                "paddle_thickness": paddle_thickness, "tip_radius": tip, "width": wheel_width}
    scenario = {"paddles": paddles, "hub_radius": hub_radius, "paddle_length": paddle_length,
                "paddle_thickness": paddle_thickness, "axle": axle, "wheel_width": wheel_width}
    return {"count": count, "radius": radius, "axle": axle, "geometry": geometry,
            "scenario": scenario, "build": build, "default_axle": defaulted}


def _axle(axle, dim) -> list:
    try:
        c = np.asarray(axle, float).reshape(-1)
    except (TypeError, ValueError):
        c = np.full(1, np.nan)
    if c.shape != (dim,) or not np.all(np.isfinite(c)):
        raise ValueError(f"axle={axle!r} must be {dim} finite coordinates (m)")
    return [float(a) for a in c]


def _check_wheel_fits(wheel, tank_hi, dx):
    """The wheel's swept circle must lie inside the tank: checked before sampling, naming
    the paddles when the axle was placed by default (``make_case`` checks it exactly)."""
    c, hi = np.asarray(wheel["axle"][:2]), np.asarray(tank_hi[:2], float)
    axle_outside = bool(np.any(c <= 0) or np.any(c >= hi))
    if wheel.get("mesh") is not None:
        _check_mesh_wheel_placed(wheel, axle_outside, hi)
    if not wheel["default_axle"] and axle_outside:
        raise ValueError(f"axle {wheel['axle']} lies outside the tank [0, {list(tank_hi)}] m: "
                         "move it inside")
    room = float(min(np.min(c), np.min(hi - c)))
    radius = wheel["radius"]
    if radius > room + 1e-6 * dx:
        if wheel["default_axle"]:
            g = wheel["geometry"]
            raise ValueError(
                f"the paddle wheel (hub_radius={g['hub_radius']:g} m + paddle_length="
                f"{g['paddle_length']:g} m: it sweeps a circle of radius {radius:.4g} m) does "
                f"not fit the tank (tank_length={hi[0]:.4g} m, tank_height={hi[1]:.4g} m, "
                f"on the dx grid) with its default axle {[round(a, 6) for a in wheel['axle']]}: "
                "enlarge tank_length/tank_height, shorten the paddles or the hub, or give "
                "the axle")
        if wheel.get("mesh") is not None:
            about = ("its axle {} (the centre of its bounding box)" if wheel["axle_from_mesh"]
                     else "the axle {}").format(wheel["axle"])
            raise ValueError(
                f"the wheel mesh {wheel['mesh']['mesh']} sweeps a circle of radius "
                f"{radius:.4g} m about {about}, but the nearest wall face is {room:.4g} m "
                "away: move the mesh away from the walls (wheel_mesh_translate), scale it "
                "down (wheel_mesh_scale)"
                + (", or give an axle" if wheel["axle_from_mesh"] else ", or move the axle"))
        raise ValueError(
            f"the wheel sweeps a circle of radius {radius:.4g} m about the axle {wheel['axle']}, "
            f"but the nearest wall face is {room:.4g} m away: shorten the paddles (or the body), "
            "or move the axle")


def _check_mesh_wheel_placed(wheel, axle_outside: bool, hi) -> None:
    """A mesh wheel placed outside the tank is named as the mesh (where it is, how it was
    placed), not only by the axle derived from it."""
    b = np.asarray(wheel["mesh_bounds"], float)[:, :2]
    apart = bool(np.any(b[1] <= 0) or np.any(b[0] >= hi))  # no overlap with the tank
    if not (apart or (axle_outside and wheel["axle_from_mesh"])):
        return  # the axle check or the swept-circle check says what is wrong
    entry = wheel["mesh"]
    placed = "".join([f", scaled by {entry['scale']:g}" if entry.get("scale", 1.0) != 1.0
                      else "", f", translated by {entry['translate']}"
                      if entry.get("translate") is not None else ""])
    where = (f"x {b[0, 0]:.4g}…{b[1, 0]:.4g}, y {b[0, 1]:.4g}…{b[1, 1]:.4g} m")
    text = (f"the wheel mesh {entry['mesh']}{placed} spans {where}, which "
            f"{'lies' if apart else 'reaches'} outside the tank (x 0…{hi[0]:.4g}, "
            f"y 0…{hi[1]:.4g} m)")
    if wheel["axle_from_mesh"] and axle_outside:
        text += (f", and so does the axle {wheel['axle']} derived from it (the centre of its "
                 "bounding box)")
    raise ValueError(text + ": place the mesh inside the tank with wheel_mesh_translate "
                            "([wheel] mesh_translate in a scene file; 3 numbers, m) or "
                            "wheel_mesh_scale, or move it in the mesh file")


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
              wheel_motion: str = "free", gravity_speed: bool = True) -> Case:
    """A fluid set in a closed layered tank [0, tank_hi] with static bodies and an optional
    wheel (``make_case`` arguments wheel_samples, axle, …): shared by all builders."""
    if wheel is not None:
        # The wheel's tip speed |ω|·R enters the CFL speed (and so the default dt).
        swept = float(np.max(np.linalg.norm(np.asarray(wheel["wheel_samples"])[:, :2], axis=1)))
        v_ref = max(v_ref, abs(wheel["wheel_omega"]) * (swept + 0.5 * dx))
    if not v_ref > 0:
        raise ValueError(f"gravity={physical['gravity']!r} gives no flow speed to expect (the "
                         "default speed scale is √(g·height)): give v_ref (m/s), the largest "
                         "speed expected, for the CFL check and the default dt")
    config, params, _ = numerics.setup(dim, dx, v_ref, physical, wheel_motion=wheel_motion,
                                       viscosity=float(physical["viscosity"]),
                                       gravity=gravity_magnitude(physical["gravity"], dim))
    lower = [0.0] * dim
    walls = tank_walls(lower, tank_hi, dx, layers=layers)
    fluid_x, solid = _place_bodies(fluid_x, walls, list(bodies), dim, dx, layers, tank_hi)
    if bodies:
        geometry = {**geometry, "obstacle_samples": int(len(solid) - len(walls))}
        if wheel is not None:
            _check_wheel_clear_of_bodies(wheel["wheel_samples"], wheel["axle"], solid[len(walls):],
                                         dx)
    return make_case(fluid_x, solid, config, params, tank_lower=lower, tank_upper=tank_hi,
                     v_ref=v_ref, scenario=scenario, extra_geometry=geometry, **(wheel or {}),
                     **numerics.case_options())


# --------------------------------------------------------------------------- builders
def dambreak(dim: int = 2, dx: float | None = None, *, width: float = 1.0, height: float = 2.0,
             depth: float | None = None, tank_length: float | None = None,
             tank_height: float | None = None, layers: int = 3, obstacles=(),
             viscosity: float = 1e-6, rest_density: float = 1000.0, gravity=9.81,
             numerics: Numerics | None = None, force: bool = False,
             **settings) -> Case:
    """Dam break: a water column (width a, height 2a by default) at the back wall of a closed tank.

    Coordinates: the back wall's inner face is x = 0, the floor y = 0; in 3D the column spans
    the full tank depth z ∈ [0, depth]. Lengths in m, times in s.

    Args:
        dim: 2 or 3.
        dx: particle spacing, m (default width/50 in 2D, width/12 in 3D).
        width: the water column's width a, m.
        height: the column's height, m (Martin & Moyce 1952 use height = 2·width).
        depth: 3D only, tank and column depth (default = width).
        tank_length: default 5·width (the front can run 4a before the far wall); rounded to
            whole dx.
        tank_height: default 1.25·height; rounded to whole dx.
        layers: boundary sample layers per wall (default 3).
        obstacles: static bodies, each a dict: a box ``{"lower": [..], "upper": [..]}`` (m)
            or a closed mesh ``{"mesh": path, "scale": 1.0, "translate": [x, y, z]}``, and
            optionally ``"layers"`` (see ``BODY_KEYS``); fluid within dx/2 of one is removed.
        viscosity: kinematic viscosity, m²/s.
        rest_density: kg/m^dim.
        gravity: m/s², a magnitude along −y or a vector.
        numerics: a ``Numerics``; any of its fields may also be given as keyword arguments
            (``settings``), which win. Each field's meaning and default is in ``Numerics``
            (dt defaults to the largest stable one; stiffness None → chosen from dt:
            iterative SESPH pressure gain 0.5 per iteration, basic: sound speed 10× the
            Ritter front speed 2√(g·height); float64 ``dtype`` needs x64 enabled).
        force: build even when the estimated peak memory (``estimate``) exceeds the memory
            available on this machine (otherwise a ValueError says so before sampling).

    Every argument is checked first (a ValueError naming it); at least ``MIN_CELLS`` = 4
    particles must fit across the column and the tank along every axis. With ``gravity=0``
    give ``v_ref`` (the default speed scale is √(g·height)).
    """
    numerics = Numerics.collect(numerics, settings, caller="dambreak()")
    g = _column(dim, dx, width, height, depth, tank_length, tank_height, rest_density)
    dx, width, height, depth, tank_length, tank_height = (
        g["dx"], g["width"], g["height"], g["depth"], g["tank_length"], g["tank_height"])
    col_hi, tank_hi = g["col_hi"], g["tank_hi"]
    _, g_abs = physical_values(dim, viscosity, rest_density, gravity)
    layers = layer_count(layers)
    bodies = _entries(obstacles, BODY_KEYS, "obstacle", dim)
    size_guard(dim, dx, numerics, force=force, tank_hi=tank_hi, layers=layers,
                fluid=[{"lower": [0.0] * dim, "upper": col_hi}], bodies=bodies)
    v_ref = numerics.speed(2.0 * math.sqrt(g_abs * height))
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
                     numerics: Numerics | None = None, force: bool = False,
             **settings) -> Case:
    """Water at rest, ``width`` wide (and deep in 3D) and ``fill`` high, in a closed tank.

    The analytic pressure is p = ρ0·g·(fill − y). The lid sits at 1.5·fill, above the water,
    so nothing can leave the search box. Lengths in m; other arguments (obstacles, physics,
    numerics) as in ``dambreak``; the expected speed is that of a free fall over the fill
    height, √(2·g·fill).
    """
    numerics = Numerics.collect(numerics, settings, caller="hydrostatic_tank()")
    check_dim(dim)
    dx = positive_float("dx", dx, "the particle spacing in metres")
    width = positive_float("width", width, "the water's (and the tank's) width in metres")
    fill = positive_float("fill", fill, "the water height in metres")
    _, g_abs = physical_values(dim, viscosity, rest_density, gravity)
    layers = layer_count(layers)
    snap = snapper(dx)
    w, f = whole_cells("width", width, dx) * dx, whole_cells("fill", fill, dx) * dx
    col_hi = [w, f] + ([w] if dim == 3 else [])
    tank_hi = [w, snap(1.5 * fill)] + ([w] if dim == 3 else [])
    bodies = _entries(obstacles, BODY_KEYS, "obstacle", dim)
    size_guard(dim, dx, numerics, force=force, tank_hi=tank_hi, layers=layers,
                fluid=[{"lower": [0.0] * dim, "upper": col_hi}], bodies=bodies)
    v_ref = numerics.speed(math.sqrt(2.0 * g_abs * fill))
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
               force: bool = False, **settings) -> Case:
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
        Everything else (obstacles, physics, numerics, force) as in ``dambreak``. Adjacent
        paddles must stand at least dx apart at their tips (2·R·sin(π/N) − thickness ≥ dx).
    """
    numerics = Numerics.collect(numerics, settings, caller="waterwheel()")
    if dim == 2 and wheel_width is not None:
        raise ValueError("wheel_width is a 3D setting: leave it out for dim=2")
    g = _column(dim, dx, width, height, depth, tank_length, tank_height, rest_density)
    dx, width, height, depth, tank_length, tank_height = (
        g["dx"], g["width"], g["height"], g["depth"], g["tank_length"], g["tank_height"])
    col_hi, tank_hi = g["col_hi"], g["tank_hi"]
    rest_density, g_abs = physical_values(dim, viscosity, rest_density, gravity)
    layers = layer_count(layers)
    wheel_omega = finite_float("wheel_omega", wheel_omega, "the wheel's initial (or held) ω, rad/s")
    wheel_angle = finite_float("wheel_angle", wheel_angle, "the wheel's initial angle, rad")
    bodies = _entries(obstacles, BODY_KEYS, "obstacle", dim)

    def default_axle(tip):
        return [2.0 * width, tip + 0.1 * width] + ([0.5 * tank_hi[2]] if dim == 3 else [])

    wheel = _wheel(
        dim, dx, g["snap"], tank_hi, scale=width, default_axle=default_axle, layers=layers,
        rest_density=rest_density, paddles=paddles, hub_radius=hub_radius,
        paddle_length=paddle_length, paddle_thickness=paddle_thickness, axle=axle,
        wheel_width=wheel_width, wheel_mesh=wheel_mesh, wheel_mesh_scale=wheel_mesh_scale,
        wheel_mesh_translate=wheel_mesh_translate, wheel_density=wheel_density,
        wheel_inertia=wheel_inertia, sized_by_width=True)
    _check_wheel_fits(wheel, tank_hi, dx)
    size_guard(dim, dx, numerics, force=force, tank_hi=tank_hi, layers=layers,
                fluid=[{"lower": [0.0] * dim, "upper": col_hi}], bodies=bodies, wheel=wheel)
    samples, inertia = wheel["build"]()
    v_ref = numerics.speed(2.0 * math.sqrt(g_abs * height))
    scenario = {"name": "waterwheel", "dim": dim, "dx": dx, "width": width, "height": height,
                "depth": depth, "tank_length": tank_length, "tank_height": tank_height,
                "layers": layers, **wheel["scenario"], "wheel_omega": wheel_omega,
                "wheel_angle": wheel_angle, **({"obstacles": bodies} if bodies else {})}
    return _assemble(
        dim, dx, fluid_block([0.0] * dim, col_hi, dx), tank_hi, v_ref, layers, numerics,
        dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity,
             wheel_inertia=inertia, wheel_friction=wheel_friction, wheel_load=wheel_load),
        scenario, {"column_width": col_hi[0], "column_height": col_hi[1], "layers": layers,
                   "wheel": wheel["geometry"]}, bodies,
        wheel=dict(wheel_samples=samples, axle=wheel["axle"], wheel_angle=wheel_angle,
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
           force: bool = False, **settings) -> Case:
    """Your own scene: fluid boxes and meshes, static bodies and an optional wheel in a
    closed tank [0, tank_length] × [0, tank_height] (× [0, depth] in 3D), lengths in m.

    Args:
        dx: particle spacing, m (required); the tank is rounded to whole dx.
        tank_length: the tank's inner length, m (required).
        tank_height: the tank's inner height, m (required).
        depth: the tank's inner depth, m (3D only, required there).
        layers: boundary sample layers per wall and body (default 3).
        fluid: at least one entry, each a dict: a box ``{"lower": [..], "upper": [..]}``
            filled on the dx lattice, or a closed mesh ``{"mesh": path, "scale", "translate",
            "clearance"}`` filled by ``importers.fluid_from_mesh`` (see ``FLUID_KEYS``).
        obstacles: static bodies as in ``dambreak``.
        axle: give it (or ``wheel_mesh``) to add a wheel: the built-in paddle wheel about
            ``axle`` (its arguments as in ``waterwheel``; hub_radius default 0.1 m,
            paddle_length 0.4 m). Wheel physics (wheel_density, wheel_inertia,
            wheel_friction, wheel_load, wheel_motion, wheel_omega, wheel_angle) as in
            ``waterwheel``.
        wheel_mesh: a closed mesh for the wheel instead of the paddle wheel.
        viscosity: as in ``dambreak``.
        rest_density: as in ``dambreak``.
        gravity: as in ``dambreak``.
        numerics: as in ``dambreak``; the expected flow speed (``v_ref``) defaults to the
            dam-break front speed 2√(g·h) of the highest fluid particle, h its height above
            the floor.
        force: as in ``dambreak``.
    """
    numerics = Numerics.collect(numerics, settings, caller="custom()")
    check_dim(dim)
    if dx is None:
        raise ValueError("a custom scene needs dx, the particle spacing in metres")
    dx = positive_float("dx", dx, "the particle spacing in metres")
    if tank_length is None or tank_height is None:
        raise ValueError("a custom scene needs tank_length and tank_height (m): the tank's "
                         "inner size")
    if (dim == 3) != (depth is not None):
        raise ValueError("depth (m) is the tank's extent along z: give it for dim=3, and only "
                         "then")
    rest_density, g_abs = physical_values(dim, viscosity, rest_density, gravity)
    layers = layer_count(layers)
    wheel_omega = finite_float("wheel_omega", wheel_omega, "the wheel's initial (or held) ω, rad/s")
    wheel_angle = finite_float("wheel_angle", wheel_angle, "the wheel's initial angle, rad")
    snap = snapper(dx)
    sizes = [("tank_length", tank_length), ("tank_height", tank_height)] + (
        [("depth", depth)] if dim == 3 else [])
    tank_hi = [whole_cells(n, positive_float(n, v, "the tank's inner size in metres"), dx) * dx
               for n, v in sizes]
    entries = _entries(fluid, FLUID_KEYS, "fluid", dim)
    if not entries:
        raise ValueError("a custom scene needs fluid: at least one box (lower, upper) or mesh")
    bodies = _entries(obstacles, BODY_KEYS, "obstacle", dim)
    scenario = {"name": "custom", "dim": dim, "dx": dx, "tank_length": tank_length,
                "tank_height": tank_height, "depth": depth, "layers": layers, "fluid": entries,
                **({"obstacles": bodies} if bodies else {})}
    geometry = {"layers": layers}
    physical = dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity,
                    wheel_friction=wheel_friction, wheel_load=wheel_load)
    spec = None
    if axle is not None or wheel_mesh is not None:
        def default_axle(tip):
            raise ValueError("the paddle wheel of a custom scene needs its axle: axle = [x, y] "
                             "(3D: [x, y, z]), m")

        spec = _wheel(
            dim, dx, snap, tank_hi, scale=1.0, default_axle=default_axle, layers=layers,
            rest_density=rest_density, paddles=paddles, hub_radius=hub_radius,
            paddle_length=paddle_length, paddle_thickness=paddle_thickness, axle=axle,
            wheel_width=wheel_width, wheel_mesh=wheel_mesh, wheel_mesh_scale=wheel_mesh_scale,
            wheel_mesh_translate=wheel_mesh_translate, wheel_density=wheel_density,
            wheel_inertia=wheel_inertia)
        _check_wheel_fits(spec, tank_hi, dx)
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
    size_guard(dim, dx, numerics, force=force, tank_hi=tank_hi, layers=layers, fluid=entries,
                bodies=bodies, wheel=spec)
    fluid_x = _fluid(entries, dim, dx)
    h = float(np.max(fluid_x[:, 1])) + 0.5 * dx
    v_ref = numerics.speed(2.0 * math.sqrt(g_abs * max(h, 0.0)))
    wheel = None
    if spec is not None:
        samples, physical["wheel_inertia"] = spec["build"]()
        scenario.update(spec["scenario"], wheel_omega=wheel_omega, wheel_angle=wheel_angle)
        geometry["wheel"] = spec["geometry"]
        wheel = dict(wheel_samples=samples, axle=spec["axle"], wheel_angle=wheel_angle,
                     wheel_omega=wheel_omega)
    return _assemble(dim, dx, fluid_x, tank_hi, v_ref, layers, numerics, physical, scenario,
                     geometry, bodies, wheel=wheel, wheel_motion=wheel_motion)
