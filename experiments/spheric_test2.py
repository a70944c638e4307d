"""SPHERIC Test 2 (Kleefsman et al. 2005): 3D dam break hitting a box, water heights H1–H4.

The built-in scene ``spheric_test2`` (jaxsph/data/scenes/spheric_test2.toml: tank
3.22 × 1 × 1 m, water 1.228 × 0.55 m against the far wall, the 0.161 m box on the floor)
is run at each dx with the gauges H1–H4 on the centreline (x = 0.496, 0.992, 1.488,
2.638 m, z = half the built tank's depth; y is up here, the benchmark's z). A gauge reads
the wetted length of its line (the total length where the SPH colour field is ≥ 0.5;
gauge_mode='top': the highest such point).

    python experiments/spheric_test2.py                       # dx = 0.0502 m, ~3 min
    nice -n 5 python experiments/spheric_test2.py --dx 0.0322   # the docs' size, ~18 min
    python experiments/spheric_test2.py --dx 0.0322 --gauge-mode top

Printed per dx: particles, steps, wall time; per gauge the arrival time (first t at which
the height reaches ``--arrival`` = 0.02 m, the measurement's crossing interpolated the same
way) and the RMS height error over 0 ≤ t ≤ 2 s at the measurement's samples (every 0.01 s),
of the raw gauge and of the gauge after a running median over ``--median`` = 0.05 s, which
removes the spikes of spray crossing a gauge line above the water (in gauge_mode='top' a
clump of a few splashed particles above the water sets the reading).
Writes ``experiments/figures/spheric_test2.png``, ``experiments/out/spheric_test2.csv`` and the
table ``docs/results/spheric_test2[_top].md``; with the scene's settings and the default
gauges also validation.md's row, ``docs/results/validation_row_spheric_test2.md`` (at the
finest dx of the run).
"""
from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

import jaxsph
from jaxsph.run.analysis import first_crossing, reference_data
from jaxsph.scenes import scenefile
from common import stamp, write_result

DATA = reference_data("kleefsman_2005_spheric_test2_water_heights.csv")
GAUGE_X = {"H1": 0.496, "H2": 0.992, "H3": 1.488, "H4": 2.638}
#: Gauges whose arrival time is compared (H4 stands in the reservoir: no arrival).
ARRIVING = ("H1", "H2", "H3")
#: The validation issue's targets: arrival within 0.05 s at H1–H3, RMS height error ≤ 0.03 m.
ARRIVAL_TOLERANCE, RMS_TARGET = 0.05, 0.03


def results_table(runs, mode) -> str:
    """A row per dx: size, arrival time differences, RMS errors raw / median-filtered."""
    lines = [f"SPHERIC Test 2, gauge mode `{mode}`: arrival (height ≥ the threshold) minus the "
             "measured one, and the RMS height error over 0–2 s of the raw gauge / after the "
             "running median:", "",
             "| dx m | fluid | in all | steps | wall s | "
             + " | ".join(f"{g} arrival" for g in ARRIVING) + " | "
             + " | ".join(f"{g} RMS m" for g in GAUGE_X) + " |",
             "| ---: |" + " ---: |" * (4 + len(ARRIVING) + len(GAUGE_X))]
    for r in runs:
        lines.append(f"| {r['dx']:g} | {r['fluid']} | {r['total']} | {r['steps']} "
                     f"| {r['wall']:.0f} | "
                     + " | ".join(f"{r['arrival'][g]:+.3f} s" for g in ARRIVING) + " | "
                     + " | ".join(f"{r['raw'][g]:.3f} / {r['filtered'][g]:.3f}" for g in GAUGE_X)
                     + " |")
    return "\n".join(lines)


