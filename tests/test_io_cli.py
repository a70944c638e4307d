"""The documented command-line path: run → export (OVITO) → surface → movie → Blender script."""
import numpy as np
import pytest

import jaxsph
from jaxsph.cli import main


@pytest.fixture(scope="module")
def wheel_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("io_cli")
    out = d / "ww.h5"
    assert main(["run", "waterwheel", "--dx", "0.1", "--t-end", "0.25", "--out", str(out),
                 "--quiet", "--no-plot", "--wheel-omega", "3"]) == 0
    return out


@pytest.mark.heavy  # the docs' exports guide runs this path (run, export,
# surface, render, blender-script) by default in tests/test_docs.py
def test_run_to_ovito_surface_movie_and_blender(wheel_run, tmp_path, capsys):
    traj = jaxsph.read_trajectory(wheel_run)
    assert main(["info", str(wheel_run)]) == 0
    info = capsys.readouterr().out
    assert f"frames: {traj.n_frames}" in info and "wheel samples" in info
    assert f"resumable from {traj.n_frames} frames" in info and "viscosity" in info

    # OVITO-readable particles (extended XYZ, every frame)
    assert main(["export", str(wheel_run), "--format", "xyz", "--out", str(tmp_path / "xyz"),
                 "--quiet"]) == 0
    files = sorted((tmp_path / "xyz").glob("frame_*.xyz"))
    assert len(files) == traj.n_frames
    ovito_io = pytest.importorskip("ovito.io")
    pipeline = ovito_io.import_file(str(tmp_path / "xyz" / "frame_*.xyz"))
    assert pipeline.source.num_frames == traj.n_frames
    data = pipeline.compute(traj.n_frames - 1)
    n_wheel = len(traj.frame(-1)["wheel_position"])
    assert data.particles.count == traj.n_fluid + len(traj.boundary_position) + n_wheel

    # splashsurf / Blender particle files for the last frame only, fluid only
    assert main(["export", str(wheel_run), "--format", "ply", "--out", str(tmp_path / "ply"),
                 "--frames", "-1", "--particles", "fluid", "--quiet"]) == 0
    assert [p.name for p in (tmp_path / "ply").iterdir()] == [f"fluid_{traj.steps[-1]:08d}.ply"]

    # 2D surfaces: closed contour lines per frame
    assert main(["surface", str(wheel_run), "--out", str(tmp_path / "surf"), "--quiet"]) == 0
    surfaces = sorted((tmp_path / "surf").glob("surface_*.obj"))
    assert len(surfaces) == traj.n_frames
    assert any(line.startswith("l ") for line in surfaces[0].read_text().splitlines())

    # a movie coloured by pressure, and the diagnostics pictures
    assert main(["render", str(wheel_run), "--out", str(tmp_path / "m.mp4"), "--color-by",
                 "pressure", "--quiet"]) == 0
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    n_frames, _ = imageio_ffmpeg.count_frames_and_secs(str(tmp_path / "m.mp4"))
    assert n_frames == traj.n_frames
    assert main(["plot", str(wheel_run), "--out", str(tmp_path / "plots")]) == 0
    for name in ("ww_snapshots.png", "ww_diagnostics.png", "ww_wheel.png"):
        assert (tmp_path / "plots" / name).stat().st_size > 10_000

    # a Blender script over the surface sequence
    assert main(["blender-script", str(tmp_path / "surf"), "--out", str(tmp_path / "r.py"),
                 "--samples", "4"]) == 0
    script = (tmp_path / "r.py").read_text()
    compile(script, "r.py", "exec")
    assert all(str(s) in script for s in surfaces)


def test_3d_surface_meshes_for_blender(tmp_path):
    pytest.importorskip("pysplashsurf")
    plyfile = pytest.importorskip("plyfile")
    out = tmp_path / "db3.h5"
    assert main(["run", "dambreak", "--dim", "3", "--dx", "0.1", "--t-end", "0.05", "--out",
                 str(out), "--quiet", "--no-plot"]) == 0
    assert main(["surface", str(out), "--out", str(tmp_path / "m"), "--format", "ply",
                 "--frames", "0", "--quiet"]) == 0
    (mesh,) = (tmp_path / "m").glob("surface_*.ply")
    ply = plyfile.PlyData.read(str(mesh))
    faces = ply["face"].data["vertex_indices"]
    assert len(faces) > 100 and np.asarray(faces[0]).dtype == np.int32
    assert main(["blender-script", str(tmp_path / "m"), "--out", str(tmp_path / "b.py")]) == 0
    assert str(mesh) in (tmp_path / "b.py").read_text()

    # 3D snapshots show a mid-depth slab: the side walls (z = ends) are not drawn over it
    from jaxsph.viz import plotting

    traj = jaxsph.read_trajectory(out)
    plt = plotting.pyplot()
    fig, ax = plt.subplots()
    plotting.draw_frame(ax, traj, -1)
    walls, fluid = (len(col.get_offsets()) for col in ax.collections[:2])
    lo, hi = plotting.slab(traj)
    z_b, z_f = traj.boundary_position[:, 2], traj.frame(-1)["position"][:, 2]
    assert walls == np.sum((z_b >= lo) & (z_b <= hi)) < 0.5 * len(z_b)
    assert 0 < fluid == np.sum((z_f >= lo) & (z_f <= hi)) < len(z_f)
    assert "slab z" in ax.get_title()
    plt.close(fig)


def test_io_commands_reject_bad_input(wheel_run, tmp_path, capsys):
    assert main(["export", str(wheel_run), "--format", "stl", "--out", str(tmp_path)]) == 2
    assert "stl" in capsys.readouterr().err
    assert main(["export", str(wheel_run), "--format", "xyz", "--out", str(tmp_path),
                 "--frames", "99"]) == 2
    assert "out of range" in capsys.readouterr().err
    assert main(["surface", str(tmp_path / "missing.h5"), "--out", str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["render", str(wheel_run), "--out", str(tmp_path / "m.avi")]) == 2
    assert main(["render", str(wheel_run), "--out", str(tmp_path / "m.gif"),
                 "--color-by", "vorticity"]) == 2
    assert "color_by" in capsys.readouterr().err
    assert main(["blender-script", str(tmp_path / "nothing"), "--out", str(tmp_path / "x.py")]) == 2
