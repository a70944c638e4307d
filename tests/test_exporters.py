"""Exporters: every format is read back by an independent reader (OVITO, gsd, plyfile,
meshio, VTK's own readers — the ``vtk`` wheel —, an XML parser) and compared with the H5MD
frames; frame/particle selection; errors; headless OVITO rendering."""
import sys
import xml.etree.ElementTree as ET

import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.core import rigid
from jaxsph.io.exporters import FORMATS, export_trajectory, parse_frames
from jaxsph.viz.ovito import ovito_render

OMEGA = 2.0  # rad/s, prescribed wheel spin so wheel velocities are not ~0


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Three tiny runs of 3 frames (steps 0, 10, 20): 2D dam break and waterwheel in
    float64 (dx = 0.05), a small 3D dam break in float32 (250 fluid, 3726 wall samples)."""
    folder = tmp_path_factory.mktemp("runs")
    cases = {
        "dambreak2d": jaxsph.dambreak(dim=2, dx=0.05, chunk_length=10),
        "wheel2d": jaxsph.waterwheel(dim=2, dx=0.05, chunk_length=10,
                                     wheel_motion="prescribed", wheel_omega=OMEGA),
        "dambreak3d": jaxsph.dambreak(dim=3, dx=0.1, width=0.5, height=1.0, depth=0.5,
                                      tank_length=1.5, tank_height=1.5, chunk_length=10,
                                      dtype=jnp.float32),
    }
    paths = {}
    for name, case in cases.items():
        paths[name] = folder / f"{name}.h5"
        jaxsph.simulate(case, t_end=20 * case.config.dt, out=paths[name], frame_every=10,
                        progress=False)
    return paths


RUNS = ["dambreak2d", "wheel2d", "dambreak3d"]


def pad3(a):
    a = np.asarray(a, float)
    return np.concatenate([a, np.zeros((len(a), 3 - a.shape[1]))], axis=1)


def expected(traj, i):
    """{set: (position (N,3), velocity (N,3) or None, density, pressure)} of frame i as the
    exporters document them (walls: rest density, zero pressure; boundary at rest)."""
    fr = traj.frame(i)
    rho0 = traj.params["rest_density"]
    out = {"fluid": (pad3(fr["position"]), pad3(fr["velocity"]), fr["density"],
                     fr["pressure"])}
    walls = {"boundary": traj.boundary_position}
    if traj.has_wheel:
        walls["wheel"] = fr["wheel_position"]
    for name, x in walls.items():
        n = len(x)
        v = np.zeros((n, 3)) if name == "boundary" else None  # wheel: checked separately
        out[name] = (pad3(x), v, np.full(n, rho0), np.zeros(n))
    return out


def same(a, b, dtype, rtol=0.0):
    """Bit-equal once rounded to the trajectory's storage type (float32 or float64): text
    formats must print enough digits to round-trip, binary ones must not lose any."""
    np.testing.assert_allclose(np.asarray(a).astype(dtype), np.asarray(b).astype(dtype),
                               rtol=rtol, atol=0)


def ovito_species(particles):
    names = {t.id: t.name for t in particles.particle_types.types}
    return np.array([names[i] for i in np.asarray(particles.particle_types)])


@pytest.mark.parametrize("run", RUNS)
def test_xyz_read_back_by_ovito(runs, run, tmp_path):
    io = pytest.importorskip("ovito.io")
    traj = jaxsph.read_trajectory(runs[run])
    files = export_trajectory(runs[run], "xyz", tmp_path, progress=False)
    assert [f.name for f in files] == [f"frame_{s:08d}.xyz" for s in traj.steps]
    pipeline = io.import_file(str(tmp_path / "frame_*.xyz"))
    assert pipeline.num_frames == traj.n_frames == 3
    dtype = traj.frame(0)["position"].dtype
    # OVITO's XYZ number parser is not correctly rounded: float64 values come back up to
    # 1 ulp off although the file holds all 17 digits. float32 must still be exact.
    rtol = 1e-15 if dtype == np.float64 else 0.0
    for i in range(traj.n_frames):
        data = pipeline.compute(i)
        assert data.attributes["Step"] == traj.steps[i]
        assert data.attributes["Time"] == pytest.approx(traj.times[i], rel=1e-15)
        species = ovito_species(data.particles)
        p = data.particles
        for name, (x, v, rho, pres) in expected(traj, i).items():
            sel = species == name
            assert sel.sum() == len(x), name
            same(p.positions[sel], x, dtype, rtol)
            same(p["density"][sel], rho, dtype, rtol)
            same(p["pressure"][sel], pres, dtype, rtol)
            if v is not None:
                same(p.velocities[sel], v, dtype, rtol)
        assert set(species) == ({"fluid", "boundary", "wheel"} if traj.has_wheel
                                else {"fluid", "boundary"})
        assert not data.cell.pbc[0]
    # ... and the text itself round-trips exactly (numpy's parser is correctly rounded).
    cols = np.loadtxt(files[-1], skiprows=2, usecols=range(1, 9))
    x, v, rho, pres = expected(traj, -1)["fluid"]
    same(cols[:len(x)], np.column_stack([x, v, rho, pres]), dtype)


@pytest.mark.parametrize("run", RUNS)
def test_gsd_read_back_by_gsd_and_ovito(runs, run, tmp_path):
    hoomd = pytest.importorskip("gsd.hoomd")
    io = pytest.importorskip("ovito.io")
    traj = jaxsph.read_trajectory(runs[run])
    (path,) = export_trajectory(runs[run], "gsd", tmp_path, progress=False)
    assert path.name == "trajectory.gsd"
    with hoomd.open(path, "r") as f:
        assert len(f) == traj.n_frames
        for i, frame in enumerate(f):
            assert frame.configuration.step == traj.steps[i]
            assert frame.configuration.dimensions == traj.dim
            assert frame.log["jaxsph/time"][0] == traj.times[i]
            assert list(frame.particles.types) == ["fluid", "boundary", "wheel", "bodies"]
            box = np.asarray(frame.configuration.box[:3])
            assert np.all(np.abs(frame.particles.position) <= box / 2 + 1e-6)
            if traj.dim == 2:
                assert box[2] == 0 and np.all(frame.particles.position[:, 2] == 0)
            for name, (x, v, rho, pres) in expected(traj, i).items():
                sel = frame.particles.typeid == ["fluid", "boundary", "wheel"].index(name)
                assert sel.sum() == len(x), name
                # GSD stores float32: exact float32 of the trajectory's values.
                np.testing.assert_array_equal(frame.particles.position[sel],
                                              x.astype(np.float32))
                np.testing.assert_array_equal(frame.log["particles/density"][sel],
                                              rho.astype(np.float32))
                np.testing.assert_array_equal(frame.log["particles/pressure"][sel],
                                              pres.astype(np.float32))
                if v is not None:
                    np.testing.assert_array_equal(frame.particles.velocity[sel],
                                                  v.astype(np.float32))
    pipeline = io.import_file(str(path))
    assert pipeline.num_frames == traj.n_frames
    data = pipeline.compute(traj.n_frames - 1)
    assert data.attributes["Timestep"] == traj.steps[-1]
    assert data.cell.is2D == (traj.dim == 2)
    fluid = ovito_species(data.particles) == "fluid"
    x, v, rho, pres = expected(traj, -1)["fluid"]
    same(data.particles.positions[fluid], x, np.float32)
    same(data.particles.velocities[fluid], v, np.float32)
    same(data.particles["density"][fluid], rho, np.float32)  # from log/particles/density
    same(data.particles["pressure"][fluid], pres, np.float32)


@pytest.mark.parametrize("run", RUNS)
def test_vtp_read_back_by_ovito_and_pvd_lists_times(runs, run, tmp_path):
    io = pytest.importorskip("ovito.io")
    traj = jaxsph.read_trajectory(runs[run])
    files = export_trajectory(runs[run], "vtp", tmp_path, progress=False)
    sets = ["fluid", "boundary"] + (["wheel"] if traj.has_wheel else [])
    names = {f.name for f in files}
    assert "boundary.vtp" in names and "trajectory.pvd" in names  # boundary written once
    assert len(files) == 2 + (len(sets) - 1) * traj.n_frames
    dtype = traj.frame(0)["position"].dtype
    for name in sets:
        pattern = "boundary.vtp" if name == "boundary" else f"{name}_*.vtp"
        pipeline = io.import_file(str(tmp_path / pattern))
        assert pipeline.num_frames == (1 if name == "boundary" else traj.n_frames)
        for i in range(pipeline.num_frames):
            p = pipeline.compute(i).particles
            x, v, rho, pres = expected(traj, i)[name]
            assert p.count == len(x)
            same(p.positions, x, dtype)
            # OVITO maps the VTK array 'density' onto its standard 'Density' property.
            same(p["Density"], rho, dtype)
            same(p["pressure"], pres, dtype)
            if v is not None:
                same(p["velocity"], v, dtype)
                np.testing.assert_allclose(p["speed"], np.linalg.norm(v, axis=1), rtol=1e-6)
    rows = ET.parse(tmp_path / "trajectory.pvd").getroot().findall("Collection/DataSet")
    assert len(rows) == len(sets) * traj.n_frames
    for k, row in enumerate(rows):
        i, part = divmod(k, len(sets))
        assert float(row.get("timestep")) == traj.times[i]
        assert int(row.get("part")) == part
        step = "" if sets[part] == "boundary" else f"_{traj.steps[i]:08d}"
        assert row.get("file") == f"{sets[part]}{step}.vtp"


@pytest.mark.parametrize("run", RUNS)
def test_ply_read_back_by_plyfile(runs, run, tmp_path):
    plyfile = pytest.importorskip("plyfile")
    traj = jaxsph.read_trajectory(runs[run])
    export_trajectory(runs[run], "ply", tmp_path, progress=False)
    for i in range(traj.n_frames):
        for name, (x, v, rho, pres) in expected(traj, i).items():
            stem = "boundary" if name == "boundary" else f"{name}_{traj.steps[i]:08d}"
            ply = plyfile.PlyData.read(str(tmp_path / f"{stem}.ply"))
            assert ply.text is False and ply.byte_order == "<"
            vert = ply["vertex"].data
            assert vert.dtype.names == ("x", "y", "z", "vx", "vy", "vz", "density", "pressure")
            assert all(vert.dtype[k] == np.dtype("<f4") for k in range(8))
            assert len(vert) == len(x)
            pos = np.stack([vert["x"], vert["y"], vert["z"]], axis=1)
            np.testing.assert_array_equal(pos, x.astype(np.float32))
            np.testing.assert_array_equal(vert["density"], rho.astype(np.float32))
            np.testing.assert_array_equal(vert["pressure"], pres.astype(np.float32))
            if v is not None:
                vel = np.stack([vert["vx"], vert["vy"], vert["vz"]], axis=1)
                np.testing.assert_array_equal(vel, v.astype(np.float32))


@pytest.mark.parametrize("run", RUNS)
def test_legacy_vtk_read_back_by_meshio(runs, run, tmp_path):
    meshio = pytest.importorskip("meshio")
    traj = jaxsph.read_trajectory(runs[run])
    export_trajectory(runs[run], "vtk", tmp_path, progress=False)
    dtype = traj.frame(0)["position"].dtype
    for i in range(traj.n_frames):
        for name, (x, v, rho, pres) in expected(traj, i).items():
            stem = "boundary" if name == "boundary" else f"{name}_{traj.steps[i]:08d}"
            path = tmp_path / f"{stem}.vtk"
            assert path.read_bytes().startswith(b"# vtk DataFile Version 4.2")
            mesh = meshio.read(path)
            same(mesh.points, x, dtype)
            assert mesh.cells[0].type == "vertex"
            np.testing.assert_array_equal(mesh.cells[0].data.ravel(), np.arange(len(x)))
            same(mesh.point_data["density"], rho, dtype)
            same(mesh.point_data["pressure"], pres, dtype)
            if v is not None:
                same(mesh.point_data["velocity"], v, dtype)


VTK_MISSING = "the vtk wheel (pip install vtk, in jaxsph[dev]) reads the VTK files back"
VTK_VERTEX = 1  # vtkCellType.h


def vtk_dataset(reader_class, path):
    """(points (N, 3), {point array: values}, cell types (C,), class name) of ``path`` as
    the VTK reader ``reader_class`` reads it; fails on any VTK error or warning."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonCore import vtkCommand

    errors = []
    reader = reader_class()
    for event in (vtkCommand.ErrorEvent, vtkCommand.WarningEvent):
        reader.AddObserver(event, lambda obj, ev: errors.append(ev))
    reader.SetFileName(str(path))
    reader.Update()
    assert not errors and reader.GetErrorCode() == 0, (path, errors)
    out = reader.GetOutput()
    pd = out.GetPointData()
    arrays = {pd.GetArrayName(k): vtk_to_numpy(pd.GetArray(k))
              for k in range(pd.GetNumberOfArrays())}
    points = (vtk_to_numpy(out.GetPoints().GetData()) if out.GetNumberOfPoints()
              else np.zeros((0, 3)))
    types = np.array([out.GetCellType(k) for k in range(out.GetNumberOfCells())])
    return points, arrays, types, out.GetClassName()


