"""The C++ peer, run from the experiments: SPlisHSPlasH through the project's
``shared/peers/splishsplash.sh`` (it says how its binary was built), one process per call.

    from peers import run_splishsplash
    run_splishsplash("../shared/peers/splishsplash.sh", "dfsph", max_error=1.0, sim_s=1.0)

The script prints the simulator's log, an ``info`` line (the simulator's own timing) and,
last, ``method=… fluid=… sim_s=… wall_s=… wall_per_sim_s=…``. Its scene is the 3D dam
break of ``benchmark.py``'s ``sph-3d`` cases: a 19³ = 6 859-particle block, Akinci
boundary samples, 2 OpenMP threads unless ``SPH_THREADS`` says otherwise.
"""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

#: Where the script looks for its binary unless SPH_BIN is set (see the script's header).
DEFAULT_BIN = "/tmp/sph-build/SPlisHSPlasH/bin/SPHSimulator"


def _fields(line: str) -> dict:
    """``key=value`` pairs of one line, numbers as floats."""
    out = {}
    for item in line.split():
        if "=" in item:
            key, value = item.split("=", 1)
            try:
                out[key] = float(value)
            except ValueError:
                out[key] = value
    return out


def run_splishsplash(script, method: str, max_error: float, sim_s: float = 1.0,
                     timeout: float = 600.0) -> dict:
    """One SPlisHSPlasH run of ``sim_s`` simulated seconds with ``method`` ('pcisph',
    'dfsph', 'iisph', 'wcsph') at density-error tolerance ``max_error`` (%).

    Returns the last line's fields (``wall_s``: the whole process, start-up and boundary
    sampling included; ``wall_per_sim_s``) and the info line's (``simstep_total_s``: its
    time steps alone; ``simstep_per_sim_s``; ``steps``; ``avg_dt_ms``; ``init_s``).
    Raises RuntimeError with the script's last output lines if it fails or prints no
    result, FileNotFoundError if the script is not there.
    """
    script = Path(script)
    if not script.is_file():
        raise FileNotFoundError(f"--peer {script}: no such script (the project's is "
                                "shared/peers/splishsplash.sh)")
    env = dict(os.environ, SPH_MAXERROR=f"{max_error:g}")
    proc = subprocess.run(["bash", str(script), method, f"{sim_s:g}"], env=env,
                          capture_output=True, text=True, timeout=timeout)
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    result = next((ln for ln in reversed(lines) if ln.startswith("method=")), None)
    if proc.returncode != 0 or result is None:
        tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-5:])
        raise RuntimeError(f"{script} {method} {sim_s:g} failed (rc {proc.returncode}; is the "
                           f"binary built? SPH_BIN, default {DEFAULT_BIN}):\n{tail}")
    info = next((ln for ln in reversed(lines) if ln.startswith("info ")), "")
    return {**_fields(info), **_fields(result), "max_error_percent": max_error}
