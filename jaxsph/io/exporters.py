"""Export H5MD trajectories to the files visualisation and meshing tools read.

=======  ==================================================  ===============================
format   files written in ``out_dir``                        read by
=======  ==================================================  ===============================
xyz      ``frame_{step:08d}.xyz``: extended XYZ, all sets    OVITO, ASE
gsd      ``trajectory.gsd``: every frame, all sets           OVITO, HOOMD, gsd.hoomd
vtp      ``{set}_{step:08d}.vtp`` + ``trajectory.pvd``       ParaView, OVITO, VTK
                                                             (vtkXMLPolyDataReader); not
                                                             meshio (5.3 reads no .vtp)
vtu      ``{set}_{step:08d}.vtu`` + ``trajectory.pvd``       meshio, ParaView, VTK
                                                             (vtkXMLUnstructuredGridReader);
                                                             not OVITO (3.17 reads no .vtu)
ply      ``{set}_{step:08d}.ply`` (binary little-endian)     splashsurf, Blender, plyfile
vtk      ``{set}_{step:08d}.vtk`` (legacy 4.2, binary)       splashsurf, ParaView, meshio,
                                                             VTK (vtkUnstructuredGridReader)
=======  ==================================================  ===============================

``{set}`` is fluid, boundary or wheel. The static boundary is written once, without a step
(``boundary.vtp``), in the per-set formats. 2D runs are written with z = 0.

``vtp`` and ``vtu`` hold the same points and point data (velocity, density, pressure,
speed) as uncompressed ASCII VTK XML: PolyData with one vertex per particle, or an
UnstructuredGrid of VTK_VERTEX cells. Pick ``vtu`` for meshio (``meshio.read`` of a
``.vtp`` fails with "Could not deduce file format"), either for ParaView. Their
``trajectory.pvd`` (a ParaView collection: one DataSet per frame and set, the set as
``part``) is read by ParaView's own PVD reader; the plain ``vtk`` wheel and meshio have
none, so open the per-frame files there. Both name it ``trajectory.pvd``: export the two
formats into different folders.

The trajectory stores velocity, density and pressure only for fluid particles. Exported
boundary and wheel samples get the rest density and zero pressure (rather than NaN, which
breaks colour maps in OVITO and ParaView); boundary velocity is zero and wheel velocity is
the rigid rotation ω ẑ × (x − c) about the axle c, with ω from the logged
``wheel/angular_velocity`` observable. Units are SI throughout (m, m/s, kg/m^D, Pa).
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from tqdm.auto import tqdm

from .h5md import read_trajectory

FORMATS = ("xyz", "gsd", "vtp", "vtu", "ply", "vtk")
#: Particle sets, in file order; also the GSD type names (typeid = index here).
PARTICLE_SETS = ("fluid", "boundary", "wheel", "bodies")
_EXTRA = 'pip install "jaxsph[export]"'


def parse_frames(spec, n_frames: int) -> list[int]:
    """Frame indices (0 ≤ i < n_frames) selected by ``spec``.

    Args:
        spec: None or 'all' (every frame); an index '5' or '-1' (negative counts from the
            end); a Python slice 'a:b', 'a:b:s' or ':'; or a comma list of these
            ('0,3,-1', '0:10:2,-1'). An int or a sequence of ints is accepted too.
        n_frames: number of frames in the file.

    Returns:
        The indices in the order given, without repeats.

    Raises:
        ValueError: naming the bad part of ``spec`` and the valid range.
    """
    n = int(n_frames)
    valid = f"the file holds {n} frames (valid indices 0..{n - 1} or -{n}..-1)"
    if spec is None or (isinstance(spec, str) and spec.strip().lower() in ("", "all")):
        if n == 0:
            raise ValueError(f"no frames to export: {valid}")
        return list(range(n))
    if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
        parts = [str(int(spec))]
    elif isinstance(spec, str):
        parts = [p.strip() for p in spec.split(",")]
    else:
        try:
            items = list(spec)
        except TypeError:
            raise ValueError(f"bad frames {spec!r}: use 'all', an index, a slice 'a:b:s', a "
                             f"comma list or a list of indices; {valid}") from None
        bad = [p for p in items if isinstance(p, bool) or not isinstance(p, (int, np.integer))]
        if bad:
            raise ValueError(f"bad frame {bad[0]!r} in {items!r}: frame indices are whole "
                             f"numbers; {valid}")
        if not items:
            raise ValueError(f"frames {items!r} selects no frames: {valid}")
        parts = [str(int(p)) for p in items]
    out = []
    for part in parts:
        if ":" in part:
            fields = part.split(":")
            try:
                if len(fields) > 3:
                    raise ValueError
                bounds = [int(f) if f.strip() else None for f in fields]
                chosen = list(range(n)[slice(*bounds)])
            except ValueError:  # not ints, too many colons, or step 0
                raise ValueError(f"bad frame slice {part!r} in {spec!r}: use a:b or a:b:s with "
                                 f"integers and s ≠ 0; {valid}") from None
            if not chosen:
                raise ValueError(f"frame slice {part!r} selects no frames: {valid}")
            out.extend(chosen)
        else:
            try:
                i = int(part)
            except ValueError:
                raise ValueError(f"bad frame {part!r} in {spec!r}: use 'all', an index, a "
                                 f"slice a:b:s or a comma list; {valid}") from None
            if not -n <= i < n:
                raise ValueError(f"frame {i} out of range: {valid}")
            out.append(i % n)
    return list(dict.fromkeys(out))


def export_trajectory(path, fmt: str, out_dir, frames=None, particles=None,
                      progress: bool = True) -> list[Path]:
    """Write frames of an H5MD trajectory as ``fmt`` files in ``out_dir``.

    Args:
        path: the ``.h5`` trajectory written by ``jaxsph.simulate``.
        fmt: one of ``FORMATS`` ('xyz', 'gsd', 'vtp', 'vtu', 'ply', 'vtk'); see the module
            docstring
            for the files each writes.
        out_dir: output folder (created if missing; existing files are overwritten).
        frames: which frames, as for :func:`parse_frames` (default: all).
        particles: particle sets to write, a subset of ``PARTICLE_SETS`` (sequence or a
            comma string 'fluid,wheel'). Default: fluid, boundary and — if the run had one —
            the wheel. Asking for 'wheel' explicitly on a file without one is an error.
        progress: show a tqdm bar over the frames.

    Returns:
        The paths written, in writing order.
    """
    fmt = str(fmt).lower()
    if fmt not in _WRITERS:
        raise ValueError(f"unknown export format {fmt!r}: choose one of {', '.join(FORMATS)}")
    if fmt in _REQUIRES:  # fail before any file is written
        _need(_REQUIRES[fmt], fmt)
    traj = read_trajectory(path)
    sets = _choose_sets(particles, traj.has_wheel, traj.path, traj.n_bodies > 0)
    indices = parse_frames(frames, traj.n_frames)
    out_dir = check_writable(out_dir, "export folder", folder=True)
    out_dir.mkdir(parents=True, exist_ok=True)
    frame_iter = tqdm(indices, desc=f"export {fmt}", unit="frame", disable=not progress)
    return _WRITERS[fmt](traj, _frames(traj, frame_iter, sets), out_dir)


def check_writable(path, what: str, *, folder: bool = False) -> Path:
    """``path`` if a file (``folder=False``) or a folder can be written there later, else an
    OSError naming ``what`` and the reason — checked before a long run or export starts.

    Missing folders on the way are fine (they are created when writing): the nearest
    existing one must be a writable folder, which is probed by creating a temporary file
    (permission bits alone say nothing for root or a read-only file system).
    """
    path = Path(path).expanduser()
    if not str(path).strip():
        raise ValueError(f"{what}: the path is empty")
    if folder and path.exists() and not path.is_dir():
        raise NotADirectoryError(f"{what} {path} is a file, not a folder: give a folder")
    if not folder and path.is_dir():
        raise IsADirectoryError(f"{what} {path} is a folder: give a file name")
    probe = path if folder else path.parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise NotADirectoryError(f"{what} {path}: {probe} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as e:
        raise PermissionError(f"{what} {path}: cannot write in {probe} "
                              f"({e.strerror or e}): choose another place") from None
    return path


def _choose_sets(particles, has_wheel: bool, path, has_bodies: bool = False) -> tuple[str, ...]:
    if particles is None:
        return PARTICLE_SETS[:2] + (("wheel",) if has_wheel else ()) + (
            ("bodies",) if has_bodies else ())
    if isinstance(particles, str):
        particles = [p.strip() for p in particles.split(",") if p.strip()]
    try:
        particles = list(particles)
    except TypeError:
        particles = [particles]
    bad = [p for p in particles if not isinstance(p, str) or p not in PARTICLE_SETS]
    if bad or not particles:
        raise ValueError(f"bad particle sets {list(particles)!r}: choose from "
                         f"{', '.join(PARTICLE_SETS)}")
    if "wheel" in particles and not has_wheel:
        raise ValueError(f"{path} has no wheel: its particle sets are fluid and boundary"
                         + (" and bodies" if has_bodies else ""))
    if "bodies" in particles and not has_bodies:
        raise ValueError(f"{path} has no free bodies: its particle sets are fluid and boundary"
                         + (" and wheel" if has_wheel else ""))
    # File order is fixed (fluid, boundary, wheel) whatever order they were asked in.
    return tuple(p for p in PARTICLE_SETS if p in particles)


def _frames(traj, indices, sets):
    """Yield (step, time, {set: arrays}) per chosen frame; arrays are padded to 3D:
    'position' (N, 3) m, 'velocity' (N, 3) m/s, 'density' (N,) kg/m^D, 'pressure' (N,) Pa."""
    rho0 = float(traj.params["rest_density"])
    if "wheel" in sets:
        obs_steps, _, omega = traj.observable("wheel/angular_velocity")
        axle = _pad3(np.asarray(traj.geometry["wheel"]["axle"], float)[None])[0]
    if "bodies" in sets:
        motion = {name: traj.observable(f"bodies/{name}") for name in
                  ("position", "velocity", "angular_velocity")}
    for i in indices:
        fr = traj.frame(i)
        out = {}
        if "fluid" in sets:
            out["fluid"] = dict(position=_pad3(fr["position"]), velocity=_pad3(fr["velocity"]),
                                density=fr["density"], pressure=fr["pressure"])
        if "boundary" in sets:
            out["boundary"] = _solid(_pad3(traj.boundary_position), None, rho0)
        if "wheel" in sets:
            x = _pad3(fr["wheel_position"])
            # Observables are logged after each step, so the initial frame (step 0) has no
            # entry; np.interp then takes the first logged ω, one time step later.
            w = float(np.interp(fr["step"], obs_steps, omega)) if len(obs_steps) else 0.0
            arm = x - axle.astype(x.dtype)
            v = np.stack([-w * arm[:, 1], w * arm[:, 0], np.zeros(len(x))], axis=1)
            out["wheel"] = _solid(x, v.astype(x.dtype), rho0)
        if "bodies" in sets:
            out["bodies"] = _body_samples(fr, motion, rho0)
        yield fr["step"], fr["time"], out


def _body_samples(fr, motion, rho0):
    """The free bodies' samples of frame ``fr``, moving with their bodies: v = V + ω × (x − X)
    at the frame's step (the first logged step's motion for the initial frame)."""
    x = np.asarray(fr["body_samples"], float)
    owner = fr["body_owner"]
    steps = motion["position"][0]
    if not len(steps):
        return _solid(_pad3(x), None, rho0)
    k = min(int(np.searchsorted(steps, fr["step"])), len(steps) - 1)
    centre, velocity = motion["position"][2][k][owner], motion["velocity"][2][k][owner]
    omega = motion["angular_velocity"][2][k]
    arm = _pad3(x - centre)
    w = (np.column_stack([np.zeros((len(omega), 2)), omega]) if np.ndim(omega) == 1
         else np.asarray(omega))[owner]
    v = _pad3(velocity) + np.cross(w, arm)
    return _solid(_pad3(x).astype(fr["position"].dtype), v.astype(fr["position"].dtype), rho0)


def _solid(x, v, rho0):
    n = len(x)
    return dict(position=x, velocity=np.zeros_like(x) if v is None else v,
                density=np.full(n, rho0, x.dtype), pressure=np.zeros(n, x.dtype))


def _pad3(a):
    """(N, D) → (N, 3), zero z in 2D: every target format is 3D."""
    a = np.asarray(a)
    return np.concatenate([a, np.zeros((len(a), 3 - a.shape[1]), a.dtype)], axis=1)


def _domain(traj):
    """Lower corner and edge lengths (3,) of the run's search box, m; zero z extent in 2D."""
    lo = np.zeros(3)
    edges = np.zeros(3)
    lo[:traj.dim] = traj.geometry["search_box_origin"]
    edges[:traj.dim] = traj.geometry["search_box"]
    return lo, edges


