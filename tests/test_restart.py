"""Restart: resumed runs repeat uninterrupted ones bit for bit; killed runs lose no frame."""
import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import jax
import numpy as np
import pytest

import jaxsph
from jaxsph.cli import main
from jaxsph.neighbours.system import restart_record

N_STEPS, FRAME_EVERY = 200, 20

# Shared by the in-process runs and the subprocess that gets killed: a coarse waterwheel
# spun up at 4 rad/s (the wheel samples move from the first step, so the neighbour list
# is rebuilt often) with a deliberately tight neighbour list, so that the run also has to
# re-allocate it mid-way.
CASE_CODE = """
import dataclasses
import jaxsph

def make_case():
    case = jaxsph.waterwheel(dim=2, dx=0.05, chunk_length=10, wheel_omega=4.0)
    # Rows exactly as long as the fullest one at the start: once the surge compresses the
    # water a rebuild overflows, and the driver has to regrow the list and redo a chunk.
    nb = case.neighbours
    k = int((nb.merged < case.neighbour_system.n_total).sum(1).max())
    case.neighbours = dataclasses.replace(
        nb, merged=nb.merged[:, :k], capacities=dataclasses.replace(nb.capacities, merged=k))
    return case
"""
exec(CASE_CODE)


def datasets(path) -> dict:
    """Every dataset of an HDF5 file, by path (works on files of killed runs too)."""
    out = {}
    with h5py.File(path, "r", libver="latest", swmr=True) as f:
        f.visititems(lambda n, o: out.__setitem__(n, o[()]) if isinstance(o, h5py.Dataset)
                     else None)
    return out


def assert_same_file(a, b):
    da, db = datasets(a), datasets(b)
    assert da.keys() == db.keys(), sorted(set(da) ^ set(db))
    differ = [k for k in da if not np.array_equal(da[k], db[k])]
    assert not differ, f"datasets differ: {differ}"


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("restart") / "full.h5"
    case = make_case()  # noqa: F821 (defined by exec above)
    res = jaxsph.simulate(case, t_end=N_STEPS * case.config.dt, out=out,
                          frame_every=FRAME_EVERY, progress=False)
    assert res.summary["neighbour_reallocations"] >= 1  # the tight list had to grow
    assert abs(res.summary["wheel_angle_final_rad"]) > 0.5  # the wheel really turned
    return out, res


@pytest.mark.heavy  # 35 s: every frame; test_output_safety resumes bit for bit from the last
# frame by default, and the SIGKILL test below from the frames a killed run left
def test_resume_from_any_frame_is_bit_for_bit(uninterrupted, tmp_path):
    full, res = uninterrupted
    case = make_case()  # noqa: F821
    part = tmp_path / "part.h5"
    jaxsph.simulate(case, t_end=N_STEPS * case.config.dt, out=part, frame_every=FRAME_EVERY,
                    progress=False)
    # Continue from frame 3 (step 60), in a new file: the source stays as it was.
    again = tmp_path / "again.h5"
    before = datasets(part)
    r = jaxsph.resume(part, frame=3, out=again, progress=False)
    assert r.summary["resumed_from_step"] == 3 * FRAME_EVERY
    assert r.summary["steps_this_run"] == N_STEPS - 3 * FRAME_EVERY
    assert_same_file(again, full)
    after = datasets(part)
    assert all(np.array_equal(before[k], after[k]) for k in before)
    # The returned observables cover the whole run, equal to the uninterrupted ones.
    for name in ("wheel_angular_velocity", "kinetic_energy", "step"):
        np.testing.assert_array_equal(r.observables[name], res.observables[name])
    np.testing.assert_array_equal(np.asarray(r.state.fluid.x), np.asarray(res.state.fluid.x))
    # Resuming in place from the first frame (dropping the later ones: overwrite) also
    # reproduces it.
    jaxsph.resume(again, frame=0, progress=False, overwrite=True)
    assert_same_file(again, full)


def test_restored_neighbours_equal_the_live_ones(uninterrupted):
    full, res = uninterrupted
    case = jaxsph.load_case(full, frame=-1)
    traj = jaxsph.read_trajectory(full)
    assert int(case.state.step) == traj.steps[-1] == N_STEPS
    np.testing.assert_array_equal(np.asarray(case.state.fluid.x), np.asarray(res.state.fluid.x))
    np.testing.assert_array_equal(np.asarray(case.state.wheel.angular_velocity),
                                  np.asarray(res.state.wheel.angular_velocity))
    # A fresh in-memory run's final list is what the file's record restores.
    live = make_case()  # noqa: F821
    start = live.neighbours
    run = jaxsph.simulate(live, t_end=N_STEPS * live.config.dt, progress=False)
    assert live.neighbours is start  # the run grew its own list, not the case's
    got, want = case.neighbours, run.neighbours
    assert got.capacities == want.capacities != start.capacities
    leaves_got, leaves_want = jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)
    assert len(leaves_got) == len(leaves_want) >= 8  # rows, reference and every flag
    for a, b in zip(leaves_got, leaves_want):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert restart_record(got)["capacity"].tolist() == restart_record(want)["capacity"].tolist()