def validation_row(runs, mode) -> str:
    """validation.md's row, from the finest dx of the run."""
    r = min(runs, key=lambda q: q["dx"])
    arrival = ", ".join(f"{g} {r['arrival'][g]:+.3f} s" for g in ARRIVING)
    rms = ", ".join(f"{g} {r['raw'][g]:.3f} m" for g in GAUGE_X)
    on_time = [g for g in ARRIVING if abs(r["arrival"][g]) <= ARRIVAL_TOLERANCE]
    close = [g for g in GAUGE_X if r["raw"][g] <= RMS_TARGET]

    def verdict(ok, every):
        missed = [g for g in every if g not in ok]
        return "; ".join(([f"**met** at {', '.join(ok)}"] if ok else [])
                         + ([f"**not met** at {', '.join(missed)}"] if missed else []))

    return (f"| SPHERIC Test 2 (Kleefsman et al. 2005), 3D, box obstacle, dx = {r['dx']:g} m "
            f"({r['fluid']} fluid, {r['total']} in all, {r['steps']} steps, {r['wall']:.0f} s) "
            f"| arrival {arrival}; RMS height error over 0–2 s with the `{mode}` gauges (the "
            f"default): {rms}; `gauge_mode = \"top\"`: the SPHERIC tables below | MARIN gauges "
            f"(arrival ±{ARRIVAL_TOLERANCE:g} s at H1–H3: {verdict(on_time, ARRIVING)}; RMS ≤ "
            f"{RMS_TARGET:g} m: {verdict(close, GAUGE_X)}) | {stamp()} |")


def load_reference(path=DATA) -> tuple:
    """(t (K,) s, {gauge: heights (K,) m}) of the measurement."""
    lines = [ln for ln in Path(path).read_text().splitlines() if ln and not ln.startswith("#")]
    names = lines[0].split(",")
    table = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    col = {n.split("_")[0]: table[:, k] for k, n in enumerate(names)}
    return col.pop("t"), col


