"""Wall pressure of the 2D dam break against Buchner's (2002) sensor P1.

The Colagrossi & Landrini (2003) dam break: a column H = 0.6 m high and 2H wide at the back
of a tank 5.366H × 3H; P1 sits on the downstream wall at y = 0.2H. The built-in scene
``buchner_dambreak`` (jaxsph/data/scenes/buchner_dambreak.toml) is run at each dx, with
three pressure probes at P1's height, all placed from the built tank's wall face x = L:

* ``wall`` — ``jaxsph.wall_probe``: dx/2 inside the fluid, where the first layer's
  centres lie (the P1 reading compared below);
* ``face`` — on the wall face itself (the Shepard sum sees half a kernel of fluid);
* ``bulk`` — one support radius H_k = 2·dx inside, beyond the first layers.

    python experiments/buchner_wall_pressure.py                    # dx = 0.02, 0.01 m
    python experiments/buchner_wall_pressure.py --dx 0.005 --boundary-pressure mirror

The scene's boundary pressure is Adami et al.'s extrapolated wall pressure (``adami``);
``--boundary-pressure mirror|akinci`` compares the other rules.

Scaling: T = t√(g/H), P = p/(ρ0 g H). SPH pressure noise is removed with a centred moving
average over ΔT = ``--window`` (default 0.1, i.e. 25 ms; the noise is step-to-step, ~30
steps per window at dx = 0.01). Printed per dx: particles, steps, wall time, the impact
time (the first T at which the filtered P1 reaches ``--threshold`` = 0.1, the experiment's
own crossing interpolated the same way) and three mean |ΔP| (``compare``): the plain mean
at the experiment's samples over 2 ≤ T ≤ 7, the time mean over the same window, and the
plain mean over the first impact 2.3 ≤ T ≤ 3 (the three metrics of Marrone et al. 2011). Writes ``experiments/figures/buchner_p1.png``,
``experiments/out/buchner_p1.csv`` and the table ``docs/results/buchner_p1[_RULE].md`` (RULE:
``--boundary-pressure`` where given); with the scene's settings also validation.md's row,
``docs/results/validation_row_buchner.md`` (at the dx of the run: the default 0.02 and 0.01 m
are H/30 and H/60; add 0.005 for H/120, ~10 min more).
"""
from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np

import jaxsph
from jaxsph.run.analysis import first_crossing, reference_data
from jaxsph.scenes import scenefile
from common import stamp, write_result

H = 0.6
G = 9.81
DATA = reference_data("buchner_2002_dambreak_wall_pressure_P1.csv")
PLACEMENTS = ("wall", "face", "bulk")


def load_reference(path=DATA) -> np.ndarray:
    """Buchner's P1 as (K, 2) rows (T, P), sorted by T."""
    rows = [ln.split(",") for ln in Path(path).read_text().splitlines()
            if ln and not ln.startswith("#") and not ln.startswith("sensor")]
    ref = np.array([[float(r[1]), float(r[2])] for r in rows if r[0] == "P1"])
    return ref[np.argsort(ref[:, 0])]


def moving_average(T, P, window: float) -> np.ndarray:
    """Centred moving average of P(T) over ΔT = window (uniform steps; shrinks at the ends)."""
    k = max(1, int(round(window / float(np.median(np.diff(T))))))
    kernel = np.ones(k) / k
    num = np.convolve(P, kernel, mode="same")
    den = np.convolve(np.ones_like(P), kernel, mode="same")
    return num / den


def probe_points(case) -> dict:
    """The three P1 probes for this case's built tank: placement → (x, y), m."""
    dx = case.config.dx
    face = [float(case.geometry["tank_upper"][0]), 0.2 * H]
    return {"wall": jaxsph.wall_probe(face, [-1.0, 0.0], dx), "face": face,
            "bulk": [face[0] - case.config.support_radius, face[1]]}


