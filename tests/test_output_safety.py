"""Output safety, in-process: no overwrite without asking, writing aside, exact end times,
output paths, resuming in place, run status, resume flags, frame indices, repair, locks.

(Signals, full disks, truncated files and concurrent runs — subprocesses — are in
tests/test_faults.py.)
"""
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

import jaxsph
from jaxsph.cli import main
from jaxsph import filesafety as safety

RUN = ["run", "dambreak", "--dx", "0.1", "--no-plot", "--quiet"]


def run(out, *extra, t_end="0.02"):
    return main([*RUN, "--t-end", t_end, "--out", str(out), *extra])


def datasets(path) -> dict:
    out = {}
    with safety.open_h5(path) as f:
        f.visititems(lambda n, o: out.__setitem__(n, o[()]) if isinstance(o, h5py.Dataset)
                     else None)
    return out


@pytest.fixture
def done(tmp_path, capsys):
    """A completed 3-frame run (frames every 2 chunks of 2 steps: steps 0, 4, 8, 9)."""
    out = tmp_path / "run.h5"
    assert main([*RUN, "--t-end", "0.04", "--chunk-length", "2", "--frame-every", "4",
                 "--out", str(out)]) == 0
    capsys.readouterr()
    return out


def test_existing_out_is_refused_before_any_work(done, capsys):
    before = done.read_bytes()
    assert run(done) == 2
    err = capsys.readouterr().err
    assert str(done) in err and "4 frames" in err and "completed" in err
    assert "--overwrite" in err and "another --out" in err
    assert done.read_bytes() == before
    case = jaxsph.dambreak(dim=2, dx=0.1)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        jaxsph.simulate(case, t_end=0.02, out=done, progress=False)
    assert done.read_bytes() == before


