"""The command line as a user types it, in three parts:

1. every subcommand as a newcomer types it: in an empty folder, with its defaults (only the
   arguments a command requires, and a small --dx/--t-end to keep the run short). On a
   fresh clone the README's first command failed because ``runs/`` did not exist while
   every test passed in prepared folders; these tests start where a user starts;
2. the post-processing commands and argument parsing: a result, or exit 2 with a one-line
   message that names the bad value — never a traceback, never an error after the work;
3. resume, repair and the file checks: a result, or exit 2 with one line that says what
   is wrong.
"""
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

import jaxsph
from jaxsph.cli import main
from jaxsph.io.exporters import parse_frames
from jaxsph.scenes.scenefile import Scene
from jaxsph.viz import plotting
from jaxsph.viz.surface import reconstruct_surfaces


# --------------------------------------------------------------- 1. defaults, empty folder
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def empty(tmp_path_factory):
    """An empty folder holding, after the first command, only what ``jaxsph run`` made."""
    folder = tmp_path_factory.mktemp("newcomer")
    assert not any(folder.iterdir())
    return folder


@pytest.fixture(scope="module")
def default_run(empty):
    """``jaxsph run dambreak`` with its default --out (runs/dambreak.h5) and pictures."""
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(empty)
        assert main(["run", "dambreak", "--dx", "0.2", "--t-end", "0.05", "--quiet"]) == 0
    return empty


def in_folder(monkeypatch, folder, argv, capsys):
    monkeypatch.chdir(folder)
    rc = main(argv)
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "Traceback" not in captured.err
    return captured.out


def test_run_with_default_out_creates_runs_folder(default_run):
    runs = default_run / "runs"
    for name in ("dambreak.h5", "dambreak.png", "dambreak_front.png", "dambreak.gif"):
        assert (runs / name).stat().st_size > 0, name
    traj = jaxsph.read_trajectory(runs / "dambreak.h5")
    assert traj.status == "completed" and traj.n_frames >= 2


@pytest.mark.parametrize("out", ["deep/er/run.h5", "runs2/x.h5"])
def test_run_out_in_missing_folders(tmp_path, monkeypatch, capsys, out):
    in_folder(monkeypatch, tmp_path, ["run", "dambreak", "--dx", "0.2", "--t-end", "0.01",
                                      "--no-plot", "--quiet", "--out", out], capsys)
    assert jaxsph.read_trajectory(tmp_path / out).status == "completed"


def test_unwritable_out_folder_is_refused_before_building(tmp_path, monkeypatch, capsys):
    """The output folder is checked (creatable, writable) before the case is built."""
    (tmp_path / "afile").write_text("x")
    monkeypatch.chdir(tmp_path)
    assert main(["run", "dambreak", "--dx", "0.2", "--t-end", "0.01", "--no-plot",
                 "--out", "afile/sub/run.h5"]) == 2
    captured = capsys.readouterr()
    assert "afile" in captured.err and "not a folder" in captured.err
    assert "building" not in captured.out  # refused before the case was built


def test_scene_file_run_with_default_out(tmp_path, monkeypatch, capsys):
    text = in_folder(monkeypatch, tmp_path, ["scene", "dambreak"], capsys)
    (tmp_path / "my.toml").write_text(text)
    in_folder(monkeypatch, tmp_path, ["run", "my.toml", "--dx", "0.2", "--t-end", "0.01",
                                      "--no-plot", "--quiet"], capsys)
    assert jaxsph.read_trajectory(tmp_path / "runs" / "my.h5").status == "completed"


def test_scene_lists_the_builtins(tmp_path, monkeypatch, capsys):
    out = in_folder(monkeypatch, tmp_path, ["scene"], capsys)
    for name in ("dambreak", "waterwheel", "hydrostatic_tank"):
        assert name in out


def test_info(default_run, monkeypatch, capsys):
    out = in_folder(monkeypatch, default_run, ["info", "runs/dambreak.h5"], capsys)
    assert "completed" in out and "frames" in out


