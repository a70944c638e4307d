"""Particles in: point sets from files (H5MD, PLY, extended XYZ, NumPy) and from meshes.

* ``read_points`` reads positions (N, D) from an H5MD frame, PLY vertices, an (extended)
  XYZ frame or a NumPy ``.npy``/``.npz`` array.
* ``boundary_from_mesh`` samples a closed surface (OBJ/PLY/STL …) into layers of boundary
  samples inside it: a user's own wheel or obstacle (pass the result to ``make_case`` as
  ``boundary_x`` or, about an axle, as ``wheel_samples``).
* ``fluid_from_mesh`` fills a closed volume with fluid particles at spacing dx.

Meshes are read by trimesh (optional extra ``jaxsph[mesh]``; its exact signed distance
needs rtree). In 2D a mesh stands for its cross-section z = 0, with depths measured in 3D
(exact for prismatic bodies extruded along z).
"""
from __future__ import annotations

import re
from pathlib import Path

import h5py
import numpy as np

from ..filesafety import open_h5
from ..core.settings import positive_float

POINT_FORMATS = (".h5", ".hdf5", ".h5md", ".ply", ".xyz", ".extxyz", ".npy", ".npz")


def _check_file(path) -> Path:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist")
    if not path.is_file():
        raise ValueError(f"{path} is not a file")
    return path


def _to_dim(x, dim, path):
    """(N, 2|3) positions → (N, dim); 3D data for a 2D run must lie in one z plane."""
    x = np.asarray(x, float)
    if x.ndim != 2 or x.shape[1] not in (2, 3) or x.shape[0] == 0:
        raise ValueError(f"{path}: expected positions of shape (N>0, 2 or 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{path}: {int((~np.isfinite(x)).any(1).sum())} positions are NaN or inf")
    if dim is None or x.shape[1] == dim:
        return x
    if dim == 3:
        return np.concatenate([x, np.zeros((len(x), 1))], axis=1)  # the plane z = 0
    if dim == 2:
        z = x[:, 2]
        if np.ptp(z) > 1e-9 * max(1.0, np.abs(x).max()):
            raise ValueError(f"{path}: z spans {z.min():g} … {z.max():g} m; a 2D case needs "
                             "points in one plane z = const")
        return x[:, :2]
    raise ValueError(f"dim={dim!r}: use 2 or 3")


def read_points(path, dim: int | None = None, *, frame: int = -1, particles: str = "fluid",
                species: str | None = None) -> np.ndarray:
    """Particle positions from a file, m: (N, D).

    Args:
        path: ``.h5``/``.hdf5``/``.h5md`` (H5MD: ``/particles/<particles>/position``, frame
            ``frame`` of a time series), ``.ply`` (vertex x, y[, z]), ``.xyz``/``.extxyz``
            (extended XYZ, frame ``frame``; ``Properties=`` names the columns), ``.npy``
            (an (N, D) array) or ``.npz`` (array 'position', or its only array).
        dim: 2 or 3 to get that many columns (3D points for 2D must share one z), or None
            for the file's own.
        frame: which frame of a trajectory (negative: from the end).
        particles: H5MD particle group: 'fluid', 'boundary' or 'wheel'.
        species: extended XYZ: keep only rows of this species (e.g. 'fluid' in a
            ``jaxsph export`` file holding fluid, boundary and wheel).
    """
    path = _check_file(path)
    suffix = path.suffix.lower()
    readers = {".h5": _read_h5md, ".hdf5": _read_h5md, ".h5md": _read_h5md, ".ply": _read_ply,
               ".xyz": _read_xyz, ".extxyz": _read_xyz, ".npy": _read_numpy, ".npz": _read_numpy}
    if suffix not in readers:
        raise ValueError(f"{path}: cannot read {suffix or 'files without a suffix'} as points; "
                         f"use one of {list(POINT_FORMATS)}, or load the array yourself")
    try:
        x = readers[suffix](path, frame=frame, particles=particles, species=species)
    except (OSError, UnicodeDecodeError, EOFError) as e:
        raise ValueError(f"{path} is not a readable {suffix} file: {e}") from e
    return _to_dim(x, dim, path)


def _frame_index(frame, n, path):
    if not -n <= frame < n:
        raise IndexError(f"frame {frame} out of range: {path} holds {n} frames")
    return frame % n


