"""Equilibrium draft of a floating box in still water against Archimedes: d = (ρ_b/ρ)·h.

A box of height h and density ρ_b starts at its predicted draft in a tank of still water
(``hydrostatic_tank`` with a ``[[body]]``); a viscosity of 0.01 m²/s damps the start-up
sloshing, which does not change the equilibrium. The draft is the mean water level less
the box's bottom, averaged over the last ``window`` seconds. The mean level comes from the
water's volume (``run.analysis.mean_level``: the water and the box's submerged part fill
the tank's cross-section up to it), free of the sloshing and of finding the particles'
free surface; it is given two ways: with the particles' own volumes m/ρ_i (the level of
the water as it is, compressed by its weight) and with m/ρ0 (as if incompressible).

    python experiments/floating_draft.py            # 2D and 3D, ρ_b = 500 and 800
    python experiments/floating_draft.py --dims 2 --dx 0.02,0.01,0.005 --densities 500

Writes experiments/results/floating_draft.json and prints a table.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import jaxsph
from jaxsph.run.analysis import mean_level

RESULTS = Path(__file__).parent / "results"


def draft(dim, dx, density, t_end, window, width=0.6, fill=0.3, size=0.2, height=0.1):
    """Measured and predicted draft (m) of a size × height (× size) box of ``density``."""
    predicted = density / 1000.0 * height
    bottom = fill - predicted
    lo = [0.5 * width - 0.5 * size, bottom] + ([0.5 * width - 0.5 * size] if dim == 3 else [])
    hi = [0.5 * width + 0.5 * size, bottom + height] + (
        [0.5 * width + 0.5 * size] if dim == 3 else [])
    case = jaxsph.hydrostatic_tank(dim, dx, width=width, fill=fill, viscosity=0.01,
                                   bodies=[{"lower": lo, "upper": hi, "density": density}])
    n = int(round(t_end / case.config.dt))
    every = max(1, int(round(0.05 / case.config.dt)))
    mass = float(case.params.rest_density) * dx ** dim
    tank = (case.geometry["tank_lower"], case.geometry["tank_upper"])
    start = time.perf_counter()
    state, steps, rows = case.state, 0, []
    while steps < n:
        k = min(every, n - steps)
        state, _ = jaxsph.rollout(case, n_steps=k, state=state)
        steps += k
        if float(state.time) >= t_end - window:
            c = np.asarray(state.bodies.position)[0]
            y_b = c[1] - 0.5 * height
            area = size ** (dim - 1)
            own = mean_level(np.sum(mass / np.asarray(state.fluid.rho)), *tank,
                             area, y_b)
            nominal = mean_level(case.n_fluid * mass / 1000.0, *tank, area, y_b)
            rows.append((own - y_b, nominal - y_b, y_b))
    wall = time.perf_counter() - start
    own, nominal, y_b = np.mean(rows, axis=0)
    return {"dim": dim, "dx": dx, "density": density, "n_fluid": case.n_fluid,
            "steps": n, "dt": case.config.dt, "predicted_m": predicted,
            "draft_m": float(own), "error": float(own) / predicted - 1.0,
            "draft_incompressible_m": float(nominal),
            "error_incompressible": float(nominal) / predicted - 1.0,
            "bottom_spread_m": float(np.ptp(np.asarray(rows)[:, 2])), "wall_s": wall}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dims", default="2,3")
    ap.add_argument("--densities", default="500,800")
    ap.add_argument("--dx", default=None, help="spacings, comma-separated (default 0.01 in 2D, "
                                               "0.02 in 3D)")
    ap.add_argument("--t-end", type=float, default=None, help="default 3 s (2D), 2 s (3D)")
    ap.add_argument("--window", type=float, default=1.0)
    args = ap.parse_args(argv)
    rows = []
    for dim in map(int, args.dims.split(",")):
        for density in map(float, args.densities.split(",")):
            for dx in (map(float, args.dx.split(",")) if args.dx else
                       [0.01 if dim == 2 else 0.02]):
                t_end = args.t_end or (3.0 if dim == 2 else 2.0)
                row = draft(dim, dx, density, t_end, args.window)
                rows.append(row)
                print(f"{dim}D dx {dx:g} ρ_b {density:g}: draft {row['draft_m'] * 1e3:.2f} mm "
                      f"({row['error']:+.1%}; as if incompressible "
                      f"{row['draft_incompressible_m'] * 1e3:.2f} mm, "
                      f"{row['error_incompressible']:+.1%}), Archimedes "
                      f"{row['predicted_m'] * 1e3:.2f} mm ({row['n_fluid']} fluid, "
                      f"{row['steps']} steps, {row['wall_s']:.0f} s)", flush=True)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "floating_draft.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