def run(dx: float, boundary_pressure: str, viscosity: float | None, t_end_T: float,
        iterations: int | None = None):
    """One run of the built-in scene: (case, T (S,), {placement: P (S,)}, wall seconds,
    the run's summary)."""
    overrides = {"dx": dx}
    if boundary_pressure is not None:
        overrides["boundary_pressure"] = boundary_pressure
    if viscosity is not None:
        overrides["viscosity"] = viscosity
    if iterations is not None:
        overrides["iterations"] = iterations
    scene = scenefile.load_scene("buchner_dambreak").with_overrides(overrides)
    case = scene.build()
    points = probe_points(case)
    case = jaxsph.with_probes(case, jaxsph.Probes(pressure=[points[k] for k in PLACEMENTS]))
    scale = math.sqrt(G / H)
    t0 = time.perf_counter()
    result = jaxsph.simulate(case, t_end=t_end_T / scale, out=None, progress=False)
    wall = time.perf_counter() - t0
    T = np.asarray(result.observables["time"]) * scale
    p = np.asarray(result.observables["probe_pressure"]) / (float(case.params.rest_density) * G * H)
    return case, T, {k: p[:, i] for i, k in enumerate(PLACEMENTS)}, wall, result.summary


#: The windows of the |ΔP| metrics, in T: the whole record compared (2 ≤ T ≤ 7) and the
#: first impact (2.3 ≤ T ≤ 3), as Marrone et al. (2011) report them.
WINDOW = (2.0, 7.0)
IMPACT_WINDOW = (2.3, 3.0)
#: Marrone et al. (2011)'s δ-SPH at the same metrics (plain, time, impact), the yardstick,
#: and the validation issue's targets: plain mean |ΔP| ≤ 0.12, the impact time within 5 %.
MARRONE = {"plain": (0.12, 0.14), "time": (0.08, 0.09), "impact": (0.045, 0.09)}
PLAIN_TARGET, IMPACT_TOLERANCE = 0.12, 0.05


def h_over(dx: float) -> str:
    """dx as a fraction of H: 'H/60'."""
    return f"H/{H / dx:.0f}"


def results_table(runs, ref_impact, rule) -> str:
    """A row per (dx, probe): size, the impact time, the three |ΔP| metrics."""
    lines = [f"Buchner P1, {rule} boundary pressure; the experiment's impact at T = "
             f"{ref_impact:.3f}; mean |ΔP| over 2 ≤ T ≤ 7 (plain, time-weighted) and "
             "2.3 ≤ T ≤ 3 (first impact), after a centred moving average:", "",
             "| dx | fluid | steps | wall s | probe | impact T (vs experiment) | plain | time "
             "| first impact |", "| --- | ---: | ---: | ---: | --- | --- | ---: | ---: | ---: |"]
    for r in runs:
        for name in PLACEMENTS:
            t_imp, dp = r["probes"][name]
            lines.append(f"| {r['dx']:g} m ({h_over(r['dx'])}) | {r['fluid']} | {r['steps']} "
                         f"| {r['wall']:.0f} | {name} | {t_imp:.3f} "
                         f"({(t_imp - ref_impact) / ref_impact:+.1%}) | {dp['plain']:.3f} "
                         f"| {dp['time']:.3f} | {dp['impact']:.3f} |")
    return "\n".join(lines)