def _read_h5md(path, frame, particles, species):
    # never hangs on a truncated file (a plain SWMR open retries for hours)
    with open_h5(path) as f:
        group = f.get(f"particles/{particles}")
        if group is None or "position" not in group:
            have = sorted(f["particles"]) if "particles" in f else []
            raise ValueError(f"{path}: no /particles/{particles}/position (particle groups: {have})")
        pos = group["position"]
        if isinstance(pos, h5py.Dataset):  # static (H5MD allows a plain dataset)
            return pos[()]
        # A run killed mid-frame leaves the value one ahead of its step: count the steps.
        n = min(pos["value"].shape[0], pos["step"].shape[0]) if "step" in pos else pos["value"].shape[0]
        return pos["value"][_frame_index(frame, n, path)]


def _read_ply(path, frame, particles, species):
    try:
        from plyfile import PlyData
    except ImportError as e:
        raise ImportError("reading PLY needs plyfile: pip install 'jaxsph[export]'") from e

    try:
        ply = PlyData.read(str(path))
    except Exception as e:  # plyfile raises its own PlyParseError and others
        raise ValueError(f"{path} is not a readable PLY file: {e}") from e
    if "vertex" not in ply:
        raise ValueError(f"{path}: no 'vertex' element")
    v = ply["vertex"]
    names = v.data.dtype.names
    cols = [c for c in ("x", "y", "z") if c in names]
    if cols[:2] != ["x", "y"]:
        raise ValueError(f"{path}: vertices need x and y properties, have {list(names)}")
    return np.stack([np.asarray(v[c], float) for c in cols], axis=1)


_PROPERTIES = re.compile(r"Properties=(\S+)", re.IGNORECASE)


def _read_xyz(path, frame, particles, species):
    """(Extended) XYZ: per frame a count line, a comment line (``Properties=name:T:n:…``),
    then one row per particle. Plain XYZ rows are ``symbol x y z``."""
    lines = path.read_text().splitlines()
    frames, i = [], 0
    while i < len(lines):
        if not lines[i].strip():
            i += 1
            continue
        try:
            n = int(lines[i].split()[0])
        except ValueError:
            raise ValueError(f"{path}:{i + 1}: expected a particle count, got {lines[i][:40]!r}")
        if i + 2 + n > len(lines):
            raise ValueError(f"{path}:{i + 1}: the frame announces {n} particles but the file ends")
        frames.append((lines[i + 1], lines[i + 2:i + 2 + n], i + 3))
        i += 2 + n
    if not frames:
        raise ValueError(f"{path} holds no XYZ frame")
    comment, rows, first = frames[_frame_index(frame, len(frames), path)]
    columns = [("species", "S", 1), ("pos", "R", 3)]
    m = _PROPERTIES.search(comment)
    if m:
        parts = m.group(1).split(":")
        columns = [(parts[k], parts[k + 1], int(parts[k + 2])) for k in range(0, len(parts) - 2, 3)]
    offset, where = 0, {}
    for name, kind, width in columns:
        where[name.lower()] = slice(offset, offset + width)
        offset += width
    if "pos" not in where:
        raise ValueError(f"{path}: Properties= has no 'pos' column: {m.group(1) if m else ''}")
    table = [r.split() for r in rows]
    if any(len(r) < offset for r in table):
        k = next(j for j, r in enumerate(table) if len(r) < offset)
        raise ValueError(f"{path}:{first + k}: {len(table[k])} columns, Properties= needs {offset}")
    x = np.array([r[where["pos"]] for r in table], float)
    if species is not None:
        key = "species" if "species" in where else None
        if key is None:
            raise ValueError(f"{path}: no species column to select {species!r} by")
        names = np.array([r[where[key]][0] for r in table])
        if not (names == species).any():
            raise ValueError(f"{path}: no particles of species {species!r} "
                             f"(have {sorted(set(names.tolist()))})")
        x = x[names == species]
    return x


def _read_numpy(path, frame, particles, species):
    try:
        data = np.load(path, allow_pickle=False)
    except ValueError as e:
        raise ValueError(f"{path} is not a readable NumPy file: {e}") from e
    if isinstance(data, np.ndarray):
        return data
    with data:
        keys = list(data.keys())
        if "position" in keys:
            return data["position"]
        if len(keys) == 1:
            return data[keys[0]]
        raise ValueError(f"{path}: several arrays {keys}; name the positions 'position'")