@pytest.mark.parametrize("fmt", ["xyz", "gsd", "vtp", "vtu", "ply", "vtk"])
def test_export(default_run, monkeypatch, capsys, fmt):
    folder = f"export_{fmt}"
    out = in_folder(monkeypatch, default_run,
                    ["export", "runs/dambreak.h5", "--format", fmt, "--out", folder, "--quiet"],
                    capsys)
    written = list((default_run / folder).iterdir())
    assert written and f"wrote {len(written)} files" in out


def test_surface(default_run, monkeypatch, capsys):
    in_folder(monkeypatch, default_run, ["surface", "runs/dambreak.h5", "--out", "surface",
                                         "--quiet"], capsys)
    assert list((default_run / "surface").glob("*.obj"))


def test_render(default_run, monkeypatch, capsys):
    in_folder(monkeypatch, default_run, ["render", "runs/dambreak.h5", "--out", "movie.gif",
                                         "--quiet"], capsys)
    assert (default_run / "movie.gif").stat().st_size > 0


def test_plot(default_run, monkeypatch, capsys):
    in_folder(monkeypatch, default_run, ["plot", "runs/dambreak.h5", "--out", "plots"], capsys)
    pictures = sorted(p.name for p in (default_run / "plots").iterdir())
    assert "dambreak_snapshots.png" in pictures and "dambreak_diagnostics.png" in pictures


def test_blender_script(default_run, monkeypatch, capsys):
    in_folder(monkeypatch, default_run, ["export", "runs/dambreak.h5", "--format", "ply",
                                         "--out", "for_blender", "--quiet"], capsys)
    out = in_folder(monkeypatch, default_run,
                    ["blender-script", "for_blender", "--out", "render.py"], capsys)
    script = default_run / "render.py"
    assert "blender -b -P" in out
    compile(script.read_text(), str(script), "exec")  # a complete Python script


def test_repair(default_run, monkeypatch, capsys):
    out = in_folder(monkeypatch, default_run, ["repair", "runs/dambreak.h5"], capsys)
    assert "nothing to repair" in out
    with h5py.File(default_run / "runs" / "dambreak.h5", "r"):
        pass


def test_readme_quick_start_is_two_commands_naming_their_outputs():
    """CI reads the Quick start from README.md (.ci/readme_commands.py): a README edit
    that breaks its shape fails here, before CI."""
    script = ROOT / ".ci" / "readme_commands.py"
    got = {w: subprocess.run([sys.executable, str(script), w], capture_output=True, text=True,
                             check=True).stdout.split("\n")[:-1]
           for w in ("main", "test", "files", "trajectory")}
    (main_cmd,), (test_cmd,) = got["main"], got["test"]
    assert "jaxsph run" in main_cmd and "pip install -e ." in main_cmd
    assert "pytest" in test_cmd
    out = main_cmd.split("--out ")[1].split()[0]
    assert out in got["files"] and got["trajectory"] == [out]
    stem = out.removesuffix(".h5")
    assert {f"{stem}.png", f"{stem}.gif"} <= set(got["files"])


# ----------------------------------------------------- 2. post-processing and parse errors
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


# ---------------------------------------------------------- 3. resume, repair, file checks
@pytest.fixture(scope="module")
def resume_h5(tmp_path_factory):
    """The sweep's setup: ``jaxsph run dambreak --dx 0.1 --t-end 0.02 --no-plot --out run.h5``."""
    folder = tmp_path_factory.mktemp("round2")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(folder)
        assert main(["run", "dambreak", "--dx", "0.1", "--t-end", "0.02", "--no-plot",
                     "--out", "run.h5", "--quiet"]) == 0
    return folder / "run.h5"


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def test_resume_accepts_the_retyped_builtin_scene(resume_h5, monkeypatch, capsys):
    monkeypatch.chdir(resume_h5.parent)
    assert main(["run", "dambreak", "--dx", "0.1", "--t-end", "0.04", "--resume", "run.h5",
                 "--no-plot", "--quiet"]) == 0
    assert "resumed run.h5" in capsys.readouterr().out


def test_resume_refuses_another_scene_naming_the_stored_one(resume_h5, monkeypatch, capsys):
    monkeypatch.chdir(resume_h5.parent)
    assert main(["run", "waterwheel", "--resume", "run.h5", "--no-plot", "--quiet"]) == 2
    err = one_error_line(capsys)
    assert "'dambreak'" in err and "waterwheel" in err and "--resume run.h5" in err


