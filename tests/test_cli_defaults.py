"""Every CLI subcommand as a newcomer types it: in an empty folder, with its defaults (only
the arguments a command requires, and a small --dx/--t-end to keep the run short).

On a fresh clone the README's first command failed because ``runs/`` did not exist while
every test passed in prepared folders; these tests start where a user starts.
"""
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

import jaxsph
from jaxsph.cli import main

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
