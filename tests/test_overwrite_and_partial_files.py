"""Output safety of overwrites and partial files (in-process, what the user types):
``--overwrite`` never deletes a ``<stem>.partial.h5`` a message pointed to and a resumed
one lands on ``<stem>.h5`` (DL1); ``blender-script --out`` (and ``render --out``) refuse an
existing file (DL2); a full disk at frame 0 advises nothing that does not exist (M6); the
adaptive run's progress bar stays within its total (M13).

(The same with real processes — kill -9, a file-size limit — is in tests/test_faults.py.)
"""
import errno
import re
import shutil
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest

import jaxsph
from jaxsph import filesafety as safety
from jaxsph.cli import main

RUN = ["run", "dambreak", "--dx", "0.1", "--no-plot", "--quiet"]
# 4 frames (steps 0, 4, 8, 9) in chunks of 2 steps
SHORT = ["--t-end", "0.04", "--chunk-length", "2", "--frame-every", "4"]


def run(out, *extra):
    return main([*RUN, *SHORT, "--out", str(out), *extra])


def frames(path) -> dict:
    """Every time series of a trajectory (frames, observables, restart records)."""
    out = {}
    with safety.open_h5(path) as f:
        f.visititems(lambda n, o: out.__setitem__(n, o[()])
                     if isinstance(o, h5py.Dataset) and not n.startswith("parameters")
                     else None)
    return out


def assert_same_run(a, b):
    fa, fb = frames(a), frames(b)
    assert fa.keys() == fb.keys()
    for k in fa:
        np.testing.assert_array_equal(fa[k], fb[k], err_msg=k)


def resume_hints(text) -> list[Path]:
    """The files a message tells the user to continue with ``--resume``."""
    return [Path(p.rstrip(").;,")) for p in re.findall(r"--resume (\S+)", text)]


@pytest.fixture(scope="module")
def completed(tmp_path_factory):
    out = tmp_path_factory.mktemp("round2") / "run.h5"
    assert run(out) == 0
    return out


@pytest.fixture
def done(completed, tmp_path, capsys):
    """A completed run (4 frames) in run.h5, and a copy of it in twin.h5."""
    capsys.readouterr()
    for name in ("run.h5", "twin.h5"):
        shutil.copyfile(completed, tmp_path / name)
    return tmp_path / "run.h5"


def fill_the_disk_at(monkeypatch, k):
    """HDF5 hits a full disk writing frame ``k`` (as at the quota of a cluster's scratch)."""
    write = jaxsph.TrajectoryWriter.write_frame
    calls = []

    def full(self, *a, **kw):
        calls.append(1)
        if len(calls) == k + 1:
            raise OSError(errno.ENOSPC, "No space left on device")
        return write(self, *a, **kw)

    monkeypatch.setattr(jaxsph.TrajectoryWriter, "write_frame", full)
    return lambda: monkeypatch.setattr(jaxsph.TrajectoryWriter, "write_frame", write)


def overwrite_stopped_by_a_full_disk(done, monkeypatch):
    """``--overwrite`` of ``done`` stopped by a full disk at frame 1: its
    ``run.partial.h5`` (frame 0) is what the message points to; the disk is free again."""
    disk_freed = fill_the_disk_at(monkeypatch, 1)
    assert run(done, "--overwrite") == 2
    disk_freed()
    return done.with_name("run.partial.h5")