def validation_row(runs, ref_impact, rule) -> str:
    """validation.md's row (the wall probe at each dx) and the verdicts."""
    sizes = " and ".join(f"{h_over(r['dx'])} ({r['fluid']} particles, {r['steps']} steps, "
                         f"{r['wall']:.0f} s)" for r in runs)
    wall = [(r, *r["probes"]["wall"]) for r in runs]
    impacts = ", ".join(f"{t:.3f} ({100 * (t - ref_impact) / ref_impact:+.1f} %) at {h_over(r['dx'])}"
                        for r, t, _ in wall)
    metrics = ", ".join(f"{h_over(r['dx'])} {dp['plain']:.3f} · {dp['time']:.3f} · "
                        f"{dp['impact']:.3f}" for r, _, dp in wall)
    finest, _, dp = min(wall, key=lambda w: w[0]["dx"])
    ok_impact = [h_over(r["dx"]) for r, t, _ in wall
                 if abs(t - ref_impact) / ref_impact <= IMPACT_TOLERANCE]
    missed = [h_over(r["dx"]) for r, _, _ in wall if h_over(r["dx"]) not in ok_impact]
    impact_verdict = "; ".join(([f"**met** at {', '.join(ok_impact)}"] if ok_impact else [])
                               + ([f"**not met** at {', '.join(missed)}"] if missed else []))
    plain = ("**met**" if dp["plain"] <= PLAIN_TARGET else "**not met**") + \
        f", {dp['plain']:.3f} at {h_over(finest['dx'])}"
    yard = " · ".join(f"{lo:g}–{hi:g}" for lo, hi in MARRONE.values())
    return (f"| Buchner (2002) P1, Colagrossi & Landrini dam break (H = {H:g} m), the scene's "
            f"`{rule}` boundary pressure" + (" (Adami et al. 2012)" if rule == "adami" else "")
            + f", dx = {sizes} | impact at T = "
            f"{impacts}, vs {ref_impact:.3f}; mean \\|ΔP\\| over 2 ≤ T ≤ 7 after a centred "
            "ΔT = 0.1 moving average, plain · time-weighted · first impact (2.3 ≤ T ≤ 3): "
            f"{metrics}; the other boundary rules: the P1 tables below | Buchner 2002; Marrone "
            f"et al. 2011 δ-SPH {yard} (plain ≤ {PLAIN_TARGET:g}: {plain}; time-weighted "
            f"{dp['time']:.3f} against δ-SPH's {MARRONE['time'][0]:g}–{MARRONE['time'][1]:g}; "
            f"impact ±{IMPACT_TOLERANCE * 100:g} %: {impact_verdict}) | {stamp()} (`--dx 0.005` "
            "for H/120, `--boundary-pressure mirror`) |")