def check_vtk_arrays(points, arrays, want, dtype):
    """``points`` and the point arrays equal ``expected(traj, i)[set]`` in the run's dtype."""
    x, v, rho, pres = want
    assert points.shape == x.shape
    same(points, x, dtype)
    assert sorted(arrays) == ["density", "pressure", "speed", "velocity"]
    assert arrays["velocity"].shape == x.shape and arrays["density"].shape == (len(x),)
    assert all(a.dtype == dtype for a in arrays.values())  # float32 stays float32
    same(arrays["density"], rho, dtype)
    same(arrays["pressure"], pres, dtype)
    if v is not None:
        same(arrays["velocity"], v, dtype)
    np.testing.assert_allclose(arrays["speed"], np.linalg.norm(arrays["velocity"], axis=1),
                               rtol=1e-6, atol=0)


@pytest.mark.parametrize("fmt", ["vtp", "vtu"])
@pytest.mark.parametrize("run", RUNS)
def test_vtk_xml_and_pvd_read_back_by_vtk(runs, run, fmt, tmp_path):
    """Every .vtp/.vtu through VTK's XML readers (the type's own and the generic one), and
    the .pvd: VTK has no PVD reader (ParaView's vtkPVDReader is not in the vtk wheel), so
    VTK's XML parser reads it and every DataSet it lists is read with VTK's readers."""
    pytest.importorskip("vtkmodules.vtkIOXML", reason=VTK_MISSING)
    from vtkmodules.vtkIOXML import (vtkXMLGenericDataObjectReader, vtkXMLPolyDataReader,
                                     vtkXMLUnstructuredGridReader)
    from vtkmodules.vtkIOXMLParser import vtkXMLDataParser

    own, kind = {"vtp": (vtkXMLPolyDataReader, "vtkPolyData"),
                 "vtu": (vtkXMLUnstructuredGridReader, "vtkUnstructuredGrid")}[fmt]
    traj = jaxsph.read_trajectory(runs[run])
    files = export_trajectory(runs[run], fmt, tmp_path, progress=False)
    sets = ["fluid", "boundary"] + (["wheel"] if traj.has_wheel else [])
    want_names = [f"boundary.{fmt}", "trajectory.pvd"] + [
        f"{s}_{step:08d}.{fmt}" for step in traj.steps for s in sets if s != "boundary"]
    assert sorted(f.name for f in files) == sorted(want_names)  # boundary written once
    dtype = traj.frame(0)["position"].dtype

    parser = vtkXMLDataParser()
    parser.SetFileName(str(tmp_path / "trajectory.pvd"))
    assert parser.Parse() == 1
    root = parser.GetRootElement()
    assert root.GetName() == "VTKFile" and root.GetAttribute("type") == "Collection"
    collection = root.GetNestedElement(0)
    rows = [collection.GetNestedElement(k) for k in range(collection.GetNumberOfNestedElements())]
    assert len(rows) == len(sets) * traj.n_frames
    for k, row in enumerate(rows):
        i, part = divmod(k, len(sets))
        assert row.GetName() == "DataSet" and int(row.GetAttribute("part")) == part
        assert float(row.GetAttribute("timestep")) == traj.times[i]
        path = tmp_path / row.GetAttribute("file")
        assert path.is_file() and path.suffix == f".{fmt}"
        want = expected(traj, i)[sets[part]]
        for reader in (own, vtkXMLGenericDataObjectReader):
            points, arrays, types, name = vtk_dataset(reader, path)
            assert name == kind
            np.testing.assert_array_equal(types, np.full(len(want[0]), VTK_VERTEX))
            check_vtk_arrays(points, arrays, want, dtype)


