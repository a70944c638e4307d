"""The command line's resume, repair and file checks: each test types what the user typed
(defaults included) and expects a result, or exit 2 with one line that says what is wrong."""
import subprocess
import sys

import pytest

from jaxsph.cli import main


@pytest.fixture(scope="module")
def run_h5(tmp_path_factory):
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


def test_resume_accepts_the_retyped_builtin_scene(run_h5, monkeypatch, capsys):
    monkeypatch.chdir(run_h5.parent)
    assert main(["run", "dambreak", "--dx", "0.1", "--t-end", "0.04", "--resume", "run.h5",
                 "--no-plot", "--quiet"]) == 0
    assert "resumed run.h5" in capsys.readouterr().out


def test_resume_refuses_another_scene_naming_the_stored_one(run_h5, monkeypatch, capsys):
    monkeypatch.chdir(run_h5.parent)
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


def test_repair_names_a_truncated_copy(run_h5, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    data = run_h5.read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 3])
    assert main(["repair", "cut.h5"]) == 2
    assert "truncated" in one_error_line(capsys)


def test_repair_of_a_complete_file_has_nothing_to_do(run_h5, monkeypatch, capsys):
    monkeypatch.chdir(run_h5.parent)
    assert main(["repair", "run.h5"]) == 0
    assert "nothing to repair" in capsys.readouterr().out


def test_info_into_a_closed_pipe_is_quiet(run_h5):
    """M10: ``jaxsph info run.h5 | head -1`` printed 'jaxsph: error: [Errno 32] Broken pipe'."""
    proc = subprocess.run(
        f"{sys.executable} -m jaxsph.cli info {run_h5} | head -c 1 >/dev/null",
        shell=True, capture_output=True, text=True, timeout=120)
    assert proc.stderr == ""
    proc = subprocess.Popen([sys.executable, "-m", "jaxsph.cli", "info", str(run_h5)],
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
    again = cli("run", "--resume", "f.h5", "--t-end", "0.04", "--no-plot", "--quiet")
    assert again.returncode == 0, again.stderr
    assert "UserWarning" not in again.stderr and "float32" not in again.stderr
    import jaxsph

    traj = jaxsph.read_trajectory(tmp_path / "f.h5")
    assert traj.times[-1] > 0.03 and traj.frame(-1)["position"].dtype == "float64"