def running_median(t, h, window: float) -> np.ndarray:
    """Centred running median of h(t) (uniform steps) over ``window`` seconds, per column."""
    k = max(1, int(round(window / float(np.median(np.diff(t))))) // 2)
    pad = np.pad(h, ((k, k),) + ((0, 0),) * (h.ndim - 1), mode="edge")
    stack = np.stack([pad[i:i + len(h)] for i in range(2 * k + 1)])
    return np.median(stack, axis=0)


def run(dx: float, t_end: float, viscosity: float | None, boundary_pressure: str | None,
        gauge_mode: str = "wetted"):
    """One run: (case, t (S,), heights (S, 4) m, wall seconds)."""
    overrides = {"dx": dx}
    if viscosity is not None:
        overrides["viscosity"] = viscosity
    if boundary_pressure is not None:
        overrides["boundary_pressure"] = boundary_pressure
    scene = scenefile.load_scene("spheric_test2").with_overrides(overrides)
    kwargs = scene.builder_kwargs()
    # The tank snaps to whole dx and the water box is filled from its lower corner: put the
    # water's far face on the built far wall, with the benchmark's 1.228 m in whole dx.
    length = round(kwargs["tank_length"] / dx) * dx
    (water,) = kwargs["fluid"]
    cells = round((water["upper"][0] - water["lower"][0]) / dx)
    water = {**water, "lower": [length - cells * dx, *water["lower"][1:]],
             "upper": [length, *water["upper"][1:]]}
    case = jaxsph.custom(**{**kwargs, "fluid": [water]})
    z = 0.5 * float(case.geometry["tank_upper"][2])  # the centreline of the built tank
    case = jaxsph.with_probes(case, jaxsph.Probes(gauge=[[x, z] for x in GAUGE_X.values()],
                                                  gauge_mode=gauge_mode))
    t0 = time.perf_counter()
    result = jaxsph.simulate(case, t_end=t_end, out=None, progress=False)
    wall = time.perf_counter() - t0
    return (case, np.asarray(result.observables["time"]),
            np.asarray(result.observables["probe_gauge"]), wall)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dx", type=float, nargs="+", default=[0.0502],
                    help="particle spacings, m (0.0502, 0.0358, 0.0322, 0.0161 keep the tank "
                         "within 0.4 %% of 3.22 × 1 × 1 m)")
    ap.add_argument("--t-end", type=float, default=2.0, help="s")
    ap.add_argument("--viscosity", type=float, default=None, help="m²/s (default the scene's)")
    ap.add_argument("--boundary-pressure", default=None, choices=("mirror", "akinci"))
    ap.add_argument("--gauge-mode", default="wetted", choices=("wetted", "top"),
                    help="what a gauge reads: the wetted length of its line, or the highest "
                         "wet point")
    ap.add_argument("--median", type=float, default=0.05, help="running-median window, s")
    ap.add_argument("--arrival", type=float, default=0.02, help="arrival: height reaches this, m")
    ap.add_argument("--figure", default="experiments/figures/spheric_test2.png")
    ap.add_argument("--csv", default="experiments/out/spheric_test2.csv")
    args = ap.parse_args()
    t_ref, h_ref = load_reference()
    window = t_ref <= args.t_end + 1e-9
    arrive_ref = {g: first_crossing(t_ref, h_ref[g], args.arrival) for g in ARRIVING}

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(9, 6), sharex=True)
    for ax, g in zip(axes.flat, GAUGE_X):
        ax.plot(t_ref[window], h_ref[g][window], "k.", ms=2, label="Kleefsman 2005 (MARIN)")
    print("measured arrival (h ≥ %.3g m): " % args.arrival
          + ", ".join(f"{g} {arrive_ref[g]:.3f} s" for g in ARRIVING))
    rows, runs = [], []
    print(f"{'dx':>7} {'fluid':>6} {'bound':>6} {'steps':>5} {'wall s':>7} "
          + " ".join(f"{g + ' arr.':>10}" for g in ARRIVING) + " "
          + " ".join(f"{g + ' RMS':>7}" for g in GAUGE_X) + "  (raw / median-filtered)")
    for dx in args.dx:
        case, t, h, wall = run(dx, args.t_end, args.viscosity, args.boundary_pressure,
                               args.gauge_mode)
        hm = running_median(t, h, args.median)
        arrive = {g: first_crossing(t, h[:, k], args.arrival) for k, g in enumerate(GAUGE_X)}

        def rms(series):
            return {g: float(np.sqrt(np.mean((np.interp(t_ref[window], t, series[:, k])
                                              - h_ref[g][window]) ** 2)))
                    for k, g in enumerate(GAUGE_X)}

        raw, filtered = rms(h), rms(hm)
        runs.append({"dx": dx, "fluid": case.n_fluid, "total": case.n_fluid + case.n_boundary,
                     "steps": len(t), "wall": wall, "raw": raw, "filtered": filtered,
                     "arrival": {g: arrive[g] - arrive_ref[g] for g in ARRIVING}})
        print(f"{dx:7.4f} {case.n_fluid:6d} {case.n_boundary:6d} {len(t):5d} {wall:7.1f} "
              + " ".join(f"{arrive[g] - arrive_ref[g]:+9.3f}s" for g in ARRIVING) + " "
              + " ".join(f"{raw[g]:.3f}/{filtered[g]:.3f}" for g in GAUGE_X))
        for ax, (k, g) in zip(axes.flat, enumerate(GAUGE_X)):
            line, = ax.plot(t, hm[:, k], lw=1.2,
                            label=f"jaxsph dx = {dx:g} m ({case.n_fluid} fluid): RMS "
                                  f"{raw[g]:.3f} m raw, {filtered[g]:.3f} m median")
            ax.plot(t, h[:, k], lw=0.4, alpha=0.5, color=line.get_color())
        rows += [(dx, ti, *hi, *hmi) for ti, hi, hmi in zip(t, h, hm)]
    for ax, g in zip(axes.flat, GAUGE_X):
        ax.set_title(f"{g}, x = {GAUGE_X[g]} m", fontsize=9)
        ax.set_ylabel("water height, m")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    for ax in axes[1]:
        ax.set_xlabel("t, s")
    fig.suptitle("SPHERIC Test 2: 3D dam break against a box (iterative SESPH; thin: raw "
                 f"gauge, thick: running median over {args.median:g} s)", fontsize=10)
    fig.tight_layout()
    Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=130)
    Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
    with open(args.csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["dx_m", "t_s", *(f"{g}_m" for g in GAUGE_X),
                    *(f"{g}_median_m" for g in GAUGE_X)])
        w.writerows(rows)
    print(f"wrote {args.figure}, {args.csv}")
    name = "spheric_test2" + ("" if args.gauge_mode == "wetted" else f"_{args.gauge_mode}")
    print(f"wrote {write_result(name, results_table(runs, args.gauge_mode))}")
    if (args.gauge_mode, args.viscosity, args.boundary_pressure, args.t_end, args.median,
            args.arrival) == ("wetted", None, None, 2.0, 0.05, 0.02):
        row = validation_row(runs, args.gauge_mode)
        print(f"wrote {write_result('validation_row_spheric_test2', row, row=True)}")


if __name__ == "__main__":
    main()
