"""``experiments/benchmark.py --peer`` refuses a missing peer script or binary before any
case runs (exit status 2, the bad path named, nothing written), as a user types it."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("peer, binary, words", [
    ("missing.sh", None, "missing.sh: no such script"),
    ("peer.sh", "no-such-binary", "no-such-binary is not there or not executable"),
])
def test_peer_checks_come_before_any_case(tmp_path, peer, binary, words):
    (tmp_path / "peer.sh").write_text("#!/usr/bin/env bash\n")
    env = dict(os.environ, JAX_PLATFORMS="cpu", SPH_BIN=str(tmp_path / (binary or "x")))
    proc = subprocess.run([sys.executable, str(ROOT / "experiments" / "benchmark.py"),
                           "--cases", "sph-3d", "--peer", peer, "--out", "b.json"],
                          env=env, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert words in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "b.json").exists()