def _need(module: str, fmt: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ImportError(f"exporting {fmt} needs the {module.split('.')[0]!r} package: "
                          f"{_EXTRA}") from e


def _float_fmt(dtype) -> str:
    # Enough digits that text round-trips the stored binary value exactly.
    return "%.9g" if np.dtype(dtype).itemsize <= 4 else "%.17g"


# --- extended XYZ -------------------------------------------------------------------------


def _write_xyz(traj, frames, out_dir):
    lo, edges = _domain(traj)
    lattice = " ".join(repr(float(v)) for v in np.diag(edges).ravel())
    origin = " ".join(repr(float(v)) for v in lo)
    periodic = list(traj.config.get("periodic") or ()) + [False] * 3
    pbc = " ".join("T" if p else "F" for p in periodic[:3])
    written = []
    for step, time, data in frames:
        path = out_dir / f"frame_{step:08d}.xyz"
        with open(path, "w") as fh:
            fh.write(f"{sum(len(d['position']) for d in data.values())}\n")
            # Lattice/Origin give OVITO a fixed cell (the search box, which along a periodic
            # axis is the period) rather than a per-frame bounding box; pbc T only on the
            # run's periodic axes (walls are real, nothing wraps through them).
            fh.write("Properties=species:S:1:pos:R:3:velo:R:3:density:R:1:pressure:R:1 "
                     f'Time={time!r} Step={step} dx={float(traj.config["dx"])!r} '
                     f'Lattice="{lattice}" Origin="{origin}" pbc="{pbc}"\n')
            for name, d in data.items():
                cols = np.column_stack([d["position"], d["velocity"], d["density"],
                                        d["pressure"]])
                np.savetxt(fh, cols, fmt=" ".join([name] + [_float_fmt(cols.dtype)] * 8))
        written.append(path)
    return written


# --- GSD (HOOMD schema) --------------------------------------------------------------------


def _write_gsd(traj, frames, out_dir):
    import gsd.hoomd as hoomd

    lo, edges = _domain(traj)
    # HOOMD boxes are centred on the origin. Positions stay as in the trajectory (so they
    # match the other exports), hence the smallest origin-centred box holding the domain.
    box = 2 * np.maximum(np.abs(lo), np.abs(lo + edges))
    path = out_dir / "trajectory.gsd"
    with hoomd.open(path, mode="w") as f:
        for step, time, data in frames:
            frame = hoomd.Frame()
            frame.configuration.step = int(step)
            frame.configuration.dimensions = traj.dim
            frame.configuration.box = [*box, 0, 0, 0]
            cat = {k: np.concatenate([d[k] for d in data.values()])
                   for k in ("position", "velocity", "density", "pressure")}
            frame.particles.N = len(cat["position"])
            frame.particles.types = list(PARTICLE_SETS)
            frame.particles.typeid = np.concatenate(
                [np.full(len(d["position"]), PARTICLE_SETS.index(name), np.uint32)
                 for name, d in data.items()])
            frame.particles.position = cat["position"].astype(np.float32)
            frame.particles.velocity = cat["velocity"].astype(np.float32)
            # Per-particle arrays under log/particles/ become particle properties in OVITO.
            frame.log["particles/density"] = cat["density"].astype(np.float32)
            frame.log["particles/pressure"] = cat["pressure"].astype(np.float32)
            frame.log["jaxsph/time"] = np.array([time], np.float64)
            f.append(frame)
    return [path]


# --- per-set formats: VTP, VTU, PLY, legacy VTK ---------------------------------------------


def _per_set(write_one, ext):
    """A writer that calls ``write_one(path, arrays)`` per frame per set, boundary once."""

    def writer(traj, frames, out_dir):
        written, records = [], []  # records: (time, set, path) for the .pvd collection
        boundary = None
        for step, time, data in frames:
            for name, d in data.items():
                if name == "boundary":
                    if boundary is None:
                        boundary = out_dir / f"boundary.{ext}"
                        write_one(boundary, d)
                        written.append(boundary)
                    path = boundary
                else:
                    path = out_dir / f"{name}_{step:08d}.{ext}"
                    write_one(path, d)
                    written.append(path)
                records.append((time, name, path))
        if ext in ("vtp", "vtu"):
            written.append(_write_pvd(out_dir / "trajectory.pvd", records))
        return written

    return writer


def _vtp_array(name, values, components: int | None = 1) -> str:
    """One ASCII DataArray element; float32/float64 keep their type, uint8 (cell types) is
    UInt8, any other integer Int64. ``components`` None leaves NumberOfComponents out (VTK's
    default, 1): meshio then reads a scalar as (N,), not (N, 1)."""
    if values.dtype.kind == "f":
        vtk_type = {4: "Float32", 8: "Float64"}[values.dtype.itemsize]
        fmt = _float_fmt(values.dtype)
    elif values.dtype == np.uint8:
        vtk_type, fmt = "UInt8", "%d"
    else:
        vtk_type, fmt = "Int64", "%d"
    body = " ".join(fmt % v for v in np.ravel(values))
    count = "" if components is None else f'NumberOfComponents="{components}" '
    return (f'<DataArray type="{vtk_type}" Name={quoteattr(name)} {count}'
            f'format="ascii">{body}</DataArray>\n')


def _point_data(d, scalar: int | None = 1) -> str:
    """The PointData element of a .vtp or .vtu: velocity, density, pressure and speed
    (``scalar``: the scalars' NumberOfComponents, None to leave it out)."""
    arrays = (_vtp_array("velocity", d["velocity"], 3)
              + _vtp_array("density", d["density"], scalar)
              + _vtp_array("pressure", d["pressure"], scalar)
              + _vtp_array("speed", np.linalg.norm(d["velocity"], axis=1), scalar))
    return f'<PointData Scalars="density" Vectors="velocity">\n{arrays}</PointData>\n'


def _write_vtp_file(path, d):
    # Uncompressed ASCII: OVITO reads only uncompressed VTK XML, and ASCII needs no
    # base64/header-size bookkeeping.
    n = len(d["position"])
    ids = np.arange(n, dtype=np.int64)
    point_data = _point_data(d)
    path.write_text(
        '<?xml version="1.0"?>\n'
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">\n<PolyData>\n'
        f'<Piece NumberOfPoints="{n}" NumberOfVerts="{n}" NumberOfLines="0" '
        'NumberOfStrips="0" NumberOfPolys="0">\n'
        f'{point_data}'
        # OVITO finds positions only in a Points array named "Points".
        f'<Points>\n{_vtp_array("Points", d["position"], 3)}</Points>\n'
        # One vertex cell per particle, so ParaView draws points without a Glyph filter.
        f'<Verts>\n{_vtp_array("connectivity", ids)}{_vtp_array("offsets", ids + 1)}'
        '</Verts>\n</Piece>\n</PolyData>\n</VTKFile>\n')


#: VTK's cell type number of a single point (vtkCellType.h), one cell per particle in .vtu.
VTK_VERTEX = 1


def _write_vtu_file(path, d):
    # The .vtp's points and point data as an UnstructuredGrid (what meshio reads): one
    # VTK_VERTEX cell per particle; uncompressed ASCII like the .vtp.
    n = len(d["position"])
    ids = np.arange(n, dtype=np.int64)
    path.write_text(
        '<?xml version="1.0"?>\n'
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">\n<UnstructuredGrid>\n'
        f'<Piece NumberOfPoints="{n}" NumberOfCells="{n}">\n'
        # Scalars without NumberOfComponents: meshio gives (N,) arrays, as from the .vtk.
        f'{_point_data(d, None)}'
        f'<Points>\n{_vtp_array("Points", d["position"], 3)}</Points>\n'
        f'<Cells>\n{_vtp_array("connectivity", ids, None)}'
        f'{_vtp_array("offsets", ids + 1, None)}'
        f'{_vtp_array("types", np.full(n, VTK_VERTEX, np.uint8), None)}'
        '</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n')


def _write_pvd(path, records):
    """ParaView collection: one DataSet per (time, set); the set is the part number."""
    rows = "".join(
        f'<DataSet timestep="{time!r}" group="" part="{PARTICLE_SETS.index(name)}" '
        f'file={quoteattr(os.path.relpath(p, path.parent))}/>\n' for time, name, p in records)
    path.write_text('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" '
                    f'byte_order="LittleEndian">\n<Collection>\n{rows}</Collection>\n'
                    '</VTKFile>\n')
    return path


def _write_ply_file(path, d):
    import plyfile

    names = ("x", "y", "z", "vx", "vy", "vz", "density", "pressure")
    vertex = np.empty(len(d["position"]), dtype=[(k, "<f4") for k in names])
    cols = np.column_stack([d["position"], d["velocity"], d["density"], d["pressure"]])
    for k, name in enumerate(names):
        vertex[name] = cols[:, k]
    plyfile.PlyData([plyfile.PlyElement.describe(vertex, "vertex")], text=False,
                    byte_order="<").write(str(path))


def _write_vtk_file(path, d):
    import meshio

    n = len(d["position"])
    mesh = meshio.Mesh(
        d["position"], [("vertex", np.arange(n).reshape(n, 1))],
        point_data={"velocity": d["velocity"], "density": d["density"],
                    "pressure": d["pressure"], "speed": np.linalg.norm(d["velocity"], axis=1)})
    # Legacy 4.2 (not meshio's default 5.1): the version older VTK readers and vtkio
    # (splashsurf's reader) understand.
    meshio.write(path, mesh, file_format="vtk42", binary=True)


_REQUIRES = {"gsd": "gsd.hoomd", "ply": "plyfile", "vtk": "meshio"}
_WRITERS = {
    "xyz": _write_xyz,
    "gsd": _write_gsd,
    "vtp": _per_set(_write_vtp_file, "vtp"),
    "vtu": _per_set(_write_vtu_file, "vtu"),
    "ply": _per_set(_write_ply_file, "ply"),
    "vtk": _per_set(_write_vtk_file, "vtk"),
}
