"""Adaptive against fixed time steps: wall seconds per simulated second, steps, dt range,
density error and (dam breaks) the surge front, float32, medians of ``--repeats`` runs.

    python experiments/adaptive_dt.py                          # 2d-5k, wheel-2d, sph-3d
    python experiments/adaptive_dt.py --cases 2d-5k --t-end 0.5 --repeats 3

Three modes per case, all built from the same settings (``benchmark.CASES``) and run in
this one process, each ``simulate``d from rest to ``--t-end`` (no file; the first run of
each mode compiles and is not timed):

- ``fixed``: the default, dt = the CFL limit at the scene's expected peak speed v_ref.
- ``adaptive``: ``time_step='adaptive'`` with the same cap: dt = min(cap, CFL at the
  current peak speed, viscous, sound-speed limit) each step. It can only take more steps
  than ``fixed`` (where the flow outruns v_ref): a safety net, not a speed-up.
- ``adaptive-sound``: the cap raised to the sound-speed limit of the same stiffness (the
  default stiffness has pressure gain 0.5 at the fixed dt, so the cap is √2 × that dt,
  gain 1 = ``MAX_PRESSURE_GAIN``; ``--time-step adaptive --dt CAP`` on the command line,
  accepted by the dt check, which for adaptive runs leaves out the CFL limit at v_ref):
  the CFL at the current speed is what bounds dt while the flow is slower than v_ref/√2 — how far adaptivity can go with
  an explicit stiffness before the pressure iteration's stability bound.

Prints a table and writes experiments/figures/adaptive_dt.json and the table the docs
include, docs/results/adaptive_dt.md (timings: run it on a quiet machine).
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

import jaxsph
from jaxsph.core.config import max_stable_dt

from benchmark import CASES
from common import write_result

DEFAULT_CASES = ("2d-5k", "wheel-2d", "sph-3d")
#: Simulated time per run, s (long enough for the surge to form; the wheel is hit ≈ 0.6 s).
T_END = {"2d-5k": 0.6, "wheel-2d": 1.0, "sph-3d": 0.4}


def build(name: str, mode: str):
    spec = dict(CASES[name])
    spec.pop("warmup", None)
    builder = getattr(jaxsph, spec.pop("builder"))
    base = builder(dtype="float32", **spec)
    if mode == "fixed":
        return base
    if mode == "adaptive":
        return builder(dtype="float32", time_step="adaptive", **spec)
    k = float(base.params.stiffness)  # adaptive runs match k to the CFL dt at v_ref too
    cap = max_stable_dt(base.config, k, float(base.params.rest_density), 1e-12,
                        float(base.params.viscosity)) * (1 - 1e-6)
    return builder(dtype="float32", time_step="adaptive", dt=cap, **spec)


def measure(name: str, t_end: float, repeats: int) -> list[dict]:
    rows = []
    cases = {m: build(name, m) for m in ("fixed", "adaptive", "adaptive-sound")}
    for mode, case in cases.items():  # compile every mode first (not timed)
        jaxsph.simulate(case, t_end=3 * case.config.chunk_length * case.config.dt,
                        progress=False)
    walls = {m: [] for m in cases}
    results = {}
    for _ in range(repeats):  # interleaved, so the machine's load hits every mode alike
        for mode, case in cases.items():
            t0 = time.perf_counter()
            results[mode] = jaxsph.simulate(case, t_end=t_end, progress=False)
            walls[mode].append(time.perf_counter() - t0)
    for mode, case in cases.items():
        res = results[mode]
        obs = res.observables
        row = {
            "case": name, "mode": mode, "fluid": case.n_fluid,
            "boundary": case.n_boundary, "t_end_s": t_end,
            "wall_per_sim_s": statistics.median(walls[mode]) / t_end,
            "walls_s": walls[mode], "steps": int(res.summary["steps"]),
            "dt_cap_s": case.config.dt, "dt_min_s": float(np.min(obs["time_step"])),
            "dt_mean_s": float(np.mean(obs["time_step"])),
            "max_speed_m_s": float(np.max(obs["max_speed"])),
            "v_ref_m_s": case.geometry["v_ref"],
            "density_error_mean": res.summary["density_error_mean"],
            "density_error_max": res.summary["density_error_max"],
            "t_final_s": float(res.state.time),
        }
        if case.scenario.get("name") == "dambreak" or "column_width" in case.geometry:
            row["surge_front_m"] = float(jaxsph.surge_front(res.state.fluid.x, case.config.dx))
        if "wheel_omega_peak_rad_s" in res.summary:
            row["wheel_omega_final_rad_s"] = res.summary["wheel_omega_final_rad_s"]
        rows.append(row)
    fixed = rows[0]["wall_per_sim_s"]
    for row in rows:
        row["wall_ratio_to_fixed"] = row["wall_per_sim_s"] / fixed
    return rows


def table(rows, repeats) -> str:
    """A row per (case, mode): wall per simulated s (× fixed), steps, dt range, errors."""
    lines = [f"float32, from rest, median of {repeats} runs per mode (interleaved):", "",
             "| case | mode | fluid | t_end s | wall s per sim. s (× fixed) | steps | dt min…cap "
             "(mean) | peak speed / v_ref | density error mean, max |",
             "| --- | --- | ---: | ---: | ---: | ---: | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['mode']} | {r['fluid']} | {r['t_end_s']:g} "
                     f"| {r['wall_per_sim_s']:.2f} ({r['wall_ratio_to_fixed']:.2f}×) | {r['steps']} "
                     f"| {r['dt_min_s']:.3g}…{r['dt_cap_s']:.3g} s ({r['dt_mean_s']:.3g}) "
                     f"| {r['max_speed_m_s']:.2f} / {r['v_ref_m_s']:.2f} m/s "
                     f"| {r['density_error_mean']:.2%}, {r['density_error_max']:.2%} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(DEFAULT_CASES), choices=list(CASES))
    ap.add_argument("--t-end", type=float, default=None,
                    help="simulated seconds per run (default per case: %s)" % T_END)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).parent / "figures" / "adaptive_dt.json"))
    args = ap.parse_args()
    rows = []
    for name in args.cases:
        t_end = args.t_end or T_END.get(name, 0.5)
        rows += measure(name, t_end, args.repeats)
        for r in rows[-3:]:
            print(f"{r['case']:9s} {r['mode']:15s} {r['fluid']:6d} fluid  "
                  f"{r['wall_per_sim_s']:7.2f} s wall/sim s (×{r['wall_ratio_to_fixed']:.2f})  "
                  f"{r['steps']:5d} steps  dt {r['dt_min_s']:.3g}…{r['dt_cap_s']:.3g} s "
                  f"(mean {r['dt_mean_s']:.3g})  v_max {r['max_speed_m_s']:.2f}/{r['v_ref_m_s']:.2f}"
                  f"  ρ err mean {r['density_error_mean']:.3%} max {r['density_error_max']:.2%}"
                  + (f"  front {r['surge_front_m']:.3f} m" if "surge_front_m" in r else "")
                  + (f"  ω {r['wheel_omega_final_rad_s']:.3f}" if "wheel_omega_final_rad_s" in r
                     else ""), flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))
    print(f"wrote {args.out}")
    print(f"wrote {write_result('adaptive_dt', table(rows, args.repeats))}")


if __name__ == "__main__":
    main()
