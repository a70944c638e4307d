"""Free-surface reconstruction: splashsurf meshes (3D), colour-field contours (2D), files."""
import sys
import warnings

import numpy as np
import pytest
from matplotlib.path import Path as MplPath

import jaxsph
from jaxsph.viz.surface import FORMATS, contour_2d, reconstruct_surfaces, surface_mesh

DX3, DX2 = 0.1, 0.05
WIDTH, HEIGHT = 1.0, 2.0  # dambreak's default column (3D depth = width)


@pytest.fixture(scope="module")
def traj3d(tmp_path_factory):
    """3D dam break, dx = 0.1 (2000 particles): frames at steps 0 and 40 (t ≈ 0.18 s)."""
    case = jaxsph.dambreak(dim=3, dx=DX3, chunk_length=20)
    out = tmp_path_factory.mktemp("surface3d") / "db3.h5"
    jaxsph.simulate(case, t_end=40 * case.config.dt, out=out, frame_every=40, progress=False)
    return jaxsph.read_trajectory(out)


@pytest.fixture(scope="module")
def traj2d(tmp_path_factory):
    """2D dam break, dx = 0.05 (800 particles): frames at steps 0 and 20."""
    case = jaxsph.dambreak(dim=2, dx=DX2, chunk_length=20)
    out = tmp_path_factory.mktemp("surface2d") / "db2.h5"
    jaxsph.simulate(case, t_end=20 * case.config.dt, out=out, frame_every=20, progress=False)
    return jaxsph.read_trajectory(out)


# --- independent mesh checks (not the module's own) -------------------------------------


def _edges(triangles):
    t = np.asarray(triangles, dtype=np.int64)
    return np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])


def assert_closed_and_oriented(triangles):
    directed = _edges(triangles)
    _, shared = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    assert (shared == 2).all(), f"{(shared != 2).sum()} edges not shared by exactly 2 triangles"
    # Consistent orientation: each edge is walked once in each direction by its two triangles.
    _, walked = np.unique(directed, axis=0, return_counts=True)
    assert (walked == 1).all(), "neighbouring triangles disagree on orientation"


def enclosed_volume(vertices, triangles):
    """Divergence theorem: V = Σ_f (a · (b × c)) / 6 (positive for outward normals)."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    return np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0


def shoelace(line):
    x, y = line[:, 0], line[:, 1]
    return 0.5 * np.sum(x[:-1] * y[1:] - x[1:] * y[:-1])


def distance_to_polyline(points, line):
    """Shortest distance from each point (N, 2) to the closed polyline's segments."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("nkd,kd->nk", points[:, None] - a, ab) / np.sum(ab * ab, 1), 0, 1)
    nearest = a + t[..., None] * ab
    return np.linalg.norm(points[:, None] - nearest, axis=2).min(axis=1)


# --- 3D ----------------------------------------------------------------------------------