@pytest.mark.parametrize("run", RUNS)
def test_legacy_vtk_read_back_by_vtk(runs, run, tmp_path):
    pytest.importorskip("vtkmodules.vtkIOLegacy", reason=VTK_MISSING)
    pytest.importorskip("meshio")  # writes the legacy files
    from vtkmodules.vtkIOLegacy import vtkUnstructuredGridReader

    traj = jaxsph.read_trajectory(runs[run])
    export_trajectory(runs[run], "vtk", tmp_path, progress=False)
    dtype = traj.frame(0)["position"].dtype
    for i in range(traj.n_frames):
        for name, want in expected(traj, i).items():
            stem = "boundary" if name == "boundary" else f"{name}_{traj.steps[i]:08d}"
            points, arrays, types, kind = vtk_dataset(vtkUnstructuredGridReader,
                                                      tmp_path / f"{stem}.vtk")
            assert kind == "vtkUnstructuredGrid"
            np.testing.assert_array_equal(types, np.full(len(want[0]), VTK_VERTEX))
            check_vtk_arrays(points, arrays, want, dtype)


def test_cli_export_vtu_is_read_by_meshio(runs, tmp_path, monkeypatch, capsys):
    """What the user typed: `jaxsph export run.h5 --format vtu --out DIR`, then
    meshio.read of a frame, which for the .vtp says "Could not deduce file format"."""
    meshio = pytest.importorskip("meshio")
    from jaxsph.cli import main

    run = "wheel2d"
    traj = jaxsph.read_trajectory(runs[run])
    monkeypatch.chdir(tmp_path)
    for fmt in ("vtu", "vtp"):
        assert main(["export", str(runs[run]), "--format", fmt, "--out", fmt, "--quiet"]) == 0
    assert "wrote" in capsys.readouterr().out
    dtype = traj.frame(0)["position"].dtype
    for i in range(traj.n_frames):
        for name, (x, v, rho, pres) in expected(traj, i).items():
            stem = "boundary" if name == "boundary" else f"{name}_{traj.steps[i]:08d}"
            mesh = meshio.read(tmp_path / "vtu" / f"{stem}.vtu")
            same(mesh.points, x, dtype)
            assert [c.type for c in mesh.cells] == ["vertex"]
            np.testing.assert_array_equal(mesh.cells[0].data.ravel(), np.arange(len(x)))
            assert sorted(mesh.point_data) == ["density", "pressure", "speed", "velocity"]
            same(mesh.point_data["density"], rho, dtype)
            same(mesh.point_data["pressure"], pres, dtype)
            if v is not None:
                same(mesh.point_data["velocity"], v, dtype)
    # why .vtu exists: meshio 5.3 (the newest) has no .vtp reader
    with pytest.raises(meshio.ReadError, match="Could not deduce file format"):
        meshio.read(tmp_path / "vtp" / "boundary.vtp")


