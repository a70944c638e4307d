"""The post-processing commands and argument parsing: each test types what the
user typed (the CLI's defaults included) and expects a result or exit 2 with a one-line
message that names the bad value — never a traceback, never an error after the work."""
import time

import numpy as np
import pytest

import jaxsph
from jaxsph.cli import main
from jaxsph.io.exporters import parse_frames
from jaxsph.scenes.scenefile import Scene
from jaxsph.viz import plotting
from jaxsph.viz.surface import reconstruct_surfaces


@pytest.fixture(scope="module")
def run_h5(tmp_path_factory):
    """The issue's setup: ``jaxsph run dambreak --dx 0.1 --t-end 0.02 --out run.h5 --no-plot``."""
    out = tmp_path_factory.mktemp("defects") / "run.h5"
    assert main(["run", "dambreak", "--dx", "0.1", "--t-end", "0.02", "--out", str(out),
                 "--no-plot", "--quiet"]) == 0
    return out


def error_line(capsys):
    """The stderr of the last command: exactly one line, a jaxsph error (no traceback)."""
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1 and "error" in lines[0], err
    return lines[0]


def parse_error(capsys, argv):
    """argparse errors exit 2 (SystemExit) with one line naming the option."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    return error_line(capsys)


# --------------------------------------------------------------------------- D4 export
def test_export_default_particles_work_on_a_dambreak_file(run_h5, tmp_path, capsys):
    assert main(["export", str(run_h5), "--format", "xyz", "--out", str(tmp_path / "ex")]) == 0
    files = sorted((tmp_path / "ex").glob("frame_*.xyz"))
    assert files
    species = {line.split()[0] for line in files[0].read_text().splitlines()[2:]}
    assert species == {"fluid", "boundary"}
    capsys.readouterr()
    # naming the wheel on a wheel-less file stays an error
    assert main(["export", str(run_h5), "--format", "xyz", "--out", str(tmp_path / "w"),
                 "--particles", "wheel"]) == 2
    assert "has no wheel" in error_line(capsys)
    assert not (tmp_path / "w").exists()


def test_export_bad_outputs_and_frames(run_h5, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["export", str(run_h5), "--format", "xyz", "--out", str(afile)]) == 2
    assert "is a file, not a folder" in error_line(capsys)
    assert main(["export", str(run_h5), "--format", "xyz", "--out", "/proc/jaxsph/ex"]) == 2
    assert "cannot write" in error_line(capsys)
    assert main(["export", str(run_h5), "--format", "xyz", "--out", str(tmp_path / "e"),
                 "--particles", ""]) == 2
    assert "particle sets" in error_line(capsys)
    with pytest.raises(ValueError, match="whole numbers"):
        parse_frames([0, 1.5], 3)
    with pytest.raises(ValueError, match="selects no frames"):
        parse_frames([], 3)
    with pytest.raises(ValueError, match="bad frames"):
        parse_frames(1.5, 3)


# --------------------------------------------------------------------------- D5 surface (2D)
@pytest.mark.parametrize("option", [["--iso", "0.6"], ["--particle-radius", "0.05"],
                                    ["--smoothing-length", "2"], ["--cube-size", "0.5"]])
def test_surface_options_work_in_2d(run_h5, tmp_path, capsys, option):
    out = tmp_path / "s"
    assert main(["surface", str(run_h5), "--out", str(out), *option, "--quiet"]) == 0
    assert "Traceback" not in capsys.readouterr().err
    assert sorted(out.glob("surface_*.obj"))


def test_surface_options_mean_in_2d_what_they_mean_in_3d(run_h5, tmp_path):
    def vertices(**options):
        (f,) = reconstruct_surfaces(run_h5, tmp_path / str(len(options)) / str(options),
                                    frames="0", progress=False, **options)
        return np.array([[float(v) for v in ln.split()[1:3]]
                         for ln in f.read_text().splitlines() if ln.startswith("v ")])

    plain = vertices()
    # the defaults are the 2D defaults: r = dx/2, the file's support, cell dx/2, level 0.5
    np.testing.assert_array_equal(vertices(particle_radius=0.05, cube_size=1.0,
                                           smoothing_length=2.0, iso_surface_threshold=0.5),
                                  plain)
    # a higher iso level draws the contour inside the lower one's
    assert np.ptp(vertices(iso_surface_threshold=0.9)[:, 0]) < np.ptp(plain[:, 0])
    # a finer cell gives more vertices
    assert len(vertices(cube_size=0.5)) > len(plain)
    with pytest.raises(ValueError, match="smoothing_iters.*3D"):
        reconstruct_surfaces(run_h5, tmp_path / "x", smoothing_iters=3, progress=False)
    with pytest.raises(ValueError, match="iso_surface_threshold or level"):
        reconstruct_surfaces(run_h5, tmp_path / "x", iso_surface_threshold=0.5, level=0.5,
                             progress=False)


@pytest.mark.parametrize("option, value, message", [
    ("--iso", "nan", "--iso nan is invalid"), ("--iso", "0", "--iso 0 is invalid"),
    ("--particle-radius", "-1", "--particle-radius -1 is invalid"),
    ("--smoothing-length", "inf", "--smoothing-length inf is invalid"),
    ("--cube-size", "-1e-3", "--cube-size -0.001 is invalid"),
    # too fine a grid / too wide a kernel: refused at once, not a hang or bad_alloc
    ("--cube-size", "1e-9", "--cube-size"), ("--smoothing-length", "1e9", "--smoothing-length"),
])
def test_surface_bad_values(run_h5, tmp_path, capsys, option, value, message):
    assert main(["surface", str(run_h5), "--out", str(tmp_path / "s"), option, value,
                 "--quiet"]) == 2
    assert message in error_line(capsys)
    assert not list((tmp_path / "s").glob("*.obj"))


# --------------------------------------------------------------------------- D11 render
@pytest.mark.parametrize("argv, message", [
    (["--fps", "0"], "fps=0 is invalid"), (["--fps=-5"], "fps=-5 is invalid"),
    (["--fps", "nan"], "fps=nan is invalid"), (["--fps", "1000"], "≤ 100 for a .gif"),
    (["--color-by", "vorticity"], "color_by='vorticity'"),
    (["--frames", "7"], "frame 7 out of range"),
])
def test_render_checks_before_drawing(run_h5, tmp_path, capsys, monkeypatch, argv, message):
    drawn = []
    monkeypatch.setattr(plotting, "draw_frame", lambda *a, **k: drawn.append(a))
    out = tmp_path / "m.gif"
    assert main(["render", str(run_h5), "--out", str(out), *argv]) == 2
    assert message in error_line(capsys)
    assert not drawn and not out.exists()


def test_animate_validates_for_python_users(run_h5, tmp_path):
    traj = jaxsph.read_trajectory(run_h5)
    for fps in (0, -5, float("nan"), float("inf"), "fast", None):
        with pytest.raises(ValueError, match="fps="):
            plotting.animate(traj, tmp_path / "m.gif", fps=fps)
    for frames in ([7], [0.5], []):
        with pytest.raises(ValueError, match="frame"):
            plotting.animate(traj, tmp_path / "m.gif", frames=frames)
    with pytest.raises(ValueError, match="max_frames"):
        plotting.animate(traj, tmp_path / "m.gif", max_frames=0)
    assert not (tmp_path / "m.gif").exists()
    # frames as a string, as on the command line
    assert plotting.animate(traj, tmp_path / "m.gif", frames="-1", fps=2).stat().st_size > 0


# --------------------------------------------------------------------------- D21 outputs first
@pytest.mark.parametrize("bad, message", [
    (["--movie", "x.avi"], "--movie: animation"),
    (["--movie", "/proc/jaxsph/x.gif"], "cannot write"),
    (["--out", "/proc/jaxsph/run.h5"], "--out /proc/jaxsph/run.h5: cannot write"),
])
def test_outputs_are_checked_before_the_run(tmp_path, capsys, monkeypatch, bad, message):
    import jaxsph.run.simulate as sim

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sim, "simulate", lambda *a, **k: pytest.fail("the run started"))
    argv = ["run", "dambreak", "--dx", "0.1", "--t-end", "0.02", "--out", "run.h5", *bad]
    start = time.perf_counter()
    assert main(argv) == 2
    assert message in error_line(capsys)
    assert time.perf_counter() - start < 10
    assert not (tmp_path / "run.h5").exists()


def test_out_that_is_a_folder(tmp_path, capsys, monkeypatch):
    import jaxsph.run.simulate as sim

    monkeypatch.setattr(sim, "simulate", lambda *a, **k: pytest.fail("the run started"))
    assert main(["run", "dambreak", "--dx", "0.1", "--out", str(tmp_path), "--no-plot"]) == 2
    assert "is a folder: give a file name" in error_line(capsys)


# --------------------------------------------------------------------------- D24 negative numbers
@pytest.mark.parametrize("argv, messages", [
    (["--viscosity", "-1e-3"], ("--viscosity", "viscosity=-0.001", ">= 0")),
    (["--viscosity", "-inf"], ("--viscosity", "viscosity=-inf")),
    (["--dx", "-1E-2"], ("--dx", "dx=-0.01", "positive")),
])
def test_negative_numbers_are_values(tmp_path, capsys, argv, messages):
    assert main(["run", "dambreak", *argv, "--out", str(tmp_path / "r.h5"), "--no-plot"]) == 2
    err = error_line(capsys)
    assert "expected one argument" not in err
    for m in messages:
        assert m in err


def test_negative_vector_components_and_one_line_parse_errors(tmp_path, capsys):
    out = tmp_path / "g.h5"
    assert main(["run", "dambreak", "--dx", "0.1", "--t-end", "0.02", "--gravity", "0", "-9.81e0",
                 "--out", str(out), "--no-plot", "--quiet"]) == 0
    assert jaxsph.read_trajectory(out).params["gravity"] == pytest.approx([0.0, -9.81])
    capsys.readouterr()
    assert "--dx" in parse_error(capsys, ["run", "dambreak", "--dx", "abc"])
    assert "--fps" in parse_error(capsys, ["render", "x.h5", "--out", "m.gif", "--fps", "x"])
    assert "--nonsense" in parse_error(capsys, ["run", "dambreak", "--nonsense"])


# --------------------------------------------------------------------------- D10, D8 (with scenes)
def test_huge_iterations_is_a_message(tmp_path, capsys):
    assert main(["run", "dambreak", "--dx", "0.1", "--t-end", "0.02", "--iterations",
                 "100000000000", "--out", str(tmp_path / "r.h5"), "--no-plot", "--quiet"]) == 2
    assert "iterations" in error_line(capsys)


def test_particle_count_and_memory_estimate_first(tmp_path, capsys):
    assert main(["run", "dambreak", "--dx", "0.1", "--t-end", "0.02", "--out",
                 str(tmp_path / "r.h5"), "--no-plot", "--quiet"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "200 fluid + 486 boundary particles" in first and "memory" in first


def test_too_big_is_refused_before_building(tmp_path, capsys):
    # The contract with the scenes layer: Scene.estimate() is cheap; build() refuses.
    assert hasattr(Scene, "estimate"), "Scene.estimate (the memory estimate) is missing"
    start = time.perf_counter()
    # 2D at dx = 50 µm: about 8·10⁸ particles, terabytes — beyond any machine's memory
    assert main(["run", "dambreak", "--dx", "0.00005", "--out", str(tmp_path / "r.h5"),
                 "--no-plot", "--quiet"]) == 2
    out, err = capsys.readouterr()
    assert time.perf_counter() - start < 30
    assert "particles" in out and "memory" in out
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "--force" in err


# --------------------------------------------------------------------------- other outputs
def test_plot_and_blender_script_outputs_are_checked_first(run_h5, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["plot", str(run_h5), "--out", str(afile)]) == 2
    assert "is a file, not a folder" in error_line(capsys)
    assert main(["plot", str(run_h5), "--out", str(tmp_path / "p"), "--color-by", "x"]) == 2
    assert "--color-by" in error_line(capsys)
    assert not (tmp_path / "p").exists()
    surf = tmp_path / "surf"
    assert main(["surface", str(run_h5), "--out", str(surf), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["blender-script", str(surf), "--out", "/proc/jaxsph/r.py"]) == 2
    assert "script /proc/jaxsph/r.py: cannot write" in error_line(capsys)
    assert main(["blender-script", str(surf), "--out", str(afile / "r.py")]) == 2
    assert "is a file, not a folder" in error_line(capsys)
    assert main(["blender-script", str(surf), "--out", str(tmp_path / "r.py"), "--render-dir",
                 str(afile)]) == 2
    assert "render folder" in error_line(capsys)


def test_surface_grids_too_fine_are_refused_at_once():
    from jaxsph.viz.surface import contour_2d, surface_mesh

    pytest.importorskip("pysplashsurf")
    rng = np.random.default_rng(0)
    cube = rng.uniform(0.0, 1.0, (200, 3))
    start = time.perf_counter()
    with pytest.raises(ValueError, match="grid cells|cells along an axis"):
        surface_mesh(cube, 0.1, cube_size=1e-6)
    with pytest.raises(ValueError, match="kernel support spans"):
        surface_mesh(cube, 0.1, smoothing_length=1e4)
    with pytest.raises(ValueError, match="nodes"):
        contour_2d(cube[:, :2] * 1e4, 0.1)
    assert time.perf_counter() - start < 5