def test_resume_accepts_the_retyped_scene_file(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["scene", "dambreak"]) == 0
    (tmp_path / "my.toml").write_text(capsys.readouterr().out)
    argv = ["run", "my.toml", "--dx", "0.2", "--t-end", "0.02", "--no-plot", "--quiet"]
    assert main(argv) == 0
    argv[argv.index("0.02")] = "0.04"
    assert main(argv + ["--resume", "runs/my.h5"]) == 0
    capsys.readouterr()
    # the built-in it came from is another scene (a file may change any value)
    assert main(["run", "dambreak", "--resume", "runs/my.h5", "--no-plot", "--quiet"]) == 2
    assert "my.toml" in one_error_line(capsys)


@pytest.mark.parametrize("command", ["info", "repair", "plot", "export"])
def test_a_folder_for_a_trajectory_is_named(tmp_path, monkeypatch, capsys, command):
    """M15, M2: a directory is not a trajectory (once a multi-line HDF5 message, and
    'nothing to repair' for repair)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "adir.h5").mkdir()
    extra = {"plot": ["--out", "p"], "export": ["--format", "xyz", "--out", "x"]}
    assert main([command, "adir.h5", *extra.get(command, [])]) == 2
    err = one_error_line(capsys)
    assert "adir.h5 is a folder" in err


def test_repair_names_a_file_that_is_not_hdf5(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "notes.h5").write_text("my notes\n")
    assert main(["repair", "notes.h5"]) == 2
    assert "not an HDF5 file" in one_error_line(capsys)


def test_repair_names_a_truncated_copy(resume_h5, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    data = resume_h5.read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 3])
    assert main(["repair", "cut.h5"]) == 2
    assert "truncated" in one_error_line(capsys)


def test_repair_of_a_complete_file_has_nothing_to_do(resume_h5, monkeypatch, capsys):
    monkeypatch.chdir(resume_h5.parent)
    assert main(["repair", "run.h5"]) == 0
    assert "nothing to repair" in capsys.readouterr().out


def test_info_into_a_closed_pipe_is_quiet(resume_h5):
    """M10: ``jaxsph info run.h5 | head -1`` printed 'jaxsph: error: [Errno 32] Broken pipe'."""
    proc = subprocess.run(
        f"{sys.executable} -m jaxsph.cli info {resume_h5} | head -c 1 >/dev/null",
        shell=True, capture_output=True, text=True, timeout=120)
    assert proc.stderr == ""
    proc = subprocess.Popen([sys.executable, "-m", "jaxsph.cli", "info", str(resume_h5)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone before anything is written
    assert proc.wait(timeout=120) == 141
    assert proc.stderr.read() == b""


def test_a_folder_named_like_a_scene_file_is_named(tmp_path, monkeypatch, capsys):
    """M8: ``mkdir adir.toml; jaxsph run adir.toml`` said 'adir.toml does not exist'."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "adir.toml").mkdir()
    assert main(["run", "adir.toml"]) == 2
    err = one_error_line(capsys)
    assert "adir.toml is a folder" in err and "does not exist" not in err


def test_resume_of_a_float64_run_continues_in_float64(tmp_path):
    """A fresh process (x64 off, as a user's shell): ``jaxsph run --resume`` of a float64
    file once continued in float32 with only JAX UserWarnings."""
    def cli(*argv):
        return subprocess.run([sys.executable, "-m", "jaxsph.cli", *argv], cwd=tmp_path,
                              capture_output=True, text=True, timeout=300)

    first = cli("run", "dambreak", "--dx", "0.2", "--t-end", "0.02", "--dtype", "float64",
                "--no-plot", "--quiet", "--out", "f.h5")
    assert first.returncode == 0, first.stderr
    assert "UserWarning" not in first.stderr, first.stderr  # the CLI turned x64 on itself
    again = cli("run", "--resume", "f.h5", "--t-end", "0.04", "--no-plot", "--quiet")
    assert again.returncode == 0, again.stderr
    assert "UserWarning" not in again.stderr and "float32" not in again.stderr
    import jaxsph

    traj = jaxsph.read_trajectory(tmp_path / "f.h5")
    assert traj.times[-1] > 0.03 and traj.frame(-1)["position"].dtype == "float64"