def test_overwrite_replaces_only_a_completed_run(done, capsys, monkeypatch):
    before = done.read_bytes()
    partial = done.with_name("run.partial.h5")
    # A run that fails after its first frame leaves the old file untouched, its frames in
    # run.partial.h5 (named in the message) with the status 'failed' and the reason.
    write = jaxsph.TrajectoryWriter.write_frame
    calls = []

    def failing(self, *a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("boom")
        return write(self, *a, **k)

    monkeypatch.setattr(jaxsph.TrajectoryWriter, "write_frame", failing)
    assert run(done, "--overwrite", "--chunk-length", "2", "--frame-every", "2") == 2
    err = capsys.readouterr().err
    assert "boom" in err and str(partial) in err and "unchanged" in err
    assert done.read_bytes() == before
    traj = jaxsph.read_trajectory(partial)
    assert traj.n_frames == 1 and traj.status == "failed" and "boom" in traj.reason
    # The failed run's frames are what the message pointed to: --overwrite keeps them
    # (issue 22, DL1) and says how to continue it.
    kept = partial.read_bytes()
    assert run(done, "--overwrite", "--chunk-length", "2", "--frame-every", "2") == 2
    assert f"jaxsph run --resume {partial}" in capsys.readouterr().err
    assert partial.read_bytes() == kept
    partial.unlink()
    # Ctrl-C: the same, status 'interrupted'.
    calls.clear()

    def ctrl_c(self, *a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return write(self, *a, **k)

    monkeypatch.setattr(jaxsph.TrajectoryWriter, "write_frame", ctrl_c)
    assert run(done, "--overwrite", "--chunk-length", "2", "--frame-every", "2") == 130
    assert done.read_bytes() == before
    assert jaxsph.read_trajectory(partial).status == "interrupted"
    assert main(["info", str(partial)]) == 0
    assert "interrupted" in capsys.readouterr().out
    # A completed run replaces the file, and leaves no partial file.
    partial.unlink()
    monkeypatch.setattr(jaxsph.TrajectoryWriter, "write_frame", write)
    assert run(done, "--overwrite", t_end="0.01") == 0
    traj = jaxsph.read_trajectory(done)
    assert traj.status == "completed" and traj.n_frames == 2 and not partial.exists()


def test_t_end_is_exact_and_resume_stays_bit_for_bit(tmp_path, capsys):
    out = tmp_path / "r.h5"
    assert run(out) == 0  # the default chunk is 50 steps: the run used to go 0.226 s
    traj = jaxsph.read_trajectory(out)
    dt = traj.config["dt"]
    assert traj.steps[-1] == round(0.02 / dt) and abs(traj.times[-1] - 0.02) <= dt / 2
    assert traj.config["chunk_length"] == 50
    # A shorter last chunk (47 = 2·20 + 7): frames and resume from any frame bit for bit.
    case = jaxsph.dambreak(dim=2, dx=0.1, chunk_length=10)
    full, part = tmp_path / "full.h5", tmp_path / "part.h5"
    jaxsph.simulate(case, t_end=47 * case.config.dt, out=full, frame_every=20, progress=False)
    assert list(jaxsph.read_trajectory(full).steps) == [0, 20, 40, 47]
    jaxsph.simulate(case, t_end=47 * case.config.dt, out=part, frame_every=20, progress=False)
    jaxsph.resume(part, frame=1, out=tmp_path / "again.h5", progress=False)
    a, b = datasets(full), datasets(tmp_path / "again.h5")
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_bad_out_paths_are_refused_before_anything_is_written(done, tmp_path, capsys):
    folder = tmp_path / "dir"
    folder.mkdir()
    assert main(["run", "--resume", str(done), "--out", str(folder), "--quiet",
                 "--no-plot", "--t-end", "0.08"]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "run.h5"]
    assert list(folder.iterdir()) == []
    case = jaxsph.dambreak(dim=2, dx=0.1)
    with pytest.raises(ValueError, match="is a folder"):
        jaxsph.simulate(case, t_end=0.02, out=folder, progress=False)
    with pytest.raises(ValueError, match=r"ends in \.h5"):
        jaxsph.simulate(case, t_end=0.02, out=tmp_path / "x.txt", progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "run.h5"]


def test_resuming_in_place_from_an_earlier_frame_needs_out_or_overwrite(done, tmp_path, capsys):
    before = done.read_bytes()
    assert main(["run", "--resume", str(done), "--frame", "1", "--quiet", "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "--overwrite" in err and "frames 2…3" in err
    assert done.read_bytes() == before
    new = tmp_path / "new.h5"
    assert main(["run", "--resume", str(done), "--frame", "1", "--out", str(new), "--quiet",
                 "--no-plot"]) == 0
    assert done.read_bytes() == before
    assert datasets(new).keys() == datasets(done).keys()
    # an existing --out is not overwritten either
    assert main(["run", "--resume", str(done), "--frame", "1", "--out", str(new), "--quiet",
                 "--no-plot"]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["run", "--resume", str(done), "--frame", "1", "--overwrite", "--quiet",
                 "--no-plot"]) == 0
    a, b = datasets(new), datasets(done)
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_resume_accepts_flags_equal_to_the_stored_values(done, capsys):
    assert main(["run", "--resume", str(done), "--dx", "0.1", "--dim", "2", "--viscosity",
                 "1e-6", "--gravity", "9.81", "--chunk-length", "2", "--t-end", "0.06",
                 "--quiet", "--no-plot"]) == 0
    capsys.readouterr()
    assert main(["run", "--resume", str(done), "--dx", "0.2", "--viscosity", "1e-6",
                 "--quiet", "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert "--dx (stored 0.1, given 0.2)" in err and "--viscosity" not in err


def test_frame_index_must_be_whole(done):
    traj = jaxsph.read_trajectory(done)
    with pytest.raises(TypeError, match="1.5"):
        traj.frame(1.5)
    assert traj.frame(np.int64(1))["step"] == traj.frame(1)["step"] == 4


def test_info_status_and_lock(done, tmp_path, capsys):
    assert jaxsph.read_trajectory(done).status == "completed"
    with safety.WriteLock(done):  # as a live run holds it
        assert jaxsph.read_trajectory(done).status == "running"
        assert main(["info", str(done)]) == 0
        assert "running" in capsys.readouterr().out
        assert run(done, "--overwrite") == 2
        err = capsys.readouterr().err
        assert f"being written by another jaxsph run (pid {os.getpid()})" in err
        assert main(["repair", str(done)]) == 0  # not flagged: nothing to do
        capsys.readouterr()
    assert jaxsph.read_trajectory(done).status == "completed"


KILL = """
import os, signal, sys
import jaxsph
case = jaxsph.dambreak(dim=2, dx=0.1, chunk_length=2)
w = jaxsph.TrajectoryWriter(sys.argv[1], case, case.params, extra={"t_end": 1.0})
w.write_frame(case.state, case.neighbours)
w.file.swmr_mode  # written in SWMR mode and never closed:
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_repair_makes_a_killed_file_plain_readable(tmp_path, capsys):
    out = tmp_path / "k.h5"
    subprocess.run([sys.executable, "-c", KILL, str(out)], timeout=120)
    with pytest.raises(OSError, match="already open for write"):
        h5py.File(out, "r")
    assert main(["info", str(out)]) == 0
    assert f"jaxsph repair {out}" in capsys.readouterr().out
    with safety.WriteLock(out):
        assert main(["repair", str(out)]) == 2
        assert "being written" in capsys.readouterr().err
    before = datasets(out)
    assert main(["repair", str(out)]) == 0
    with h5py.File(out, "r") as f:
        assert f["particles/fluid/position/value"].shape[0] == 1
    after = datasets(out)
    assert all(np.array_equal(before[k], after[k]) for k in before)
    assert not list(tmp_path.glob("*partial*"))
