"""Free-surface reconstruction of trajectory frames: triangle meshes (3D), contours (2D).

3D frames are meshed with splashsurf (``pysplashsurf``, the optional extra
``pip install 'jaxsph[surface]'``): marching cubes on an SPH colour field, Löschner et al.
(2023), "Weighted Laplacian smoothing for surface reconstruction of particle-based fluids".
2D frames are contoured with marching squares (``contourpy``, which matplotlib already
needs) on the colour field of :func:`contour_2d`.

=======  ==============================================  ====================================
format   3D (triangles)                                  2D (closed polylines, z = 0)
=======  ==============================================  ====================================
obj      ``v`` + ``f`` lines (text)                      ``v`` + ``l`` lines
ply      binary; ``face`` ``vertex_indices`` int32       ``vertex`` + ``edge`` (vertex1/2 int32)
vtk      legacy 4.2 binary (meshio), triangle cells      legacy 4.2 binary, line cells
=======  ==============================================  ====================================

Files are named ``surface_{step:08d}.{fmt}``. Lengths are in metres, as in the trajectory.
"""
from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ..io.exporters import parse_frames
from ..core.settings import positive_float
from ..core.kernels import get_kernel
from ..io.h5md import read_trajectory

FORMATS = ("obj", "ply", "vtk")
_EXTRA = "pip install 'jaxsph[surface]'"
#: The options of both dimensions (``jaxsph surface`` flags), in the 3D (splashsurf) sense;
#: in 2D ``reconstruct_surfaces`` gives each the same meaning for :func:`contour_2d`.
COMMON_OPTIONS = {
    "particle_radius": ("--particle-radius", "metres (default dx/2)"),
    "smoothing_length": ("--smoothing-length", "in multiples of the particle radius"),
    "cube_size": ("--cube-size", "in multiples of the particle radius"),
    "iso_surface_threshold": ("--iso", "a colour-field level, e.g. 0.6 (3D) or 0.5 (2D)"),
}
_CONTOUR_OPTIONS = ("support", "level", "spacing", "kernel")
#: Limits that keep a reconstruction from asking for more memory or time than any sensible
#: surface needs: kernel support per grid cell, 2D grid nodes, 3D cells along an axis.
MAX_SUPPORT_CELLS = 64
MAX_GRID_NODES_2D = 20_000_000
MAX_CELLS_3D = 10_000


