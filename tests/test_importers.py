"""Particles in: point files (H5MD, PLY, extended XYZ, NumPy) and meshes (surface → layered
boundary samples, volume → fluid)."""
import math

import numpy as np
import pytest

import jaxsph
from jaxsph.scenes import importers as im
from jaxsph.scenes.geometry import fluid_block, tank_walls

trimesh = pytest.importorskip("trimesh")
plyfile = pytest.importorskip("plyfile")


@pytest.fixture
def points():
    rng = np.random.default_rng(0)
    return rng.uniform(0, 1, (50, 3))


def test_numpy_ply_xyz_round_trip(points, tmp_path):
    np.save(tmp_path / "p.npy", points)
    np.savez(tmp_path / "p.npz", position=points, other=np.zeros(3))
    np.savez(tmp_path / "one.npz", points)
    for name in ("p.npy", "p.npz", "one.npz"):
        np.testing.assert_array_equal(im.read_points(tmp_path / name), points)
    np.savez(tmp_path / "two.npz", a=points, b=points)
    with pytest.raises(ValueError, match="name the positions 'position'"):
        im.read_points(tmp_path / "two.npz")

    v = np.array([tuple(p) for p in points], dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex")]).write(str(tmp_path / "p.ply"))
    np.testing.assert_array_equal(im.read_points(tmp_path / "p.ply"), points)

    # Extended XYZ with a species column and extra columns; two frames.
    rows = lambda x, sp: "\n".join(f"{s} {a:.17g} {b:.17g} {c:.17g} 7.0" for s, (a, b, c) in zip(sp, x))  # noqa: E731
    species = ["fluid"] * 30 + ["boundary"] * 20
    header = 'Properties=species:S:1:pos:R:3:density:R:1 Time=0.1 pbc="F F F"'
    text = f"50\n{header}\n{rows(points, species)}\n50\n{header}\n{rows(points + 1, species)}\n"
    (tmp_path / "p.xyz").write_text(text)
    np.testing.assert_array_equal(im.read_points(tmp_path / "p.xyz"), points + 1)  # last frame
    np.testing.assert_array_equal(im.read_points(tmp_path / "p.xyz", frame=0), points)
    np.testing.assert_array_equal(im.read_points(tmp_path / "p.xyz", frame=0, species="fluid"),
                                  points[:30])
    with pytest.raises(ValueError, match="no particles of species 'wheel'"):
        im.read_points(tmp_path / "p.xyz", species="wheel")
    # Plain XYZ (symbol x y z)
    (tmp_path / "plain.xyz").write_text(f"50\ncomment\n{rows(points, ['O'] * 50)}\n".replace(" 7.0", ""))
    np.testing.assert_array_equal(im.read_points(tmp_path / "plain.xyz"), points)


def test_dimension_conversion(points, tmp_path):
    flat = points.copy()
    flat[:, 2] = 0.25
    np.save(tmp_path / "flat.npy", flat)
    np.testing.assert_array_equal(im.read_points(tmp_path / "flat.npy", dim=2), flat[:, :2])
    np.save(tmp_path / "p.npy", points)
    with pytest.raises(ValueError, match="one plane"):
        im.read_points(tmp_path / "p.npy", dim=2)
    np.save(tmp_path / "p2.npy", points[:, :2])
    assert im.read_points(tmp_path / "p2.npy", dim=3).shape == (50, 3)


def test_bad_point_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        im.read_points(tmp_path / "missing.ply")
    (tmp_path / "p.csv").write_text("1,2,3")
    with pytest.raises(ValueError, match="cannot read .csv"):
        im.read_points(tmp_path / "p.csv")
    (tmp_path / "bad.ply").write_bytes(b"\x00\x01garbage")
    with pytest.raises(ValueError, match="not a readable PLY"):
        im.read_points(tmp_path / "bad.ply")
    (tmp_path / "short.xyz").write_text("10\ncomment\nH 0 0 0\n")
    with pytest.raises(ValueError, match="announces 10 particles"):
        im.read_points(tmp_path / "short.xyz")
    (tmp_path / "words.xyz").write_text("hello\n")
    with pytest.raises(ValueError, match="expected a particle count"):
        im.read_points(tmp_path / "words.xyz")
    (tmp_path / "bad.npy").write_bytes(b"not numpy")
    with pytest.raises(ValueError, match="not a readable"):
        im.read_points(tmp_path / "bad.npy")
    np.save(tmp_path / "nan.npy", np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match="NaN"):
        im.read_points(tmp_path / "nan.npy")
    (tmp_path / "bad.h5").write_bytes(b"nope")
    with pytest.raises(ValueError, match="not a readable .h5"):
        im.read_points(tmp_path / "bad.h5")


def test_h5md_frames(tmp_path):
    case = jaxsph.waterwheel(dim=2, dx=0.1, chunk_length=10, wheel_omega=2.0)
    out = tmp_path / "ww.h5"
    res = jaxsph.simulate(case, t_end=20 * case.config.dt, out=out, frame_every=10, progress=False)
    np.testing.assert_array_equal(im.read_points(out), np.asarray(res.state.fluid.x))
    np.testing.assert_array_equal(im.read_points(out, frame=0), np.asarray(case.state.fluid.x))
    np.testing.assert_array_equal(im.read_points(out, particles="boundary"),
                                  np.asarray(case.state.boundary.x))
    assert im.read_points(out, particles="wheel").shape == case.state.wheel_body.samples.shape
    with pytest.raises(ValueError, match="no /particles/ghost"):
        im.read_points(out, particles="ghost")
    with pytest.raises(IndexError, match="out of range"):
        im.read_points(out, frame=5)


def test_box_and_sphere_meshes(tmp_path):
    dx = 0.05
    box = trimesh.creation.box(extents=[1.0, 0.6, 0.4])
    box.apply_translation([0.5, 0.3, 0.2])
    for suffix in ("stl", "obj", "ply"):  # every mesh format goes through the same loader
        box.export(tmp_path / f"box.{suffix}")
        fluid = im.fluid_from_mesh(tmp_path / f"box.{suffix}", dx)
        assert len(fluid) == 20 * 12 * 8  # a lattice block: one particle per dx³ cell
        np.testing.assert_allclose(fluid.min(0), [dx / 2] * 3, atol=1e-9)
        np.testing.assert_allclose(fluid.max(0), [1 - dx / 2, 0.6 - dx / 2, 0.4 - dx / 2], atol=1e-9)
    walls = im.boundary_from_mesh(tmp_path / "box.stl", dx, layers=2)
    assert len(walls) == 20 * 12 * 8 - 16 * 8 * 4  # two layers inside every face

    r, dx = 0.3, 0.03
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=r)
    shell = im.boundary_from_mesh(sphere, dx, layers=3)
    radius = np.linalg.norm(shell, axis=1)
    surface_r = r * np.cos(math.pi / 5 / 2**4)  # the icosphere's faces sit a little inside r
    assert radius.max() <= r + 1e-9 and radius.min() >= surface_r - 3 * dx - 1e-9
    expected = 4 / 3 * math.pi * (r**3 - (r - 3 * dx) ** 3) / dx**3
    assert abs(len(shell) / expected - 1) < 0.03
    ball = im.fluid_from_mesh(sphere, dx)
    assert abs(len(ball) / (4 / 3 * math.pi * (r - dx / 2) ** 3 / dx**3) - 1) < 0.03
    # 2D: the cross-section z = 0 of a cylinder along z is a disk.
    cyl = trimesh.creation.cylinder(radius=r, height=0.5, sections=128)
    disk = im.fluid_from_mesh(cyl, dx, dim=2)
    assert disk.shape[1] == 2
    assert abs(len(disk) / (math.pi * (r - dx / 2) ** 2 / dx**2) - 1) < 0.03
    ring = im.boundary_from_mesh(cyl, dx, layers=3, dim=2)
    rr = np.linalg.norm(ring, axis=1)
    assert rr.min() >= r - 3 * dx - 1e-3 and rr.max() <= r