def test_wheel_velocity_is_the_rigid_rotation(runs, tmp_path):
    """Exported wheel velocities equal the solver's own sample kinematics ω ẑ × R(θ) s_b."""
    io = pytest.importorskip("ovito.io")
    import h5py

    traj = jaxsph.read_trajectory(runs["wheel2d"])
    export_trajectory(runs["wheel2d"], "xyz", tmp_path, frames="-1", progress=False)
    steps, _, angle = traj.observable("wheel/angle")
    theta = angle[list(steps).index(traj.steps[-1])]
    with h5py.File(runs["wheel2d"], "r") as f:
        body = rigid.RigidBody(samples=f["particles/wheel/body_samples"][()],
                               volume=f["particles/wheel/volume"][()],
                               axle=f["particles/wheel/axle"][()])
    want = pad3(rigid.sample_velocities(body, theta, OMEGA))
    data = io.import_file(str(tmp_path / f"frame_{traj.steps[-1]:08d}.xyz")).compute()
    got = data.particles.velocities[ovito_species(data.particles) == "wheel"]
    assert np.abs(want).max() > 0.5  # the wheel really turns
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_frame_and_particle_selection(runs, tmp_path):
    traj = jaxsph.read_trajectory(runs["wheel2d"])
    files = export_trajectory(runs["wheel2d"], "ply", tmp_path / "a", frames="0,-1",
                              particles="fluid,wheel", progress=False)
    assert [f.name for f in files] == [f"{s}_{traj.steps[i]:08d}.ply" for i in (0, -1)
                                       for s in ("fluid", "wheel")]
    files = export_trajectory(runs["wheel2d"], "xyz", tmp_path / "b", frames="1:",
                              particles=("boundary",), progress=False)
    assert [f.name for f in files] == [f"frame_{s:08d}.xyz" for s in traj.steps[1:]]
    assert int(files[0].read_text().split("\n", 1)[0]) == len(traj.boundary_position)
    # Default sets on a file without a wheel: fluid and boundary, no error.
    files = export_trajectory(runs["dambreak2d"], "vtk", tmp_path / "c", frames=0,
                              progress=False)
    assert sorted(f.name for f in files) == ["boundary.vtk", "fluid_00000000.vtk"]
    with pytest.raises(ValueError, match="has no wheel"):
        export_trajectory(runs["dambreak2d"], "vtk", tmp_path / "d", particles=["wheel"])
    with pytest.raises(ValueError, match="choose from fluid, boundary, wheel"):
        export_trajectory(runs["dambreak2d"], "vtk", tmp_path / "d", particles="water")


