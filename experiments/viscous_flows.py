"""Start-up of plane Poiseuille and Couette flow against Morris, Fox & Zhu (1997): profiles
at the tabulated times and the effective viscosity of the SPH viscous term with its walls.

    python experiments/viscous_flows.py                  # both flows, cubic & wendland × sesph & basic
    python experiments/viscous_flows.py --rows 30 --flows poiseuille --kernels cubic

Morris's case (``jaxsph.scenes.channels``, defaults): walls 1 mm apart, ν = 1e-6 m²/s, so
τ = νt/L² is t in seconds; Poiseuille driven by F = 2e-4 m/s² (u_max = F L²/(8ν) =
2.5e-5 m/s), Couette by the upper wall at V0 = 2.5e-5 m/s (Re = 0.025 both). Default settings
of the builders (hexagonal lattice, ``--rows`` ≈ 40 fluid rows across, H = 2dx cubic / 3dx
Wendland, no-slip walls with the Adami ghost velocity, calibrated ν, pressure_clamp 'none',
float64), except that dt is shortened (by < 1 %) to a whole fraction of the first tabulated
time, so that every τ of the tables (0.0225, 0.045, 0.1125, 0.225) is a whole number of steps.

Reported per flow × kernel × solver: at each τ the largest deviation, over all particles,
of u/u_max from the series (``../shared/data/morris_1997_*_startup.csv`` is the series
tabulated; the script evaluates it at each particle's η = y/L with
``channels.poiseuille_profile``/``couette_profile``, and checks that it reproduces the
file's columns), and ν_eff/ν: the viscosity whose series fits the particle velocities best
(least squares) at each τ and over all four τ together. For Poiseuille with viscosity ν_eff,
u/u_max(ν) = (ν/ν_eff)·f(η, τ ν_eff/ν); for Couette, u/V0 = f(η, τ ν_eff/ν).

Writes ``experiments/figures/poiseuille_couette.png`` (profiles of one run per flow against
the series), ``experiments/out/viscous_flows.json`` (every number) and the tables the docs
include: ``docs/results/viscous_flows[_SETTINGS].md`` (a row per run; SETTINGS names what
differs from the defaults, e.g. ``_sample``, ``_square``, ``_rows30``) and, from the default
matrix only, validation.md's three rows ``docs/results/validation_row_viscous_flows.md``.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from jaxsph.run.analysis import reference_data  # noqa: E402
from jaxsph.run.rollout import rollout  # noqa: E402
from jaxsph.scenes.channels import (couette, couette_profile, poiseuille,  # noqa: E402
                                    poiseuille_profile)
from common import stamp, write_result  # noqa: E402

DATA = reference_data()  # the package's copies of ../shared/data's tables
FILES = {"poiseuille": "morris_1997_poiseuille_startup.csv",
         "couette": "morris_1997_couette_startup.csv"}
TAUS = (0.0225, 0.045, 0.1125, 0.225)
HERE = Path(__file__).resolve().parent
#: Targets of the validation issue: the largest deviation from the series, × u_max, and
#: the effective viscosity's relative distance from the set one.
MAX_ERROR, NU_TOLERANCE = 0.02, 0.05
#: The default matrix (what validation.md's rows describe).
DEFAULTS = {"rows": 40, "flows": "poiseuille,couette", "kernels": "cubic,wendland",
            "solvers": "sesph,basic", "wall_viscosity": None, "lattice": None}


def table(flow: str, data=DATA):
    """(η (K,), {τ: u/u_ref (K,)}) of a Morris start-up table."""
    lines = [ln for ln in (Path(data) / FILES[flow]).read_text().splitlines()
             if ln.strip() and not ln.startswith("#")]
    header = lines[0].split(",")
    rows = np.array([[float(c) for c in ln.split(",")] for ln in lines[1:]])
    cols = {float(h.split("tau")[1]): rows[:, k] for k, h in enumerate(header)
            if h.startswith("u_tau") and h != "u_tauinf"}
    return rows[:, 0], cols


def model(flow: str, eta, tau, ratio=1.0):
    """u/u_ref of the series for a fluid of viscosity ratio·ν (see the module note)."""
    if flow == "poiseuille":
        return poiseuille_profile(eta, tau * ratio) / ratio
    return couette_profile(eta, tau * ratio)


def fit_ratio(flow: str, samples):
    """ν_eff/ν minimising Σ (u − model)² over ``samples`` [(η, τ, u/u_ref), …]: golden
    section search on [0.3, 1.7] (the misfit is unimodal in the ratio here)."""
    def misfit(r):
        return sum(float(np.sum((u - model(flow, eta, tau, r)) ** 2)) for eta, tau, u in samples)
    lo, hi = 0.3, 1.7
    g = (math.sqrt(5) - 1) / 2
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = misfit(a), misfit(b)
    while hi - lo > 1e-5:
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = misfit(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = misfit(b)
    return 0.5 * (lo + hi)


def build(flow: str, kernel: str, solver: str, rows: int, **settings):
    """The flow's case at default settings, dt shortened to a whole fraction of TAUS[0]:
    (case, steps per TAUS[0])."""
    builder = poiseuille if flow == "poiseuille" else couette
    width = 1e-3
    probe = builder(dx=width / rows, kernel=kernel, solver=solver, **settings)
    t0 = TAUS[0] * width**2 / float(probe.params.viscosity)
    n = int(math.ceil(t0 / probe.config.dt - 1e-9))
    return builder(dx=width / rows, kernel=kernel, solver=solver, dt=t0 / n, **settings), n


def run(flow: str, kernel: str, solver: str, rows: int = 40, **settings) -> dict:
    """Run one flow to the last tabulated τ; errors and ν_eff/ν per τ (see the module note)."""
    case, n = build(flow, kernel, solver, rows, **settings)
    width = case.geometry["channel_width"]
    u_ref = case.geometry["steady_speed"]
    nu = float(case.params.viscosity)
    state, nbrs = case.state, None
    out = {"flow": flow, "kernel": kernel, "solver": solver, "n_fluid": case.n_fluid,
           "dx": case.config.dx, "dt": case.config.dt, "lattice": case.geometry["lattice"],
           "wall_viscosity": case.config.wall_viscosity, "taus": [], "max_error": [],
           "nu_ratio": [], "profiles": {}}
    samples = []
    t_start = time.perf_counter()
    chunks = [round(t / TAUS[0]) for t in TAUS]
    done = 0
    finite = True
    for tau, c in zip(TAUS, chunks):
        while done < c:
            state, obs, nbrs = rollout(case, case.params, n, state=state, neighbours=nbrs,
                                       checkpoint=False, return_neighbours=True)
            finite = finite and bool(np.all(np.asarray(obs.finite)))
            done += 1
        t = float(state.time)
        x, v = np.asarray(state.fluid.x), np.asarray(state.fluid.v)
        eta, u = x[:, 1] / width, v[:, 0] / u_ref
        tau_t = nu * t / width**2
        err = float(np.max(np.abs(u - model(flow, eta, tau_t))))
        samples.append((eta, tau_t, u))
        out["taus"].append(tau_t)
        out["max_error"].append(err)
        out["nu_ratio"].append(fit_ratio(flow, [samples[-1]]))
        out["profiles"][f"{tau:g}"] = [eta.tolist(), u.tolist()]
    out["nu_ratio_all"] = fit_ratio(flow, samples)
    out["wall_s"] = time.perf_counter() - t_start
    out["steps"] = done * n
    out["finite"] = finite
    return out


def check_tables():
    """The series as evaluated here against the tabulated columns: largest difference."""
    worst = 0.0
    for flow in FILES:
        eta, cols = table(flow)
        for tau, u in cols.items():
            worst = max(worst, float(np.max(np.abs(model(flow, eta, tau) - u))))
    return worst


def figure(results, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    flows = [f for f in FILES if any(r["flow"] == f for r in results)]
    fig, axes = plt.subplots(1, len(flows), figsize=(5.2 * len(flows), 4.2), squeeze=False)
    for ax, flow in zip(axes[0], flows):
        r = next(r for r in results if r["flow"] == flow)
        eta_t, cols = table(flow)
        for k, tau in enumerate(TAUS):
            colour = f"C{k}"
            eta, u = (np.asarray(a) for a in r["profiles"][f"{tau:g}"])
            ax.plot(u, eta, ".", ms=2, color=colour, alpha=0.5)
            ax.plot(cols[tau], eta_t, "-", color=colour, lw=1,
                    label=f"τ = {tau:g}: max err {r['max_error'][k]:.3f}")
        ax.set_xlabel("u / u_max" if flow == "poiseuille" else "u / V0")
        ax.set_ylabel("y / L")
        ax.set_title(f"{flow} start-up ({r['kernel']}, {r['solver']}, {r['n_fluid']} particles)\n"
                     "dots: SPH; lines: Morris et al. 1997 series", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)


def results_table(results) -> str:
    """A row per run: particles, steps, the largest error at each τ, ν_eff/ν."""
    r0 = results[0]
    lines = [f"Plane start-up flows (Morris et al. 1997), {r0['lattice']} lattice, wall "
             f"viscosity {r0['wall_viscosity']}, float64; max |u − series| / u_max and "
             "ν_eff/ν at τ = " + ", ".join(f"{t:g}" for t in TAUS) + ":", "",
             "| flow | kernel | solver | fluid | steps | max error per τ | ν_eff/ν per τ "
             "| ν_eff/ν, all τ | s |", "| --- | --- | --- | ---: | ---: | --- | --- | ---: | ---: |"]
    for r in results:
        lines.append(f"| {r['flow']} | {r['kernel']} | {r['solver']} | {r['n_fluid']} "
                     f"| {r['steps']} | " + " / ".join(f"{e:.3f}" for e in r["max_error"])
                     + " | " + " / ".join(f"{q:.3f}" for q in r["nu_ratio"])
                     + f" | {r['nu_ratio_all']:.3f} | {r['wall_s']:.0f}"
                     + ("" if r["finite"] else " (not finite)") + " |")
    return "\n".join(lines)


def exponent(x: float) -> str:
    """x to one digit in e-notation: 1e-4."""
    return f"{x:.0e}".replace("e-0", "e-").replace("e+00", "")


def verdict(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def validation_rows(results) -> str:
    """validation.md's three rows (Poiseuille, Couette, effective viscosity) from the
    default matrix: the numbers, and the verdicts against the issue's targets."""
    def pick(**match):
        return [r for r in results if all(r[k] == v for k, v in match.items())]

    first = pick(flow="poiseuille")
    counts = " / ".join(str(pick(flow="poiseuille", kernel=k)[0]["n_fluid"])
                        for k in ("cubic", "wendland"))
    taus = ", ".join(f"{t:g}" for t in TAUS)
    cmd = stamp()
    rows = []
    for flow, name in (("poiseuille", "Poiseuille"), ("couette", "Couette")):
        runs = pick(flow=flow)
        worst = max(max(r["max_error"]) for r in runs)
        per_kernel = "; ".join(
            f"{k}: " + " / ".join(f"{e:.3f}" for e in pick(flow=flow, kernel=k,
                                                          solver="sesph")[0]["max_error"])
            for k in ("cubic", "wendland"))
        solvers = max(abs(a - b) for k in ("cubic", "wendland")
                      for a, b in zip(pick(flow=flow, kernel=k, solver="sesph")[0]["max_error"],
                                      pick(flow=flow, kernel=k, solver="basic")[0]["max_error"]))
        what = (f"plane {name} start-up, 2D, {first[0]['lattice']} lattice, {DEFAULTS['rows']} "
                f"rows ({counts} particles cubic / Wendland, float64)" if flow == "poiseuille"
                else f"plane {name} start-up, same settings")
        rows.append(f"| {what} | max \\|Δu\\|/u_max at τ = {taus} (iterative SESPH): "
                    f"{per_kernel}; the basic solver's within {exponent(solvers)} of these; worst of "
                    f"all runs {worst:.3f} | Morris, Fox & Zhu 1997 series (≤ {MAX_ERROR:g}: "
                    f"{verdict(worst <= MAX_ERROR)}) | {cmd} |")
    ratios = [q for r in results for q in r["nu_ratio"]]
    alls = [r["nu_ratio_all"] for r in results]
    ok = all(abs(q - 1) <= NU_TOLERANCE for q in ratios)
    rows.append(f"| effective viscosity at default settings, walls included | ν_eff/ν = "
                f"{min(ratios):.3f}–{max(ratios):.3f} over {len(TAUS)} τ × 2 flows × 2 kernels × "
                f"2 solvers (fit over all τ: {min(alls):.3f}–{max(alls):.3f}); with the walls' "
                "own sample velocities and on a square lattice: the viscous-flow tables below "
                f"| the set ν (±{NU_TOLERANCE * 100:g} %: {verdict(ok)} for the channels) | {cmd}; "
                "the same with `--wall-viscosity sample`, `--lattice square` |")
    return "\n".join(rows)