def compare(T, P, ref, window, threshold):
    """(impact T, |ΔP| metrics, filtered P) of one probe series.

    The metrics (a dict): ``plain`` the mean |ΔP| at the experiment's samples in 2 ≤ T ≤ 7
    (the digitised samples crowd at the impact, so this weights it more); ``time`` the time
    mean ∫|ΔP| dT / 5 over the same window (trapezoids between the samples); ``impact``
    the plain mean over the first impact, 2.3 ≤ T ≤ 3."""
    smooth = moving_average(T, P, window)
    t_impact = first_crossing(T, smooth, threshold, after=1.0)  # P1 is dry before T = 1
    err = np.abs(np.interp(ref[:, 0], T, smooth) - ref[:, 1])

    def within(lo, hi):
        return (ref[:, 0] >= lo) & (ref[:, 0] <= hi)

    sel = within(*WINDOW)
    t, e = ref[sel, 0], err[sel]
    metrics = {"plain": float(np.mean(e)),
               "time": float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(t)) / (t[-1] - t[0])),
               "impact": float(np.mean(err[within(*IMPACT_WINDOW)]))}
    return t_impact, metrics, smooth


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dx", type=float, nargs="+", default=[0.02, 0.01],
                    help="particle spacings, m (0.02, 0.01, 0.005 keep the tank at 3.22 m)")
    ap.add_argument("--boundary-pressure", default=None,
                    choices=("mirror", "akinci", "adami"),
                    help="default: the scene's (jaxsph/data/scenes/buchner_dambreak.toml)")
    ap.add_argument("--viscosity", type=float, default=None,
                    help="m²/s (default: the scene's, 1e-6)")
    ap.add_argument("--iterations", type=int, default=None,
                    help="SESPH pressure iterations (default: the scene's, 10)")
    ap.add_argument("--window", type=float, default=0.1, help="moving-average window, ΔT")
    ap.add_argument("--threshold", type=float, default=0.1, help="impact: P reaches this")
    ap.add_argument("--t-end", type=float, default=7.5, help="T = t√(g/H)")
    ap.add_argument("--figure", default="experiments/figures/buchner_p1.png")
    ap.add_argument("--csv", default="experiments/out/buchner_p1.csv")
    args = ap.parse_args()
    ref = load_reference()
    ref_impact = first_crossing(ref[:, 0], ref[:, 1], args.threshold, after=1.0)
    ref_sel = ref[(ref[:, 0] >= 2.0) & (ref[:, 0] <= 7.0)]

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.plot(ref[:, 0], ref[:, 1], "k.", ms=3, label="Buchner 2002, P1 (experiment)")
    rows, runs = [], []
    print(f"experiment: impact T = {ref_impact:.3f} (P ≥ {args.threshold}), "
          f"{len(ref_sel)} samples in 2 ≤ T ≤ 7")
    rule = args.boundary_pressure or "the scene's"
    print(f"boundary pressure {rule}; filter: centred moving average, ΔT = {args.window}")
    print(f"{'dx':>7} {'fluid':>6} {'bound':>6} {'steps':>6} {'wall s':>7} {'probe':>5} "
          f"{'T_imp':>6} {'ΔT_imp':>7} {'|ΔP|':>6} {'time':>6} {'impact':>6}")
    for dx in args.dx:
        case, T, series, wall, summary = run(dx, args.boundary_pressure, args.viscosity,
                                             args.t_end, args.iterations)
        rule = case.config.boundary_pressure
        runs.append({"dx": dx, "fluid": case.n_fluid, "steps": len(T), "wall": wall,
                     "probes": {}})
        for name in PLACEMENTS:
            t_imp, dp, smooth = compare(T, series[name], ref, args.window, args.threshold)
            runs[-1]["probes"][name] = (t_imp, dp)
            print(f"{dx:7.4f} {case.n_fluid:6d} {case.n_boundary:6d} {len(T):6d} {wall:7.1f} "
                  f"{name:>5} {t_imp:6.3f} {(t_imp - ref_impact) / ref_impact:+7.1%} "
                  f"{dp['plain']:6.3f} {dp['time']:6.3f} {dp['impact']:6.3f}", flush=True)
            rows += [(dx, rule, name, t, p, s) for t, p, s in zip(T, series[name], smooth)]
            if name == "wall":
                line, = ax.plot(T, smooth, lw=1.2,
                                label=f"jaxsph dx = {dx:g} m ({case.n_fluid} particles): "
                                      f"mean |ΔP| {dp['plain']:.3f}")
                ax.plot(T, series[name], lw=0.3, alpha=0.35, color=line.get_color())
    ax.axvspan(2.0, 7.0, color="0.9", zorder=0)
    ax.set_xlim(0, args.t_end)
    ax.set_ylim(-0.2, 1.6)
    ax.set_xlabel("T = t √(g/H)")
    ax.set_ylabel("P = p / (ρ g H)")
    ax.set_title(f"dam break, P1 at y = 0.2H on the downstream wall ({rule} "
                 f"boundary pressure;\nthin: raw probe, thick: moving average ΔT = {args.window})",
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=130)
    Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
    with open(args.csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["dx_m", "boundary_pressure", "probe", "T", "P_raw", "P_filtered"])
        w.writerows(rows)
    print(f"wrote {args.figure}, {args.csv}")
    name = "buchner_p1" + (f"_{args.boundary_pressure}" if args.boundary_pressure else "")
    print(f"wrote {write_result(name, results_table(runs, ref_impact, rule))}")
    if (args.boundary_pressure, args.viscosity, args.iterations, args.window,
            args.threshold, args.t_end) == (None, None, None, 0.1, 0.1, 7.5):
        row = validation_row(runs, ref_impact, rule)
        print(f"wrote {write_result('validation_row_buchner', row, row=True)}")


if __name__ == "__main__":
    main()