def test_bad_format_and_missing_file(runs, tmp_path):
    with pytest.raises(ValueError, match="unknown export format 'obj'.*" + ", ".join(FORMATS)):
        export_trajectory(runs["dambreak2d"], "obj", tmp_path)
    with pytest.raises(FileNotFoundError, match="nope.h5"):
        export_trajectory(tmp_path / "nope.h5", "xyz", tmp_path)
    not_h5 = tmp_path / "bad.h5"
    not_h5.write_text("not hdf5")
    with pytest.raises(OSError, match="cannot read"):
        export_trajectory(not_h5, "xyz", tmp_path)
    with pytest.raises(ValueError, match="frame 3 out of range"):
        export_trajectory(runs["dambreak2d"], "xyz", tmp_path, frames="3")
    assert not list(tmp_path.glob("*.xyz"))


@pytest.mark.parametrize("spec, want", [
    (None, [0, 1, 2, 3, 4]), ("all", [0, 1, 2, 3, 4]), (" ALL ", [0, 1, 2, 3, 4]),
    ("2", [2]), ("-1", [4]), (-5, [0]), (":", [0, 1, 2, 3, 4]), ("1:3", [1, 2]),
    ("::2", [0, 2, 4]), ("::-1", [4, 3, 2, 1, 0]), ("-2:", [3, 4]), ("3:100", [3, 4]),
    ("0,3,-1", [0, 3, 4]), ("0:2, 4", [0, 1, 4]), ("1,1,-4", [1]), ([0, -1], [0, 4]),
])
def test_parse_frames(spec, want):
    assert parse_frames(spec, 5) == want