# ----------------------------------------------------------------------------- DL1
def test_overwrite_keeps_the_partial_file_a_message_pointed_to(done, tmp_path, capsys,
                                                               monkeypatch):
    before = done.read_bytes()
    partial = tmp_path / "run.partial.h5"
    disk_freed = fill_the_disk_at(monkeypatch, 2)
    assert run(done, "--overwrite") == 2
    err = capsys.readouterr().err
    assert resume_hints(err) == [partial], err  # "… continue with jaxsph run --resume X"
    disk_freed()
    assert main(["info", str(partial)]) == 0
    assert f"jaxsph run --resume {partial}" in capsys.readouterr().out
    kept = partial.read_bytes()
    # the first command again (the user forgot, or a job script re-ran): refused, nothing lost
    assert run(done, "--overwrite") == 2
    err = capsys.readouterr().err
    assert str(partial) in err and "2 frames" in err and "killed" in err, err
    assert f"jaxsph run --resume {partial}" in err and "delete" in err, err
    assert partial.read_bytes() == kept and done.read_bytes() == before
    # the library refuses too, before anything is done
    with pytest.raises(FileExistsError, match=re.escape(str(partial))):
        jaxsph.simulate(jaxsph.dambreak(dim=2, dx=0.1), t_end=0.02, out=done, overwrite=True,
                        progress=False)
    assert partial.read_bytes() == kept
    # resuming it, as the message says, completes the run and moves it onto run.h5 (as
    # --overwrite's help says): the file an uninterrupted run writes
    from jaxsph.run.simulate import resume_destination

    assert resume_destination(partial) == done == resume_destination(partial, done)
    assert resume_destination(done) == done
    assert resume_destination(partial, tmp_path / "new.h5") == tmp_path / "new.h5"
    assert main(["run", "--resume", str(partial), "--quiet", "--no-plot"]) == 0
    out = capsys.readouterr().out
    assert not partial.exists(), out
    traj = jaxsph.read_trajectory(done)
    assert traj.status == "completed" and traj.n_frames == 4
    assert_same_run(done, tmp_path / "twin.h5")
    assert not list(tmp_path.glob("*partial*"))
    # and with nothing left aside, --overwrite replaces run.h5 again
    assert run(done, "--overwrite") == 0
    assert_same_run(done, tmp_path / "twin.h5")
    assert not list(tmp_path.glob("*partial*"))


def test_a_partial_file_of_no_frames_is_no_obstacle(done, tmp_path, capsys):
    partial = tmp_path / "run.partial.h5"
    partial.write_bytes(b"")  # what a lock leaves
    assert run(done, "--overwrite") == 0
    assert not partial.exists()
    # a file that is not a trajectory is not destroyed either
    partial.write_text("my notes\n")
    assert run(done, "--overwrite") == 2
    err = capsys.readouterr().err
    assert str(partial) in err and "not a readable jaxsph trajectory" in err, err
    assert partial.read_text() == "my notes\n"