# --------------------------------------------------------------------------- meshes
def load_mesh(path):
    """A closed triangle mesh from OBJ/PLY/STL/OFF/GLB … (trimesh), checked for use as a
    solid: it must enclose a volume."""
    try:
        import trimesh
    except ImportError as e:
        raise ImportError("meshes need trimesh and rtree: pip install 'jaxsph[mesh]'") from e
    path = _check_file(path)
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as e:  # trimesh raises many kinds for unreadable files
        raise ValueError(f"{path} is not a readable mesh: {e}") from e
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{path}: no triangles found (a point cloud? use read_points)")
    if not mesh.is_watertight:
        raise ValueError(f"{path}: the mesh is not closed (watertight), so it has no inside; "
                         "repair it (e.g. trimesh.repair.fill_holes, Blender's 3D-print "
                         "toolbox) before sampling it")
    if mesh.volume < 0:
        mesh.invert()  # inside-out winding: trimesh's signed distance needs outward normals
    return mesh


def _mesh(mesh_or_path, scale, translate):
    mesh = load_mesh(mesh_or_path) if isinstance(mesh_or_path, (str, Path)) else mesh_or_path.copy()
    if scale != 1.0:
        mesh.apply_scale(float(scale))
    if translate is not None:
        mesh.apply_translation(np.asarray(translate, float).reshape(3))
    return mesh


def _lattice_depths(mesh, dx, dim):
    """Lattice points (P, dim) at spacing dx in the mesh's bounds (2D: the plane z = 0)
    and their depth below the surface (P,), m (> 0 inside)."""
    import trimesh

    lo, hi = mesh.bounds
    axes = [np.arange(lo[k] + 0.5 * dx, hi[k], dx) for k in range(dim)]
    if any(len(a) == 0 for a in axes):
        raise ValueError(f"the mesh ({np.round(hi - lo, 6).tolist()} m) is smaller than dx={dx:g} m")
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    pts = grid if dim == 3 else np.concatenate([grid, np.zeros((len(grid), 1))], 1)
    if dim == 2 and not lo[2] < 0.0 < hi[2]:
        raise ValueError(f"2D: the mesh spans z = {lo[2]:g} … {hi[2]:g} m, it does not cut the "
                         "plane z = 0 (translate it)")
    depth = np.empty(len(pts))
    for k in range(0, len(pts), 50_000):  # bounded memory for rtree queries
        depth[k:k + 50_000] = trimesh.proximity.signed_distance(mesh, pts[k:k + 50_000])
    return grid, depth


def boundary_from_mesh(mesh_or_path, dx: float, *, layers: int = 3, dim: int = 3,
                       scale: float = 1.0, translate=None) -> np.ndarray:
    """Layered boundary samples inside a closed surface: (M, dim), m.

    Lattice points at spacing dx (cell centres of the mesh's bounding box) whose depth
    below the surface is at most ``layers``·dx: enough layers that a fluid particle next
    to the surface has a full kernel support of samples (3 layers for H = 2dx). Give the
    samples Akinci volumes (``make_case`` does), which even out the lattice's varying
    distance to a slanted surface.

    Args:
        mesh_or_path: a mesh file (OBJ, PLY, STL, …) or a ``trimesh.Trimesh``.
        dx: sample spacing, m (the fluid's particle spacing).
        layers: number of sample layers (≥ 1).
        dim: 3, or 2 for the cross-section z = 0.
        scale: applied to the mesh first (e.g. mm → m: scale=1e-3).
        translate: (3,) added to the mesh after scaling, m.
    """
    if int(layers) != layers or layers < 1:
        raise ValueError(f"layers={layers!r} must be a whole number >= 1")
    dx = positive_float("dx", dx, "the particle spacing in metres")
    mesh = _mesh(mesh_or_path, scale, translate)
    grid, depth = _lattice_depths(mesh, dx, dim)
    keep = (depth > 0) & (depth <= layers * dx + 1e-12)
    if not keep.any():
        raise ValueError(f"no samples inside the mesh at dx={dx:g} m: the body is thinner than dx")
    return grid[keep]


def fluid_from_mesh(mesh_or_path, dx: float, *, dim: int = 3, clearance: float | None = None,
                    scale: float = 1.0, translate=None) -> np.ndarray:
    """Fluid particles filling a closed volume on a lattice of spacing dx: (N, dim), m.

    Points closer than ``clearance`` (default dx/2) to the surface are dropped, so the fluid
    fills the volume as a lattice block fills a box: each particle stands for a dx^D cell.
    The volume is not a wall: put boundary samples around it (the tank) yourself.
    """
    dx = positive_float("dx", dx, "the particle spacing in metres")
    clearance = 0.5 * dx if clearance is None else float(clearance)
    mesh = _mesh(mesh_or_path, scale, translate)
    grid, depth = _lattice_depths(mesh, dx, dim)
    keep = depth >= clearance - 1e-12
    if not keep.any():
        raise ValueError(f"no fluid particle fits in the mesh at dx={dx:g} m")
    return grid[keep]