def result_name(args) -> str:
    """docs/results/ name of this run's table: viscous_flows plus what differs from the
    defaults."""
    parts = ["viscous_flows"]
    for key in ("wall_viscosity", "lattice"):
        if getattr(args, key) is not None:
            parts.append(getattr(args, key))
    if args.rows != DEFAULTS["rows"]:
        parts.append(f"rows{args.rows}")
    for key in ("flows", "kernels", "solvers"):
        if getattr(args, key) != DEFAULTS[key]:
            parts.append(getattr(args, key).replace(",", "-"))
    return "_".join(parts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", type=int, default=40, help="fluid rows across the channel (40)")
    ap.add_argument("--flows", default="poiseuille,couette")
    ap.add_argument("--kernels", default="cubic,wendland")
    ap.add_argument("--solvers", default="sesph,basic")
    ap.add_argument("--wall-viscosity", default=None, choices=("adami", "sample"))
    ap.add_argument("--lattice", default=None, choices=("hexagonal", "square"))
    ap.add_argument("--figure", default=str(HERE / "figures" / "poiseuille_couette.png"))
    ap.add_argument("--json", default=str(HERE / "out" / "viscous_flows.json"))
    args = ap.parse_args(argv)
    settings = {}
    if args.wall_viscosity:
        settings["wall_viscosity"] = args.wall_viscosity
    if args.lattice:
        settings["lattice"] = args.lattice
    print(f"series vs tabulated columns: max |Δ| = {check_tables():.1e}")
    results = []
    for flow in args.flows.split(","):
        for kernel in args.kernels.split(","):
            for solver in args.solvers.split(","):
                r = run(flow, kernel, solver, args.rows, **settings)
                results.append(r)
                errs = " ".join(f"{e:.4f}" for e in r["max_error"])
                nus = " ".join(f"{q:.3f}" for q in r["nu_ratio"])
                print(f"{flow:10s} {kernel:8s} {solver:5s} N={r['n_fluid']} dx={r['dx']:.3g} "
                      f"steps={r['steps']} max err/u_max at τ={list(TAUS)}: {errs}  "
                      f"ν_eff/ν per τ: {nus}  all τ: {r['nu_ratio_all']:.3f}  "
                      f"({r['wall_s']:.0f} s{'' if r['finite'] else ', NOT FINITE'})",
                      flush=True)
    if args.figure:
        figure(results, Path(args.figure))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        slim = [{k: v for k, v in r.items() if k != "profiles"} for r in results]
        Path(args.json).write_text(json.dumps(slim, indent=1))
    name = result_name(args)
    print(f"wrote {write_result(name, results_table(results))}")
    if name == "viscous_flows":  # the default matrix: validation.md's rows
        print(f"wrote {write_result('validation_row_viscous_flows', validation_rows(results), row=True)}")
    worst = max(max(r["max_error"]) for r in results)
    print(f"worst max error / u_max: {worst:.4f} (target 0.02); "
          f"ν_eff/ν (all τ) from {min(r['nu_ratio_all'] for r in results):.3f} to "
          f"{max(r['nu_ratio_all'] for r in results):.3f}")


if __name__ == "__main__":
    main()
