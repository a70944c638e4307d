"""Fault tests with real processes: SIGKILL, SIGINT and SIGTERM at random moments, a full disk,
truncated copies, two runs on one file, --overwrite with partial files. After each, every
completed frame reads back equal to an uninterrupted run's, and ``jaxsph info`` exits 0 and
names the right status.

Each case is time-boxed; the file runs in about a minute on 2 cores (also under -n 2).
"""
import random
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import jaxsph
from conftest import once_for_all_workers

# dambreak at dx 0.1: 3 s simulated = 664 steps in chunks of 10, a frame every 10 steps
FLAGS = ["dambreak", "--dx", "0.1", "--t-end", "3", "--chunk-length", "10",
         "--frame-every", "10", "--no-plot", "--quiet"]
TIMEOUT = 120


def cli(*args, timeout=TIMEOUT, **kw):
    return subprocess.run([sys.executable, "-m", "jaxsph.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, **kw)


def start(out, *extra, prefix=()):
    return subprocess.Popen([sys.executable, *prefix, "-m", "jaxsph.cli", "run", *FLAGS,
                             "--out", str(out), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_frames(out, proc, k=1, timeout=TIMEOUT) -> int:
    """Wait until ``out`` holds ≥ ``k`` frames (while ``proc`` runs); the frame count."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        if out.exists():
            try:
                n = jaxsph.read_trajectory(out).n_frames
                if n >= k:
                    return n
            except (OSError, ValueError, KeyError):
                pass  # still being set up
        assert proc.poll() is None, f"the run ended early: {proc.communicate()}"
        time.sleep(0.02)
    raise AssertionError(f"no {k} frames in {out} after {timeout} s")


def info(path):
    """``jaxsph info path``'s first line, asserting exit status 0. In this process: it only
    reads the file (as ``read_trajectory`` here does anyway), and a fresh interpreter per call
    cost ~2.5 s of import; the truncated files, which used to hang a reader, keep their own
    processes (test_truncated_copies_fail_at_once, test_truncated_copy_of_a_killed_run)."""
    import contextlib
    import io

    from jaxsph.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["info", str(path)])
    assert rc == 0, err.getvalue()
    return out.getvalue().splitlines()[0]


def run_reference(folder):
    r = cli("run", *FLAGS, "--out", folder / "ref.h5")
    assert r.returncode == 0, r.stderr


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    folder = once_for_all_workers(tmp_path_factory, "faults_reference", run_reference)
    return jaxsph.read_trajectory(folder / "ref.h5")


def kill_at_a_random_moment(out, seed, k=1):
    """Start a run into ``out``, wait for ``k`` frames, sleep a random 0…1 s, SIGKILL it."""
    proc = start(out)
    try:
        wait_for_frames(out, proc, k=k)
        time.sleep(random.Random(seed).uniform(0, 1.0))
        proc.kill()
    finally:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory):
    """One run SIGKILLed at a random moment after ≥ 5 frames (the truncated copies cut into
    them), shared by the tests that only read it or work on a copy of it: a run process
    (~8 s on a loaded machine) less. Tests copy it before writing to it."""
    folder = once_for_all_workers(tmp_path_factory, "faults_killed",
                                  lambda f: kill_at_a_random_moment(f / "k.h5", 0, k=5))
    return folder / "k.h5"


def assert_frames_match(path, reference, at_least=1):
    """Every frame of ``path`` at a step the reference has a frame at equals that frame."""
    traj = jaxsph.read_trajectory(path)
    assert traj.n_frames >= at_least
    index = {int(s): i for i, s in enumerate(reference.steps)}
    for i in range(traj.n_frames):
        got = traj.frame(i)
        if got["step"] in index:
            want = reference.frame(index[got["step"]])
            np.testing.assert_array_equal(got["position"], want["position"])
            np.testing.assert_array_equal(got["velocity"], want["velocity"])
    return traj


@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.heavy)])
def test_sigkill_at_a_random_moment(seed, reference, tmp_path, request):
    out = tmp_path / "k.h5"
    if seed == 0:  # the shared killed run (test_truncated_copy_of_a_killed_run cuts it too)
        shutil.copyfile(request.getfixturevalue("killed_run"), out)
    else:
        kill_at_a_random_moment(out, seed)
    traj = assert_frames_match(out, reference)
    assert traj.status == "killed"
    assert "killed" in info(out)
    if seed:
        return
    # resumable in place (the last frame): the run completes equal to the uninterrupted one
    r = cli("run", "--resume", out, "--quiet", "--no-plot")
    assert r.returncode == 0, r.stderr
    traj = assert_frames_match(out, reference, at_least=reference.n_frames)
    assert traj.status == "completed"


# SIGTERM stops through the SIGINT handler: Ctrl-C itself is a heavy repeat
@pytest.mark.parametrize("sig, rc", [pytest.param(signal.SIGINT, 130, marks=pytest.mark.heavy),
                                     (signal.SIGTERM, 143)])
def test_sigint_and_sigterm_stop_cleanly(reference, tmp_path, sig, rc):
    out = tmp_path / "i.h5"
    proc = start(out)
    try:
        wait_for_frames(out, proc)
        time.sleep(random.Random(2).uniform(0, 0.5))
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == rc and "Traceback" not in err, err
    assert "frames" in err.lower(), err  # says where the frames are
    traj = assert_frames_match(out, reference)
    assert traj.status == "interrupted"
    assert "interrupted" in info(out)


SECOND = """
import sys
from jaxsph.cli import main
for extra in ([], ["--overwrite", "--viscosity", "1e-3"]):
    print(main(sys.argv[1:] + extra), flush=True)
main(["info", sys.argv[-1]])
"""


def test_a_second_run_on_the_same_file_is_refused(reference, tmp_path):
    out = tmp_path / "same.h5"
    first = start(out, "--t-end", "100")  # long enough to be still running
    try:
        wait_for_frames(out, first)
        second = subprocess.run([sys.executable, "-c", SECOND, "run", *FLAGS, "--out", str(out)],
                                capture_output=True, text=True, timeout=TIMEOUT)
        assert first.poll() is None, "the first run ended too early"
        assert [ln for ln in second.stdout.splitlines() if ln.isdigit()] == ["2", "2"], \
            second.stderr
        assert second.stderr.count(f"{out} is being written by another jaxsph run "
                                   f"(pid {first.pid})") == 2, second.stderr
        assert "running (being written by jaxsph pid" in second.stdout
        first.send_signal(signal.SIGINT)
        _, err = first.communicate(timeout=60)
        assert first.returncode == 130, err
    finally:
        first.kill()
        first.wait()
    assert not list(tmp_path.glob("*partial*"))
    traj = assert_frames_match(out, reference, at_least=2)
    assert traj.status == "interrupted" and "interrupted" in info(out)


FULL_DISK = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit fail with EFBIG
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
from jaxsph import filesafety as safety
if sys.argv[2] == "hdf5":
    safety.MIN_FREE_BYTES = -(1 << 60)  # no early stop: HDF5 itself hits the full disk
from jaxsph.cli import main
sys.exit(main(sys.argv[3:]))
"""


@pytest.mark.parametrize("how", ["seen_coming", "hdf5"])
def test_full_disk(how, reference, tmp_path):
    out = tmp_path / "full.h5"
    r = subprocess.run([sys.executable, "-c", FULL_DISK, "800000", how, "run", *FLAGS,
                        "--out", str(out)], capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 2, (r.returncode, r.stderr)  # no segfault (139)
    assert "Traceback" not in r.stderr
    assert "disk full after frame" in r.stderr and f"are intact in {out}" in r.stderr
    n = int(r.stderr.split("frames 0…")[1].split(" ")[0]) + 1
    traj = assert_frames_match(out, reference, at_least=n)
    line = info(out)
    if how == "seen_coming":
        assert traj.status == "failed" and "disk full" in line
    else:  # stopped inside HDF5: no summary could be written
        assert traj.status == "killed" and "disk was full" in line


READERS = """
import json, sys, time
from jaxsph.cli import main
for args in json.loads(sys.argv[1]):
    t0 = time.time()
    rc = main(args)
    print(json.dumps([rc, time.time() - t0]), flush=True)
    print("--", file=sys.stderr, flush=True)
"""


def test_truncated_copies_fail_at_once(reference, tmp_path):
    import json

    full = reference.path
    size = full.stat().st_size
    cuts = (1000, size // 3, size // 2, size - 100)
    calls, files = [], []
    for i, cut in enumerate(cuts):
        t = tmp_path / f"t{i}.h5"
        t.write_bytes(full.read_bytes()[:cut])
        files += [(t, cut)] * 6
        calls += [["info", str(t)], ["export", str(t), "--format", "xyz", "--out",
                                     str(tmp_path / "x")],
                  ["run", "--resume", str(t), "--out", str(tmp_path / "r.h5")],
                  ["plot", str(t), "--out", str(tmp_path / "p")],
                  ["render", str(t), "--out", str(tmp_path / "m.gif")],
                  ["surface", str(t), "--out", str(tmp_path / "s")]]
    # one process for all the readers (each used to hang for ever), time-boxed
    r = subprocess.run([sys.executable, "-c", READERS, json.dumps(calls)], capture_output=True,
                       text=True, timeout=TIMEOUT)
    results = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("[")]
    errors = r.stderr.split("--\n")
    assert len(results) == len(calls), r.stderr
    for call, (t, cut), (rc, seconds), err in zip(calls, files, results, errors):
        assert rc == 2 and seconds < 10 and "Traceback" not in err, (call, err)
        assert f"{t} is truncated ({cut} of {size} bytes" in err, (call, err)


def test_truncated_file_fails_at_once_in_read_points(reference, tmp_path):
    # the particle importer (scenes layer) reads H5MD too: it used to hang like the readers
    t = tmp_path / "t.h5"
    t.write_bytes(reference.path.read_bytes()[:reference.path.stat().st_size // 2])
    code = ("import sys\nfrom jaxsph.scenes.importers import read_points\n"
            "try:\n    read_points(sys.argv[1])\nexcept ValueError as e:\n    print(e)\n")
    r = subprocess.run([sys.executable, "-c", code, str(t)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and "is truncated (" in r.stdout, r.stdout + r.stderr


def test_truncated_copy_of_a_killed_run(reference, killed_run, tmp_path):
    import json

    data = killed_run.read_bytes()
    size = len(data)
    assert jaxsph.read_trajectory(killed_run).n_frames >= 5
    cuts = (size // 2, size - 1000)
    for i, cut in enumerate(cuts):
        (tmp_path / f"t{i}.h5").write_bytes(data[:cut])
    # both infos in one fresh, time-boxed process (a reader used to hang on such files)
    calls = [["info", str(tmp_path / f"t{i}.h5")] for i in range(len(cuts))]
    r = subprocess.run([sys.executable, "-c", READERS, json.dumps(calls)], capture_output=True,
                       text=True, timeout=60)
    results = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("[")]
    errors = r.stderr.split("--\n")
    assert len(results) == len(calls), r.stderr
    for i, ((rc, _), err) in enumerate(zip(results, errors)):
        # fails with a message, or reads the frames it has
        assert "Traceback" not in err, err
        if rc == 0:
            assert_frames_match(tmp_path / f"t{i}.h5", reference, at_least=0)
        else:
            assert rc == 2 and ("damaged" in err or "truncated" in err), err


# both heavy: a SIGKILL at a random moment (test_sigkill_at_a_random_moment) and --overwrite
# refusing a partial file run by default
@pytest.mark.parametrize("how", [pytest.param("sigkill", marks=pytest.mark.heavy),
                                 pytest.param("full_disk", marks=pytest.mark.heavy)])
def test_overwrite_keeps_the_partial_file_of_a_run_that_stopped(how, reference, tmp_path):
    # --overwrite writes ow.partial.h5 first; killed or stopped by a full disk, the messages
    # say "continue with jaxsph run --resume ow.partial.h5": the same --overwrite command
    # again must not delete it, and that resume must end in ow.h5, as --overwrite promised
    out, partial = tmp_path / "ow.h5", tmp_path / "ow.partial.h5"
    shutil.copyfile(reference.path, out)  # the run to replace
    if how == "sigkill":
        proc = start(out, "--overwrite")
        try:
            wait_for_frames(partial, proc)
            time.sleep(random.Random(3).uniform(0, 0.5))
            proc.kill()
        finally:
            proc.kill()
            proc.wait()
    else:
        r = subprocess.run([sys.executable, "-c", FULL_DISK, "800000", "seen_coming", "run",
                            *FLAGS, "--out", str(out), "--overwrite"], capture_output=True,
                           text=True, timeout=TIMEOUT)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert f"continue with jaxsph run --resume {partial}" in r.stderr, r.stderr
    assert out.read_bytes() == reference.path.read_bytes()
    assert f"jaxsph run --resume {partial}" in info(partial)
    kept = partial.read_bytes()
    r = cli("run", *FLAGS, "--out", out, "--overwrite")  # the first command, again
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"{partial} holds a jaxsph trajectory of" in r.stderr, r.stderr
    assert f"jaxsph run --resume {partial}" in r.stderr and "delete" in r.stderr, r.stderr
    assert partial.read_bytes() == kept
    r = cli("run", "--resume", partial, "--quiet", "--no-plot")
    assert r.returncode == 0, r.stderr
    assert not partial.exists() and not list(tmp_path.glob("*partial*"))
    traj = assert_frames_match(out, reference, at_least=reference.n_frames)
    assert traj.status == "completed" and "resumed_from_step" in traj.summary
    assert "completed" in info(out)


def test_overwrite_with_a_full_disk_at_frame_0(reference, tmp_path):
    out = tmp_path / "ow.h5"
    shutil.copyfile(reference.path, out)
    r = subprocess.run([sys.executable, "-c", FULL_DISK, "100000", "seen_coming", "run",
                        *FLAGS, "--out", str(out), "--overwrite"], capture_output=True,
                       text=True, timeout=TIMEOUT)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "disk full before frame 0" in r.stderr and "run it again" in r.stderr, r.stderr
    assert "--resume" not in r.stderr, r.stderr  # there is nothing to resume
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ow.h5"]
    assert out.read_bytes() == reference.path.read_bytes()
