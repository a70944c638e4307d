"""Dam-break surge front vs Martin & Moyce (1952) at several resolutions.

    python experiments/surge_front.py                  # dx = a/25, a/50, a/100 (2D)
    python experiments/surge_front.py --n 50 100 200

Writes ``experiments/out/surge_front.png`` and ``surge_front.csv`` (T, Z per resolution),
prints the relative deviation from the experiment at its sample times, and writes the table
``docs/results/surge_front.md`` (those deviations) and validation.md's row,
``docs/results/validation_row_surge_front.md`` (the largest lead, the lead at the last
sample, how far the resolutions agree).
"""
from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np

import jaxsph
from common import stamp, write_result


def front(n: int, t_end_T: float, viscosity: float):
    case = jaxsph.dambreak(dim=2, dx=1.0 / n, viscosity=viscosity)
    a = case.geometry["column_width"]
    scale = math.sqrt(2 * 9.81 / a)
    state, T, Z = case.state, [0.0], [1.0]
    chunk = max(1, int(round(0.05 / scale / case.config.dt)))
    t0 = time.perf_counter()
    while T[-1] < t_end_T:
        state, _ = jaxsph.rollout(case, n_steps=chunk, state=state, checkpoint=False)
        T.append(float(state.time) * scale)
        Z.append(jaxsph.surge_front(state.fluid.x, case.config.dx) / a)
    return case, np.array(T), np.array(Z), time.perf_counter() - t0


def validation_row(samples, sizes, args) -> str:
    """validation.md's row: the finest resolution's largest lead and its last one, and the
    largest spread between the resolutions."""
    finest = max(sizes)
    lead = [((zs[finest] - z) / z, t) for t, z, zs in samples]
    peak, at = max(lead)
    last, t_last = lead[-1][0], samples[-1][0]
    spread = max((max(zs.values()) - min(zs.values())) / z for t, z, zs in samples)
    grids = ", ".join(f"a/{n}" for n in sizes)
    return (f"| surge front, dam break 2D, dx = {grids} ({sizes[finest][0]} particles at "
            f"a/{finest}), ν = {args.viscosity:g} m²/s | the front leads the experiment by at "
            f"most {100 * peak:.0f} % (T = {at:.2f}), {100 * last:.0f} % at T = {t_last:.2f} (a/{finest}); "
            f"the resolutions agree within {100 * spread:.0f} % of Z; the table below | Martin & Moyce "
            f"1952 | {stamp()} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[25, 50, 100], help="particles across a")
    ap.add_argument("--viscosity", type=float, default=1e-6)
    ap.add_argument("--t-end", type=float, default=3.0, help="T = t√(2g/a)")
    ap.add_argument("--out", default="experiments/out")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ref = jaxsph.martin_moyce()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.plot(ref[:, 0], ref[:, 1], "ko", label="Martin & Moyce 1952")
    rows = []
    print(f"{'T':>5} {'MM Z':>6} " + " ".join(f"{'a/' + str(n):>12}" for n in args.n))
    results, sizes = [], {}
    for n in args.n:
        case, T, Z, wall = front(n, args.t_end, args.viscosity)
        results.append((n, T, Z))
        sizes[n] = (case.n_fluid, wall)
        ax.plot(T, Z, label=f"jaxsph dx = a/{n} ({case.n_fluid} particles, {wall:.0f} s)")
        rows += [(n, t, z) for t, z in zip(T, Z)]
    samples = []  # (T, Z experiment, {n: Z}) at the experiment's times
    for t, z in ref:
        if t > args.t_end:
            break
        zs = {n: float(np.interp(t, T, Z)) for n, T, Z in results}
        samples.append((float(t), float(z), zs))
        print(f"{t:5.2f} {z:6.2f} " + " ".join(f"{f'{v:6.2f} ({(v - z) / z:+.0%})':>12}"
                                                for v in zs.values()))
    lines = [f"2D dam break, iterative SESPH, ν = {args.viscosity:g} m²/s: the front Z = z/a "
             "against Martin & Moyce (1952) at their sample times (in brackets: the lead over "
             "the experiment):", "",
             "| T | Martin & Moyce | " + " | ".join(
                 f"dx = a/{n} ({sizes[n][0]} particles, {sizes[n][1]:.0f} s)" for n in args.n)
             + " |", "| ---: | ---: |" + " ---: |" * len(args.n)]
    for t, z, zs in samples:
        lines.append(f"| {t:.2f} | {z:.2f} | " + " | ".join(
            f"{v:.2f} ({(v - z) / z:+.0%})" for v in zs.values()) + " |")
    print(f"wrote {write_result('surge_front', chr(10).join(lines))}")
    print(f"wrote {write_result('validation_row_surge_front', validation_row(samples, sizes, args), row=True)}")
    ax.set_xlabel("T = t √(2g/a)")
    ax.set_ylabel("Z = z / a")
    ax.set_title(f"2D dam break, iterative SESPH, ν = {args.viscosity:g} m²/s")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "surge_front.png", dpi=120)
    with open(out / "surge_front.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["particles_across_a", "T", "Z"])
        w.writerows(rows)
    print(f"wrote {out / 'surge_front.png'}, {out / 'surge_front.csv'}")


if __name__ == "__main__":
    main()
