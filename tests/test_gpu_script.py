"""The GPU benchmark script's checks run before any case: on a machine without a GPU (this
one) it names the packages it found, imports jaxsph from the source tree, and stops with
exit status 2, saying JAX finds no GPU — without installing anything."""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_gpu_script_checks_and_stops_cleanly_without_a_gpu(tmp_path):
    env = dict(os.environ, PYTHON=sys.executable, OUT=str(tmp_path), JAX_PLATFORMS="cpu")
    proc = subprocess.run(["bash", str(ROOT / "experiments" / "gpu_benchmark.sh")], env=env,
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out
    assert "check 1: Python" in out and "  jax " in out and "  numba " in out
    assert "check 2: jaxsph" in out and str(ROOT / "jaxsph") in out
    assert "finds no GPU" in out and "check 4" not in out
    assert not list(tmp_path.glob("gpu_benchmark*.json"))  # no case ran