def test_resumed_partial_is_not_moved_onto_a_file_written_since(done, tmp_path, capsys,
                                                                monkeypatch):
    partial = overwrite_stopped_by_a_full_disk(done, monkeypatch)
    done.unlink()
    assert run(done, "--t-end", "0.02") == 0  # a new run.h5, not the one --overwrite meant
    newer = done.read_bytes()
    capsys.readouterr()
    assert main(["run", "--resume", str(partial), "--quiet", "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert f"{done} has changed" in err and "--out" in err and "--overwrite" in err, err
    assert done.read_bytes() == newer and partial.exists()
    elsewhere = tmp_path / "elsewhere.h5"
    assert main(["run", "--resume", str(partial), "--out", str(elsewhere), "--quiet",
                 "--no-plot"]) == 0
    assert done.read_bytes() == newer and partial.exists()
    assert_same_run(elsewhere, tmp_path / "twin.h5")
    assert "staged_for" not in jaxsph.read_trajectory(elsewhere).extra  # an ordinary file
    # out=run.h5 names an existing file: it needs overwrite, and the partial replaces it
    # (library calls: jaxsph run --resume's early check of --out does not know the source)
    with pytest.raises(FileExistsError, match=re.escape(f"{done} exists")):
        jaxsph.resume(partial, out=done, progress=False)
    result = jaxsph.resume(partial, out=done, overwrite=True, progress=False)
    assert result.path == str(done) and result.summary["status"] == "completed"
    assert not partial.exists()
    assert_same_run(done, tmp_path / "twin.h5")
    assert not list(tmp_path.glob("*partial*"))


def test_resume_in_place_leaves_a_pointed_to_partial_file_alone(done, tmp_path, capsys,
                                                                monkeypatch):
    # run.partial.h5 of a failed --overwrite; then run.h5 itself is resumed to a later t_end
    partial = overwrite_stopped_by_a_full_disk(done, monkeypatch)
    kept = partial.read_bytes()
    assert main(["run", "--resume", str(done), "--t-end", "0.05", "--quiet",
                 "--no-plot"]) == 0
    assert partial.read_bytes() == kept
    assert jaxsph.read_trajectory(done).status == "completed"
    # from an earlier frame, --overwrite writes aside to run.partial.h5: refused
    capsys.readouterr()
    assert main(["run", "--resume", str(done), "--frame", "1", "--overwrite", "--quiet",
                 "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert str(partial) in err and f"jaxsph run --resume {partial}" in err, err
    assert partial.read_bytes() == kept


# ----------------------------------------------------------------------------- M6
@pytest.mark.parametrize("how", ["seen_coming", "hdf5"])
@pytest.mark.parametrize("overwrite", [True, False])
def test_disk_full_at_frame_0_advises_no_missing_file(done, tmp_path, capsys, monkeypatch,
                                                      overwrite, how):
    out = done if overwrite else tmp_path / "new.h5"
    before = done.read_bytes()
    if how == "seen_coming":
        monkeypatch.setattr(safety, "MIN_FREE_BYTES", 1 << 62)  # no room for anything
    else:  # HDF5 itself fails writing frame 0
        fill_the_disk_at(monkeypatch, 0)
    assert run(out, *(["--overwrite"] if overwrite else [])) == 2
    err = capsys.readouterr().err
    assert "disk full before frame 0" in err, err
    for hint in resume_hints(err):
        assert hint.exists(), err  # it used to say --resume run.partial.h5, which is gone
    assert "run it again" in err, err
    assert done.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5", "twin.h5"]


# ----------------------------------------------------------------------------- DL2
@pytest.fixture
def plyout(done, tmp_path, capsys):
    folder = tmp_path / "plyout"
    assert main(["export", str(done), "--format", "ply", "--out", str(folder), "--quiet"]) == 0
    capsys.readouterr()
    return folder


def test_blender_script_does_not_replace_an_existing_file(plyout, tmp_path, capsys,
                                                          monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("mine.py").write_text("# mine\n")
    assert main(["blender-script", "plyout", "--out", "mine.py"]) == 2
    err = capsys.readouterr().err
    assert "mine.py exists" in err and "--overwrite" in err and "another --out" in err, err
    assert Path("mine.py").read_text() == "# mine\n"
    from jaxsph.viz.blender import blender_script

    with pytest.raises(FileExistsError, match="overwrite=True"):
        blender_script("plyout", "mine.py")
    assert Path("mine.py").read_text() == "# mine\n"
    script = blender_script("plyout", "mine.py", overwrite=True)
    assert "bpy" in script.read_text()
    assert main(["blender-script", "plyout", "--out", "new.py"]) == 0  # a new file: fine
    assert Path("new.py").read_text() == script.read_text()


def test_blender_script_overwrite_flag(plyout, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("mine.py").write_text("# mine\n")
    assert main(["blender-script", "plyout", "--out", "mine.py", "--overwrite"]) == 0
    assert "bpy" in Path("mine.py").read_text()


def test_render_does_not_replace_an_existing_file(done, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("mine.gif").write_bytes(b"GIF89a mine")
    assert main(["render", str(done), "--out", "mine.gif", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "mine.gif exists" in err and "--overwrite" in err, err
    assert Path("mine.gif").read_bytes() == b"GIF89a mine"


# ----------------------------------------------------------------------------- M13
def test_adaptive_progress_bar_stays_within_its_total(tmp_path, capsys):
    # float32 (the CLI's default; the tests run in float64): its times pass t_end a little
    out = tmp_path / "ad.h5"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["run", "dambreak", "--dx", "0.1", "--t-end", "0.05", "--time-step",
                     "adaptive", "--dtype", "float32", "--no-plot", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert not [w for w in caught if "clamping frac" in str(w.message)], \
        [str(w.message) for w in caught]
    assert "0.05/0.05 s" in err and "<-" not in err, err[-600:]
    assert not re.search(r"\d\.\d{10,}", err), err[-600:]  # no float noise shown