def test_bad_meshes(tmp_path):
    open_mesh = trimesh.creation.box()
    open_mesh.update_faces(np.arange(len(open_mesh.faces) - 2))  # drop two triangles
    open_mesh.export(tmp_path / "open.stl")
    with pytest.raises(ValueError, match="not closed"):
        im.boundary_from_mesh(tmp_path / "open.stl", 0.1)
    (tmp_path / "junk.stl").write_bytes(b"\x00" * 10)
    with pytest.raises(ValueError, match="mesh"):
        im.fluid_from_mesh(tmp_path / "junk.stl", 0.1)
    box = trimesh.creation.box(extents=[1, 1, 1])
    box.apply_translation([0, 0, 2])
    with pytest.raises(ValueError, match="does not cut the plane z = 0"):
        im.fluid_from_mesh(box, 0.1, dim=2)
    with pytest.raises(ValueError, match="dx=-1"):
        im.fluid_from_mesh(box, -1)
    with pytest.raises(ValueError, match="layers"):
        im.boundary_from_mesh(box, 0.1, layers=0)
    with pytest.raises(FileNotFoundError):
        im.boundary_from_mesh(tmp_path / "none.obj", 0.1)


def test_mesh_obstacle_holds_back_the_flow(tmp_path):
    """A dam break against an obstacle sampled from a mesh (2D cross-section of a block on the
    floor): no fluid particle gets into the obstacle."""
    dx = 0.04
    block = trimesh.creation.box(extents=[0.2, 0.3, 1.0])
    block.apply_translation([1.3, 0.15, 0.0])
    (tmp_path / "block.stl").write_bytes(block.export(file_type="stl"))
    obstacle = im.boundary_from_mesh(tmp_path / "block.stl", dx, layers=3, dim=2)
    lo, hi = np.zeros(2), np.array([2.0, 1.0])
    walls = tank_walls(lo, hi, dx)
    fluid = fluid_block([0, 0], [0.4, 0.6], dx)
    config = jaxsph.Config(dim=2, dx=dx, dt=1e-3, chunk_length=25)
    params = jaxsph.Params.create(2, viscosity=1e-5, stiffness=5e5)
    case = jaxsph.make_case(fluid, np.concatenate([walls, obstacle]), config, params,
                            tank_lower=lo, tank_upper=hi, v_ref=2 * math.sqrt(9.81 * 0.6))
    res = jaxsph.simulate(case, t_end=0.5, out=tmp_path / "o.h5", progress=False, frame_every=25)
    traj = jaxsph.read_trajectory(tmp_path / "o.h5")
    depth_max = -np.inf
    hit = 0
    for i in range(traj.n_frames):
        x = traj.frame(i)["position"]
        inside = trimesh.proximity.signed_distance(block, np.c_[x, np.zeros(len(x))])
        depth_max = max(depth_max, float(inside.max()))
        hit += int(np.sum(np.abs(x[:, 0] - 1.2) < 2 * dx))  # fluid reaches the obstacle face
    assert hit > 0, "the surge never reached the obstacle"
    assert depth_max < 0.0, f"fluid got {depth_max:.3g} m into the obstacle"
    assert np.isfinite(res.summary["density_error_max"])