@pytest.mark.parametrize("spec, message", [
    ("5", "frame 5 out of range: the file holds 5 frames"), ("-6", "frame -6 out of range"),
    ("x", "bad frame 'x'"), ("1.5", "bad frame '1.5'"), ("0,,1", "bad frame ''"),
    ("::0", "bad frame slice '::0'"), ("1:2:3:4", "bad frame slice"),
    ("a:b", "bad frame slice 'a:b'"), ("3:1", "selects no frames"),
])
def test_parse_frames_errors(spec, message):
    with pytest.raises(ValueError, match=message) as err:
        parse_frames(spec, 5)
    assert "valid indices 0..4 or -5..-1" in str(err.value)
    with pytest.raises(ValueError, match="holds 0 frames"):
        parse_frames(None, 0)


def _vulkan_available() -> bool:
    """A Vulkan loader and at least one driver (ICD), e.g. Mesa's software lavapipe."""
    import ctypes.util
    import glob

    icds = glob.glob("/usr/share/vulkan/icd.d/*.json") + glob.glob("/etc/vulkan/icd.d/*.json")
    return ctypes.util.find_library("vulkan") is not None and bool(icds)


@pytest.mark.parametrize("run, fmt, pattern, color_by", [
    ("wheel2d", "xyz", "frame_*.xyz", "species"),
    ("dambreak3d", "gsd", "trajectory.gsd", "speed"),
    ("dambreak2d", "vtp", "fluid_*.vtp", "speed"),
])
def test_ovito_render_writes_png(runs, run, fmt, pattern, color_by, tmp_path):
    pytest.importorskip("ovito")
    if not _vulkan_available():
        pytest.skip("OVITO renders through Vulkan, even in software: apt install libvulkan1 "
                    "mesa-vulkan-drivers (.ci/run does)")
    image = pytest.importorskip("matplotlib.image")
    export_trajectory(runs[run], fmt, tmp_path, progress=False)
    out = ovito_render(tmp_path / pattern, tmp_path / "frame.png", size=(160, 120),
                       color_by=color_by, frame=-1)
    img = image.imread(out)
    assert img.shape[:2] == (120, 160)
    rgb = img[..., :3].reshape(-1, 3)
    background = np.all(rgb > 0.99, axis=1)
    assert 0.02 < 1 - background.mean() < 0.98  # particles drawn, and fitted in the frame
    assert len(np.unique(np.round(rgb[~background], 1), axis=0)) > 3  # shaded / coloured
    with pytest.raises(ValueError, match="color_by"):
        ovito_render(tmp_path / pattern, tmp_path / "x.png", color_by="pressure")


def test_missing_optional_packages_name_the_extra(runs, tmp_path, monkeypatch):
    for name in ("gsd", "gsd.hoomd", "ovito", "ovito.io", "ovito.vis", "ovito.modifiers"):
        monkeypatch.setitem(sys.modules, name, None)  # None in sys.modules blocks the import
    with pytest.raises(ImportError, match=r"exporting gsd needs the 'gsd' package: .*export"):
        export_trajectory(runs["dambreak2d"], "gsd", tmp_path, progress=False)
    assert not list(tmp_path.iterdir())
    with pytest.raises(ImportError, match=r"needs the OVITO Python module: .*jaxsph\[ovito\]"):
        ovito_render(tmp_path / "frame_*.xyz", tmp_path / "x.png")
