"""Static bodies and fluid entries of a scene: the keys of one entry (``BODY_KEYS``,
``FLUID_KEYS``), their checks, and their sampling (boundary layers inside a body, fluid
filling a box or mesh, the fluid carved away from the bodies). Shared by the builders
and the mesh wheel (``wheels``). Lengths in m.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.config import finite_float, positive_float, positive_int
from .checks import MAX_LAYERS
from .geometry import fluid_block, remove_overlap
from .importers import boundary_from_mesh, fluid_from_mesh
from .sizing import placed_mesh

__all__ = ["BODY_KEYS", "FLUID_KEYS"]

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
    return fluid_x[_outside(fluid_x, body, dim, dx)]


def _outside(fluid_x, body, dim, dx) -> np.ndarray:
    """(N,) bool: which of the points ``fluid_x`` (N, dim) lie at least dx/2 outside
    ``body``'s surface (``_clear_of``'s choice, as a mask)."""
    fluid_x = np.asarray(fluid_x, float)
    margin = 0.5 * dx - 1e-10  # make_case accepts a gap of dx/2 − 1e-9
    if "mesh" not in body:
        lo, hi = np.asarray(body["lower"]), np.asarray(body["upper"])
        outside = np.linalg.norm(np.maximum(np.maximum(lo - fluid_x, fluid_x - hi), 0.0), axis=1)
        return outside >= margin
    import trimesh

    mesh = placed_mesh(body)
    lo, hi = mesh.bounds[0][:dim] - dx, mesh.bounds[1][:dim] + dx
    near = np.all((fluid_x >= lo) & (fluid_x <= hi), axis=1)  # exact distances only near it
    pts = fluid_x[near] if dim == 3 else np.column_stack([fluid_x[near], np.zeros(near.sum())])
    depth = np.concatenate([trimesh.proximity.signed_distance(mesh, pts[k:k + 50_000])
                            for k in range(0, len(pts), 50_000)] or [np.zeros(0)])
    keep = ~near
    keep[np.flatnonzero(near)[-depth >= margin]] = True  # signed distance is > 0 inside
    return keep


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