@pytest.mark.parametrize("smoothing_iters", [0, 10])
def test_3d_resting_column_is_closed_oriented_with_column_volume(traj3d, smoothing_iters):
    pytest.importorskip("pysplashsurf")
    p = traj3d.frame(0)["position"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # surface_mesh warns if splashsurf left a hole
        v, f = surface_mesh(p, DX3, smoothing_iters=smoothing_iters)
    assert len(f) > 1000 and v.shape[1] == 3 and f.dtype == np.int32
    assert_closed_and_oriented(f)
    expected = WIDTH * HEIGHT * WIDTH
    volume = enclosed_volume(v, f)
    # Measured: −1.0 % raw (1.980 m³ of 2 m³), −1.2 % with 10 smoothing iterations.
    assert abs(volume / expected - 1) < 0.05, volume
    # The surface is the physical fluid edge, dx/2 beyond the outermost particle centres.
    np.testing.assert_allclose(v.min(axis=0), [0, 0, 0], atol=0.25 * DX3)
    np.testing.assert_allclose(v.max(axis=0), [WIDTH, HEIGHT, WIDTH], atol=0.25 * DX3)


def test_3d_later_frame_lies_in_tank_around_the_particles(traj3d):
    pytest.importorskip("pysplashsurf")
    frame = traj3d.frame(-1)
    assert frame["step"] == 40
    p = frame["position"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        v, f = surface_mesh(p, DX3)
    assert len(f) > 1000
    assert_closed_and_oriented(f)
    lo, hi = (np.asarray(traj3d.geometry[k]) for k in ("tank_lower", "tank_upper"))
    assert (v >= lo - DX3).all() and (v <= hi + DX3).all()
    # It wraps the particles tightly (within one spacing), and the surge front has moved on.
    assert (v.min(0) <= p.min(0)).all() and (v.max(0) >= p.max(0)).all()
    assert (v.min(0) >= p.min(0) - DX3).all() and (v.max(0) <= p.max(0) + DX3).all()
    assert v[:, 0].max() > WIDTH + 2 * DX3
    assert enclosed_volume(v, f) > 0


def test_3d_non_contiguous_points_give_the_same_mesh(traj3d):
    # pysplashsurf misreads transposed (Fortran-order) arrays; surface_mesh must copy them.
    pytest.importorskip("pysplashsurf")
    p = np.asarray(traj3d.frame(0)["position"], dtype=np.float64)
    v1, f1 = surface_mesh(p, DX3, cube_size=1.0)
    v2, f2 = surface_mesh(np.asfortranarray(p), DX3, cube_size=1.0)
    assert len(v1) == len(v2) and len(f1) == len(f2)
    np.testing.assert_allclose(enclosed_volume(v2, f2), enclosed_volume(v1, f1), rtol=1e-9)


def test_3d_input_errors():
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        surface_mesh(np.zeros((5, 2)), DX3)
    with pytest.raises(ValueError, match="NaN"):
        surface_mesh(np.full((5, 3), np.nan), DX3)
    with pytest.raises(ValueError, match="dx"):
        surface_mesh(np.zeros((5, 3)), 0.0)


# --- 2D ----------------------------------------------------------------------------------


def test_2d_resting_column_contour_is_the_fluid_edge(traj2d):
    p = np.asarray(traj2d.frame(0)["position"], dtype=np.float64)
    lines = contour_2d(p, DX2)
    assert len(lines) == 1
    line = lines[0]
    np.testing.assert_array_equal(line[0], line[-1])
    area = shoelace(line)
    # Measured: 1.9975 m² of 2 m² (−0.13 %; the corners are rounded). Positive = CCW.
    assert abs(area / (WIDTH * HEIGHT) - 1) < 0.03, area
    # Every particle centre is inside; the corners are cut (c = 1/4 at a convex corner), yet
    # even the corner particles stay 0.25 dx inside (measured) ...
    assert MplPath(line).contains_points(p).all()
    distance = distance_to_polyline(p, line)
    assert distance.min() > 0.2 * DX2
    # ... and the outermost particles of the flat faces are dx/2 inside.
    outer = (p[:, 0] > WIDTH - DX2) & (p[:, 1] > 0.3) & (p[:, 1] < HEIGHT - 0.3)
    assert outer.sum() > 20
    np.testing.assert_allclose(distance[outer], DX2 / 2, atol=0.05 * DX2)
    # ... and along the flat faces the line is the physical edge, dx/2 beyond the outermost
    # centres (x = 0.975 → 1.0, y = 1.975 → 2.0), not just somewhere outside them.
    assert np.isclose(p[:, 0].max(), WIDTH - DX2 / 2) and np.isclose(p[:, 1].max(),
                                                                     HEIGHT - DX2 / 2)
    side = line[(line[:, 1] > 0.3) & (line[:, 1] < HEIGHT - 0.3) & (line[:, 0] > WIDTH / 2)]
    top = line[(line[:, 0] > 0.2) & (line[:, 0] < WIDTH - 0.2) & (line[:, 1] > HEIGHT / 2)]
    assert len(side) > 10 and len(top) > 5
    np.testing.assert_allclose(side[:, 0], WIDTH, atol=0.1 * DX2)
    np.testing.assert_allclose(top[:, 1], HEIGHT, atol=0.1 * DX2)


def test_2d_hole_is_clockwise_inside_a_counter_clockwise_outline():
    g = (np.stack(np.meshgrid(np.arange(-20, 20), np.arange(-20, 20)), -1).reshape(-1, 2)
         + 0.5) * DX2
    r = np.linalg.norm(g, axis=1)
    ring = g[(r > 0.4) & (r < 0.9)]
    lines = contour_2d(ring, DX2)
    areas = sorted(shoelace(line) for line in lines)
    assert len(lines) == 2
    hole, outline = areas
    assert hole < 0 < outline
    # The physical annulus is the particles' dx² cells: area ≈ N dx².
    assert abs((outline + hole) / (len(ring) * DX2**2) - 1) < 0.03
    assert contour_2d(np.zeros((0, 2)), DX2) == []


# --- files -------------------------------------------------------------------------------


def _read_back(path, fmt, dim):
    """(n_vertices, cells (K, 2 or 3) as int64, index dtype) with an independent reader."""
    if fmt == "ply":
        plyfile = pytest.importorskip("plyfile")
        ply = plyfile.PlyData.read(str(path))
        n = ply["vertex"].count
        if dim == 3:
            faces = ply["face"]["vertex_indices"]
            dtypes = {np.asarray(face).dtype for face in faces}
            return n, np.stack(faces).astype(np.int64), dtypes
        edge = ply["edge"]
        return n, np.column_stack([edge["vertex1"], edge["vertex2"]]), {edge["vertex1"].dtype}
    meshio = pytest.importorskip("meshio")
    mesh = meshio.read(path)
    n = len(mesh.points)
    if dim == 3:
        return n, mesh.cells_dict["triangle"], None
    if fmt == "vtk":
        return n, mesh.cells_dict["line"], None
    # meshio's OBJ reader skips 'l' lines: read them directly.
    loops = [np.array(ln.split()[1:], dtype=np.int64) - 1
             for ln in path.read_text().splitlines() if ln.startswith("l ")]
    return n, np.concatenate([np.column_stack([lp[:-1], lp[1:]]) for lp in loops]), None


@pytest.mark.parametrize("fmt", FORMATS)
def test_3d_files_read_back(traj3d, tmp_path, fmt):
    pytest.importorskip("pysplashsurf")
    paths = reconstruct_surfaces(traj3d.path, tmp_path, frames=[0, -1], fmt=fmt,
                                 progress=False)
    assert [p.name for p in paths] == [f"surface_00000000.{fmt}", f"surface_00000040.{fmt}"]
    v, f = surface_mesh(traj3d.frame(0)["position"], DX3,
                        rest_density=traj3d.params["rest_density"])
    n, cells, dtypes = _read_back(paths[0], fmt, 3)
    assert n == len(v) and cells.shape == f.shape
    assert_closed_and_oriented(cells)
    if fmt == "ply":
        assert dtypes == {np.dtype(np.int32)}  # Blender's importer wants int32 indices


@pytest.mark.parametrize("fmt", FORMATS)
def test_2d_files_read_back(traj2d, tmp_path, fmt):
    paths = reconstruct_surfaces(traj2d.path, tmp_path / "out", fmt=fmt, progress=False)
    assert [p.name for p in paths] == [f"surface_00000000.{fmt}", f"surface_00000020.{fmt}"]
    lines = contour_2d(traj2d.frame(0)["position"], DX2,
                       support=traj2d.config["support_radius"])
    n_expected = sum(len(line) - 1 for line in lines)
    n, edges, dtypes = _read_back(paths[0], fmt, 2)
    assert n == n_expected and edges.shape == (n_expected, 2)
    # Closed loops: every vertex starts exactly one edge and ends exactly one.
    for k in (0, 1):
        np.testing.assert_array_equal(np.bincount(edges[:, k], minlength=n), 1)
    if fmt == "ply":
        assert dtypes == {np.dtype(np.int32)}


def test_progress_bar_only_when_asked(traj2d, tmp_path, capsys):
    reconstruct_surfaces(traj2d.path, tmp_path, frames="0", progress=False)
    assert "surface" not in capsys.readouterr().err
    reconstruct_surfaces(traj2d.path, tmp_path, frames="0", progress=True)
    assert "surface obj" in capsys.readouterr().err


# --- errors ------------------------------------------------------------------------------


def test_bad_format_lists_the_valid_ones(traj2d, tmp_path):
    with pytest.raises(ValueError, match=r"'stl'.*\['obj', 'ply', 'vtk'\]"):
        reconstruct_surfaces(traj2d.path, tmp_path, fmt="stl", progress=False)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("frames, match", [([2], "frame 2 out of range: .* 2 frames"),
                                           ("-3", "frame -3 out of range"),
                                           ("5:9", "selects no frames"),
                                           ("0:x", "bad frame slice"),
                                           ("first", "bad frame 'first'")])
def test_bad_frames(traj2d, tmp_path, frames, match):
    with pytest.raises(ValueError, match=match):
        reconstruct_surfaces(traj2d.path, tmp_path, frames=frames, progress=False)


def test_missing_pysplashsurf_names_the_extra(traj3d, traj2d, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pysplashsurf", None)  # makes `import` raise
    with pytest.raises(ImportError, match=r"pip install 'jaxsph\[surface\]'"):
        reconstruct_surfaces(traj3d.path, tmp_path, progress=False)
    with pytest.raises(ImportError, match="pysplashsurf"):
        surface_mesh(np.zeros((3, 3)), DX3)
    # 2D needs no pysplashsurf.
    assert len(reconstruct_surfaces(traj2d.path, tmp_path, progress=False)) == 2