KILLED_RUN = CASE_CODE + """
import sys, time
import jax
jax.config.update("jax_enable_x64", True)  # as the suite (tests/conftest.py)
from jaxsph.io import h5md as trajectory

write = trajectory.TrajectoryWriter.write_frame

def slow_write(self, *args, **kwargs):  # give the parent time to kill us mid-run
    write(self, *args, **kwargs)
    time.sleep(0.4)

trajectory.TrajectoryWriter.write_frame = slow_write
case = make_case()
jaxsph.simulate(case, t_end={n} * case.config.dt, out=sys.argv[1], frame_every={every},
                progress=False)
"""


@pytest.mark.heavy  # test_faults kills real runs at random moments and resumes them
def test_sigkilled_run_keeps_every_finished_frame_and_resumes(uninterrupted, tmp_path, capsys):
    full, _ = uninterrupted
    out = tmp_path / "killed.h5"
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent(KILLED_RUN.format(n=N_STEPS, every=FRAME_EVERY)))
    proc = subprocess.Popen([sys.executable, str(script), str(out)])
    try:
        deadline = time.time() + 240
        seen = 0
        while time.time() < deadline and proc.poll() is None:
            if out.exists():
                try:
                    seen = jaxsph.read_trajectory(out).n_frames
                except (OSError, ValueError, KeyError):
                    seen = 0  # the file is still being set up
            if seen >= 4:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run finished before it could be killed"
        assert seen >= 4, "no frames appeared in time"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    traj = jaxsph.read_trajectory(out)
    assert 4 <= traj.n_frames < N_STEPS // FRAME_EVERY + 1
    assert not traj.summary  # it never finished
    want = datasets(full)
    for i in range(traj.n_frames):  # every finished frame reads back, equal to the full run's
        fr = traj.frame(i)
        np.testing.assert_array_equal(fr["position"], want["particles/fluid/position/value"][i])
        np.testing.assert_array_equal(fr["wheel_position"],
                                      want["particles/wheel/position/value"][i])
    steps, _, omega = traj.observable("wheel/angular_velocity")
    assert steps.size >= traj.steps[-1]
    np.testing.assert_array_equal(omega, want["observables/wheel/angular_velocity/value"][:steps.size])
    assert main(["info", str(out)]) == 0
    assert "killed" in capsys.readouterr().out
    # Resume in place from the command line: the file becomes the uninterrupted run's.
    assert main(["run", "--resume", str(out), "--quiet", "--no-plot"]) == 0
    assert_same_file(out, full)


def test_restart_errors(uninterrupted, tmp_path, capsys):
    full, _ = uninterrupted
    with pytest.raises(IndexError, match="out of range"):
        jaxsph.load_case(full, frame=99)
    with pytest.raises(ValueError, match="not after the start"):
        jaxsph.resume(full, frame=-1, t_end=0.01, out=tmp_path / "x.h5", progress=False)
    # A file written without neighbour state cannot be resumed, and says so.
    case = make_case()  # noqa: F821
    bare = tmp_path / "bare.h5"
    with jaxsph.TrajectoryWriter(bare, case, case.params, extra={"t_end": 1.0}) as w:
        w.write_frame(case.state)
    with pytest.raises(KeyError, match="no restart record"):
        jaxsph.load_case(bare)
    # Physics flags would be ignored on resume: an error that names them.
    assert main(["run", "--resume", str(full), "--viscosity", "1e-3", "--dx", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "--viscosity" in err and "--dx" in err and "cannot be changed" in err
    assert main(["run", "--frame", "2", "dambreak"]) == 2
    assert main(["run"]) == 2
    assert "--resume" in capsys.readouterr().err


def test_info_on_a_wheel_run_killed_before_its_first_frame(tmp_path, capsys):
    case = make_case()  # noqa: F821
    out = tmp_path / "empty.h5"
    jaxsph.TrajectoryWriter(out, case, case.params).close()  # no frame was ever written
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "frames: none" in text and f"{case.state.wheel_body.samples.shape[0]} wheel samples" in text
