"""Hydrostatic stability of floating boxes: the metacentric height GM = KB + BM − KG
predicts which returns upright from a heel and which capsizes.

For a uniform box of beam B, height H and density ρ_b floating at draft T = (ρ_b/ρ)·H
(2D: per unit depth), measured from its keel K: KB = T/2 (the centre of buoyancy),
BM = I_wl/V = B³/12 / (B·T) = B²/(12·T) (the metacentre above it), KG = H/2 (the centre
of gravity). GM > 0: a heel is righted; GM < 0: the box capsizes. Two boxes of the same
density ρ_b = 500: a wide one (B 0.2, H 0.1: GM = +0.042 m) heeled 20°, and a tall one
(B 0.1, H 0.2: GM = −0.042 m) heeled 5°.

    python experiments/floating_stability.py            # dx 0.01, 3 s
    python experiments/floating_stability.py --dx 0.02

Writes experiments/results/floating_stability.json and experiments/results/
floating_stability.png (the angle of each box over time).
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

import jaxsph

RESULTS = Path(__file__).parent / "results"


def metacentric_height(beam, height, density, rho=1000.0) -> float:
    """GM = KB + BM − KG of a uniform floating box, m."""
    draft = density / rho * height
    return 0.5 * draft + beam * beam / (12.0 * draft) - 0.5 * height


def heel(dx, beam, height, angle, density=500.0, t_end=3.0, width=0.8, fill=0.35):
    """The angle (deg) over time of a box released heeled by ``angle`` degrees at its
    draft, its centre over the tank's middle."""
    draft = density / 1000.0 * height
    centre = [0.5 * width, fill - draft + 0.5 * height]
    lo = [centre[0] - 0.5 * beam, centre[1] - 0.5 * height]
    hi = [centre[0] + 0.5 * beam, centre[1] + 0.5 * height]
    case = jaxsph.hydrostatic_tank(2, dx, width=width, fill=fill, viscosity=0.002, bodies=[
        {"lower": lo, "upper": hi, "density": density, "angle": angle}])
    n = int(round(t_end / case.config.dt))
    start = time.perf_counter()
    _, obs = jaxsph.rollout(case, n_steps=n)
    return (np.asarray(obs.time), np.degrees(np.asarray(obs.body_orientation)[:, 0]),
            time.perf_counter() - start, case)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dx", type=float, default=0.01)
    ap.add_argument("--t-end", type=float, default=3.0)
    args = ap.parse_args(argv)
    rows = []
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    for name, beam, height, angle in (("wide", 0.2, 0.1, 20.0), ("tall", 0.1, 0.2, 5.0)):
        gm = metacentric_height(beam, height, 500.0)
        t, theta, wall, case = heel(args.dx, beam, height, angle, t_end=args.t_end)
        tail = t > t[-1] - 0.5
        final = float(np.mean(np.abs(theta[tail])))
        rows.append({"box": name, "beam": beam, "height": height, "dx": args.dx,
                     "GM_m": gm, "start_deg": angle, "final_mean_abs_deg": final,
                     "max_abs_deg": float(np.max(np.abs(theta))), "steps": len(t),
                     "n_fluid": case.n_fluid, "wall_s": wall,
                     "verdict": "upright" if final < 0.5 * angle else "capsized"})
        ax.plot(t, theta, label=f"{name}: GM = {gm * 1e3:+.0f} mm")
        print(f"{name} box (B {beam} m, H {height} m): GM {gm * 1e3:+.1f} mm, heel {angle:g}° → "
              f"|θ| {final:.1f}° over the last 0.5 s ({rows[-1]['verdict']}); "
              f"{len(t)} steps, {wall:.0f} s", flush=True)
    ax.axhline(90, color="0.7", lw=0.8)
    ax.axhline(-90, color="0.7", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("heel θ [deg]")
    ax.legend()
    fig.tight_layout()
    RESULTS.mkdir(exist_ok=True)
    fig.savefig(RESULTS / "floating_stability.png", dpi=120)
    (RESULTS / "floating_stability.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