def _need(module: str, what: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ImportError(f"{what} needs the {module!r} package: {_EXTRA}") from e


def _points(points, dim: int) -> np.ndarray:
    # C order matters: pysplashsurf 0.14 reads a transposed (Fortran-ordered) view's memory as
    # if it were row-major and silently meshes scrambled particles.
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != dim:
        raise ValueError(f"points must have shape (N, {dim}), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("points contain NaN or inf: reconstruct a frame that finished cleanly")
    return p


# --- 3D: splashsurf ----------------------------------------------------------------------


def surface_mesh(points, dx, *, particle_radius=None, smoothing_length=2.0, cube_size=0.5,
                 iso_surface_threshold=0.6, rest_density=1000.0, smoothing_iters=0,
                 check_closed=True, **kwargs):
    """Triangle mesh of the free surface of 3D fluid particles (splashsurf marching cubes).

    Args:
        points: (N, 3) particle centres, m.
        dx: particle spacing of the simulation, m.
        particle_radius: m (default dx/2: spheres of diameter dx touch on the dx lattice).
        smoothing_length: splashsurf's kernel smoothing length in multiples of the particle
            radius; its compact support is twice that. The default 2.0 gives a support of
            2·(2·dx/2) = 2·dx, the cubic-spline support jaxsph simulates with.
        cube_size: marching-cubes voxel edge in multiples of the particle radius (default
            0.5, i.e. dx/4: four voxels per particle spacing, fine enough that the mesh
            volume of a resting block is within about 1 %; 1.0 is ~8× faster and coarser).
        iso_surface_threshold: iso value of splashsurf's colour field Σ_j (m_j/ρ_j) W_ij,
            which is ≈ 1 inside the fluid. Default 0.6 (splashsurf's own): because ρ_j is
            each particle's own, surface-deficient SPH density, the colour field spreads
            wider than a rest-volume one and 0.6 — not 0.5 — lands on the fluid edge (a
            resting block: −1 % volume at 0.6, +4 % at 0.5).
        rest_density: kg/m³. It only scales particle masses, which cancel in the colour
            field above; passed on so splashsurf's per-particle densities are physical.
        smoothing_iters: iterations of splashsurf's weighted Laplacian mesh smoothing
            (default 0: the raw marching-cubes surface; 10–25 remove the particle bumps).
        check_closed: warn (RuntimeWarning) if the mesh has boundary edges. A fluid body is
            closed, so any hole is a reconstruction fault. Skipped when ``mesh_aabb_min`` /
            ``mesh_aabb_max`` clip the mesh, which opens it on purpose.
        **kwargs: passed on to ``pysplashsurf.reconstruction_pipeline`` (e.g. ``aabb_min``,
            ``mesh_cleanup``, ``decimate_barnacles``, ``multi_threading``).

    Returns:
        (vertices, triangles): (V, 3) float64 positions, m, and (F, 3) int32 vertex indices,
        counter-clockwise seen from outside (outward normals). Empty arrays for N = 0.

    Raises:
        ImportError: pysplashsurf is missing (``pip install 'jaxsph[surface]'``).
        ValueError: bad shapes or parameters.
    """
    p = _points(points, 3)
    dx = positive_float("dx", dx, "the particle spacing in metres")
    radius = (dx / 2.0 if particle_radius is None
              else positive_float("particle_radius", particle_radius, "metres"))
    smoothing_length = positive_float("smoothing_length", smoothing_length,
                                      "in multiples of the particle radius")
    cube_size = positive_float("cube_size", cube_size, "in multiples of the particle radius")
    iso = positive_float("iso_surface_threshold", iso_surface_threshold,
                         "a colour-field level, e.g. 0.6")
    rest_density = positive_float("rest_density", rest_density, "kg/m^dim")
    if int(smoothing_iters) != smoothing_iters or smoothing_iters < 0:
        raise ValueError(f"smoothing_iters={smoothing_iters!r} must be a whole number ≥ 0")
    if kwargs.get("generate_quads"):
        raise ValueError("generate_quads is not supported: surface_mesh returns triangles")
    ps = _need("pysplashsurf", "3D surface reconstruction")
    if len(p) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int32)
    cell = cube_size * radius
    support = 2.0 * smoothing_length * radius
    _check_grid(support / cell, float(np.max(np.ptp(p, axis=0)) + 2 * support) / cell,
                MAX_CELLS_3D, "cells along an axis", 3)
    if smoothing_iters:
        kwargs.setdefault("mesh_smoothing_iters", int(smoothing_iters))
    mesh, reconstruction = ps.reconstruction_pipeline(
        p, particle_radius=radius, rest_density=rest_density,
        smoothing_length=smoothing_length, cube_size=cube_size,
        iso_surface_threshold=iso, **kwargs)
    tri_mesh = mesh.mesh
    vertices = np.ascontiguousarray(tri_mesh.vertices, dtype=np.float64)
    triangles = np.asarray(tri_mesh.triangles)
    if triangles.size and triangles.max() > np.iinfo(np.int32).max:
        raise ValueError(f"mesh has {len(vertices)} vertices, more than int32 indices hold: "
                         "raise cube_size")
    triangles = np.ascontiguousarray(triangles, dtype=np.int32).reshape(-1, 3)
    clipped = kwargs.get("mesh_aabb_min") is not None or kwargs.get("mesh_aabb_max") is not None
    if check_closed and not clipped and len(triangles):
        problem = ps.check_mesh_consistency(mesh, reconstruction.grid, check_closed=True,
                                            check_manifold=False)
        if problem:
            warnings.warn(f"surface mesh is not closed: {problem}", RuntimeWarning,
                          stacklevel=2)
    return vertices, triangles


# --- 2D: colour field + marching squares --------------------------------------------------


def _check_grid(support_cells, grid, limit, what, dim):
    """ValueError if the kernel support spans more than ``MAX_SUPPORT_CELLS`` grid cells or
    the grid is larger than ``limit`` (``what``): too fine a grid or too wide a kernel."""
    options = ("--cube-size/--smoothing-length (3D: cube_size, smoothing_length)" if dim == 3
               else "--cube-size/--smoothing-length (2D: spacing, support)")
    if support_cells > MAX_SUPPORT_CELLS:
        raise ValueError(f"the kernel support spans {support_cells:.3g} grid cells (at most "
                         f"{MAX_SUPPORT_CELLS}): lower the smoothing length or raise the cell "
                         f"size, {options}")
    if grid > limit:
        raise ValueError(f"the surface grid would have {grid:.3g} {what} (at most {limit:.3g}):"
                         f" raise the cell size, {options}")


def _colour_field(points, dx, support, spacing, kernel):
    """c(x) = Σ_j dx² W(x − x_j, H) on a grid: (xs (nx,), ys (ny,), c (ny, nx))."""
    # The grid reaches H + 2 spacings past the particles, so c = 0 on its border and every
    # contour closes inside it.
    lo = points.min(axis=0) - support - 2.0 * spacing
    hi = points.max(axis=0) + support + 2.0 * spacing
    cells = (hi - lo) / spacing + 1
    _check_grid(support / spacing, float(np.prod(cells)), MAX_GRID_NODES_2D, "nodes", 2)
    nx, ny = (np.ceil((hi - lo) / spacing).astype(np.int64) + 1).tolist()
    field = np.zeros(nx * ny)
    reach = int(math.ceil(support / spacing))
    offsets = np.arange(-reach, reach + 2)
    ox, oy = (o.ravel() for o in np.meshgrid(offsets, offsets, indexing="ij"))
    chunk = max(1, 2**22 // len(ox))  # bounded memory per chunk whatever the support
    # Tabulate W(r) once: the jnp kernel on per-chunk arrays of varying size would compile
    # for every shape. Linear interpolation on 4097 samples is exact to ~1e-7 relative.
    r_table = np.linspace(0.0, support, 4097)
    w_table = np.asarray(kernel.value(r_table, support, 2), dtype=np.float64)
    # Splat each particle onto the nodes within its support, in chunks (bounded memory).
    for start in range(0, len(points), chunk):
        p = points[start:start + chunk]
        base = np.floor((p - lo) / spacing).astype(np.int64)
        ix, iy = base[:, :1] + ox, base[:, 1:] + oy
        r = np.hypot(lo[0] + spacing * ix - p[:, :1], lo[1] + spacing * iy - p[:, 1:])
        near = r < support
        w = np.interp(r[near], r_table, w_table)
        field += np.bincount((iy * nx + ix)[near], weights=w, minlength=field.size)
    xs = lo[0] + spacing * np.arange(nx)
    ys = lo[1] + spacing * np.arange(ny)
    return xs, ys, dx * dx * field.reshape(ny, nx)


def _bilinear(values, x0, y0, spacing, pts):
    """Bilinear interpolation of grid ``values`` (ny, nx) at points (K, 2)."""
    ny, nx = values.shape
    u = np.clip((pts[:, 0] - x0) / spacing, 0, nx - 1.000001)
    v = np.clip((pts[:, 1] - y0) / spacing, 0, ny - 1.000001)
    i, j = u.astype(np.int64), v.astype(np.int64)
    a, b = u - i, v - j
    return ((1 - a) * (1 - b) * values[j, i] + a * (1 - b) * values[j, i + 1]
            + (1 - a) * b * values[j + 1, i] + a * b * values[j + 1, i + 1])


def contour_2d(points, dx, *, support=None, level=0.5, spacing=None, kernel="cubic"):
    """Closed free-surface contours of 2D fluid particles (marching squares).

    The colour field is the fluid-only SPH density over the rest density,

        c(x) = Σ_j (m_j/ρ0) W(x − x_j, H) = Σ_j dx² W(x − x_j, H),

    ≈ 1 inside the fluid and 0 outside; walls do not contribute. Why ``level`` 0.5: across a
    flat free surface, c is the kernel integrated over the filled half-space, which is ½
    exactly on the plane dx/2 beyond the outermost particle centres — the fluid edge that
    the particles' dx × dx cells fill up to (and the wall face for fluid resting on a wall).
    A resting block's contour therefore follows its physical outline, with its corners
    rounded (c = ¼ at a convex corner) by about H/4. An isolated particle peaks at
    dx²·W(0) ≈ 0.45 (cubic spline, H = 2dx), below 0.5: single droplets are not drawn.

    Args:
        points: (N, 2) particle centres, m.
        dx: particle spacing, m (particle volume dx²).
        support: kernel support radius H, m (default the kernel's default, 2·dx for the
            cubic spline, 3·dx for Wendland C2 — what jaxsph simulates with).
        level: contour level of c (default 0.5, see above).
        spacing: grid spacing, m (default dx/2).
        kernel: 'cubic', 'wendland' or a jaxsph Kernel.

    Returns:
        A list of (K, 2) float64 polylines, m, each closed (its first point repeated at the
        end) and oriented with the fluid on its left: outer outlines counter-clockwise
        (positive shoelace area), holes (bubbles) clockwise. Empty for N = 0.
    """
    p = _points(points, 2)
    dx = positive_float("dx", dx, "the particle spacing in metres")
    kernel = get_kernel(kernel)
    support = (kernel.support_factor * dx if support is None
               else positive_float("support", support, "the kernel support in metres"))
    spacing = (dx / 2.0 if spacing is None
               else positive_float("spacing", spacing, "the grid spacing in metres"))
    level = positive_float("level", level, "a colour-field level, e.g. 0.5")
    if len(p) == 0:
        return []
    contourpy = _need("contourpy", "2D contours")
    xs, ys, c = _colour_field(p, dx, support, spacing, kernel)
    lines = contourpy.contour_generator(xs, ys, c, name="serial",
                                        line_type="Separate").lines(level)
    gy, gx = np.gradient(c, spacing)
    out = []
    for line in lines:
        line = np.asarray(line, dtype=np.float64)
        if len(line) < 3:
            continue
        if not np.array_equal(line[0], line[-1]):
            line = np.vstack([line, line[:1]])
        # Orient by the field, not by contourpy's traversal order (undocumented): c must
        # grow to the left of the segments, summed over the whole line.
        seg = np.diff(line, axis=0)
        mid = 0.5 * (line[:-1] + line[1:])
        grad = np.column_stack([_bilinear(g, xs[0], ys[0], spacing, mid) for g in (gx, gy)])
        left = np.column_stack([-seg[:, 1], seg[:, 0]])
        if np.sum(grad * left) < 0:
            line = line[::-1].copy()
        out.append(line)
    return out


# --- trajectories → files -----------------------------------------------------------------


def _write_obj_mesh(path, vertices, triangles, header):
    with open(path, "w") as f:
        f.write(f"# {header}\n")
        np.savetxt(f, vertices, fmt="v %.9g %.9g %.9g")
        np.savetxt(f, triangles.astype(np.int64) + 1, fmt="f %d %d %d")


def _write_obj_lines(path, vertices, loops, header):
    with open(path, "w") as f:
        f.write(f"# {header}\n")
        np.savetxt(f, vertices, fmt="v %.9g %.9g %.9g")
        for loop in loops:
            # OBJ indices are 1-based; repeating the first index closes the polyline.
            f.write("l " + " ".join(map(str, np.append(loop, loop[0]) + 1)) + "\n")


def _write_ply(path, vertices, header, triangles=None, edges=None):
    plyfile = _need("plyfile", "writing PLY")
    vertex = np.empty(len(vertices), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    for k, name in enumerate("xyz"):
        vertex[name] = vertices[:, k]
    elements = [plyfile.PlyElement.describe(vertex, "vertex")]
    if triangles is not None:
        face = np.empty(len(triangles), dtype=[("vertex_indices", "<i4", (3,))])
        face["vertex_indices"] = triangles
        # int32 indices with a uchar count: the list type Blender's PLY importer reads.
        elements.append(plyfile.PlyElement.describe(
            face, "face", len_types={"vertex_indices": "u1"},
            val_types={"vertex_indices": "i4"}))
    if edges is not None:
        edge = np.empty(len(edges), dtype=[("vertex1", "<i4"), ("vertex2", "<i4")])
        edge["vertex1"], edge["vertex2"] = edges[:, 0], edges[:, 1]
        elements.append(plyfile.PlyElement.describe(edge, "edge"))
    plyfile.PlyData(elements, text=False, byte_order="<", comments=[header]).write(str(path))


def _write_vtk(path, vertices, cell_type, cells):
    meshio = _need("meshio", "writing VTK")
    # Legacy 4.2 (not meshio's default 5.1): the version older VTK readers understand.
    meshio.write(path, meshio.Mesh(vertices, [(cell_type, cells)]), file_format="vtk42",
                 binary=True)


def _contour_options(kwargs, dx, traj) -> dict:
    """The :func:`contour_2d` keywords (dx included) for 2D ``reconstruct_surfaces`` options:
    the common ones translated (see there), the contour ones as given, defaults from the
    file; ValueError for 3D-only ones."""
    kwargs = {k: v for k, v in kwargs.items() if v is not None}
    wrong = [k for k in kwargs if k not in COMMON_OPTIONS and k not in _CONTOUR_OPTIONS]
    if wrong:
        raise ValueError(f"{', '.join(wrong)}: 3D (splashsurf) option(s); {traj.path} is 2D, "
                         f"whose contours take {', '.join(COMMON_OPTIONS)} or "
                         f"{', '.join(_CONTOUR_OPTIONS)}")
    for common, own in (("iso_surface_threshold", "level"), ("cube_size", "spacing"),
                        ("smoothing_length", "support")):
        if common in kwargs and own in kwargs:
            raise ValueError(f"give {common} or {own}, not both")
    radius = kwargs.pop("particle_radius", None)
    r = dx / 2.0 if radius is None else radius
    out = {"dx": 2.0 * r,
           "support": traj.config.get("support_radius"),
           "kernel": traj.config.get("kernel", "cubic")}
    if "iso_surface_threshold" in kwargs:
        out["level"] = kwargs.pop("iso_surface_threshold")
    if "cube_size" in kwargs:
        out["spacing"] = kwargs.pop("cube_size") * r
    if "smoothing_length" in kwargs:
        out["support"] = 2.0 * kwargs.pop("smoothing_length") * r
    out.update(kwargs)
    return out


def _loops_to_graph(polylines):
    """Closed polylines → (vertices (V, 3) with z = 0, index loops, edges (E, 2) int32)."""
    loops, chunks, edges, start = [], [], [], 0
    for line in polylines:
        pts = line[:-1]  # drop the repeated closing point
        idx = np.arange(start, start + len(pts), dtype=np.int32)
        loops.append(idx)
        chunks.append(pts)
        edges.append(np.column_stack([idx, np.roll(idx, -1)]))
        start += len(pts)
    xy = np.concatenate(chunks) if chunks else np.zeros((0, 2))
    vertices = np.column_stack([xy, np.zeros(len(xy))])
    edges = np.concatenate(edges).astype(np.int32) if edges else np.zeros((0, 2), np.int32)
    return vertices, loops, edges


def reconstruct_surfaces(path, out_dir, frames=None, fmt="obj", progress=True,
                         **surface_kwargs) -> list[Path]:
    """Write the free surface of trajectory frames: ``out_dir/surface_{step:08d}.{fmt}``.

    3D frames become closed triangle meshes (:func:`surface_mesh`), 2D frames closed
    polylines in the z = 0 plane (:func:`contour_2d`); see the module docstring for what
    each format holds.

    Args:
        path: a jaxsph H5MD trajectory (``.h5``).
        out_dir: output folder (created).
        frames: None or 'all' (every frame), a frame index or list of indices (negative
            count from the end), or a string such as '0:10:2', '-1' or '0,5,-1'.
        fmt: 'obj', 'ply' or 'vtk'.
        progress: show a tqdm progress bar over frames.
        **surface_kwargs: passed to :func:`surface_mesh` (3D) or :func:`contour_2d` (2D).
            Defaults come from the file: ``dx`` the simulation's spacing, 3D
            ``rest_density`` its rest density, 2D ``support`` and ``kernel`` its kernel.
            The options of ``COMMON_OPTIONS`` mean the same in 2D as in 3D: a particle of
            radius ``particle_radius`` r (default dx/2) has the area (2r)², the kernel
            support is 2·``smoothing_length``·r (default: the simulation's), the
            marching-squares cell ``cube_size``·r (default dx/2) and
            ``iso_surface_threshold`` is the contour ``level`` (default 0.5).

    Returns:
        The written paths, in frame order.

    Raises:
        ValueError: unknown ``fmt``, bad ``frames``, an option that is not positive and
            finite or does not apply to the file's dimension.
        ImportError: a 3D file without pysplashsurf, or PLY/VTK without plyfile/meshio
            (``pip install 'jaxsph[surface]'``).
    """
    from ..io.exporters import check_writable

    fmt = str(fmt).lower().lstrip(".")
    if fmt not in FORMATS:
        raise ValueError(f"unknown surface format {fmt!r}: choose one of {list(FORMATS)}")
    traj = read_trajectory(path)
    indices = parse_frames(frames, traj.n_frames)
    kwargs = dict(surface_kwargs)
    dx = positive_float("dx", kwargs.pop("dx", traj.config["dx"]), "the particle spacing in "
                                                                    "metres")
    for name, (flag, what) in COMMON_OPTIONS.items():
        if kwargs.get(name) is not None:
            kwargs[name] = positive_float(name, kwargs[name], what)
    if traj.dim == 3:
        wrong = [k for k in kwargs if k in _CONTOUR_OPTIONS]
        if wrong:
            raise ValueError(f"{', '.join(wrong)} apply to 2D contours only; {traj.path} is "
                             f"3D: use {', '.join(COMMON_OPTIONS)}")
        _need("pysplashsurf", "3D surface reconstruction")
        kwargs.setdefault("rest_density", traj.params["rest_density"])
    else:
        kwargs = _contour_options(kwargs, dx, traj)
    if fmt != "obj":  # fail before the first frame, not after it
        _need({"ply": "plyfile", "vtk": "meshio"}[fmt], f"writing {fmt.upper()}")
    out_dir = check_writable(out_dir, "surface folder", folder=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for i in tqdm(indices, desc=f"surface {fmt}", unit="frame", disable=not progress):
        frame = traj.frame(i)
        out = out_dir / f"surface_{frame['step']:08d}.{fmt}"
        header = (f"jaxsph surface of {traj.path.name}: step {frame['step']}, "
                  f"t = {frame['time']:.9g} s, units m")
        if traj.dim == 3:
            vertices, triangles = surface_mesh(frame["position"], dx, **kwargs)
            if fmt == "obj":
                _write_obj_mesh(out, vertices, triangles, header)
            elif fmt == "ply":
                _write_ply(out, vertices, header, triangles=triangles)
            else:
                _write_vtk(out, vertices, "triangle", triangles)
        else:
            vertices, loops, edges = _loops_to_graph(contour_2d(frame["position"], **kwargs))
            if fmt == "obj":
                _write_obj_lines(out, vertices, loops, header)
            elif fmt == "ply":
                _write_ply(out, vertices, header, edges=edges)
            else:
                _write_vtk(out, vertices, "line", edges)
        written.append(out)
    return written
