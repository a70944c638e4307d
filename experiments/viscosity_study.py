"""How viscosity changes the flow: dam break with and without the wheel at the course
project's values ν = 0, 0.002, 0.02 m²/s, with seeds to tell a viscosity effect from chaos.

    python experiments/viscosity_study.py --seeds 6  # the docs' table, ~8 min on 2 cores
    python experiments/viscosity_study.py            # 4 seeds, ~6 min (quiet machine)
    python experiments/viscosity_study.py --seeds 2 --t-end 0.8   # a quick look

At dx = 0.04 m (1 250 fluid particles, float64) both scenarios run to 1.5 s for each ν and
each seed: seed 0 is the builder's lattice, seed s > 0 moves every fluid particle by a
uniform random offset of at most ``JITTER``·dx per axis (1e-6 dx: far below anything
physical, about float32 round-off of a position). A free-surface impact is chaotic, so
such a change grows to a visible spread; a difference between viscosities means
something only where it is larger than that spread. Figures and numbers in
experiments/out/viscosity_study/:

* ``snapshots_dambreak.png``, ``snapshots_waterwheel.png`` — rows ν, columns equal times
  (seed 0);
* ``omega.png`` — wheel ω(t) per viscosity, the seeds' mean and their min–max band;
* ``stability.png`` — the ν = 0 question: particle-velocity noise (the RMS of each
  particle's velocity minus the local linear fit of its neighbours' velocities) and the
  peak density error against time, per ν;
* ``domega_dnu.png`` — the mean ω over the first 40 steps after the surge reaches the
  wheel, along a denser ν sweep (one vmapped call), with dω/dν from forward-mode AD at
  every sweep point next to the finite slope between neighbouring points;
* ``summary.json`` — per (scenario, ν): mean ± std over seeds of the surge arrival, the
  front at fixed times, peak and late-mean ω, peak density error, the noise at the end.

The tables the docs include: docs/results/viscosity_study.md (the seeds' mean ± std per ν)
and docs/results/viscosity_study_sweep.md (the dω/dν sweep; not with ``--no-sweep``).

``runs`` and ``study_figure`` (snapshots and ω(t) in one picture) are also what
``experiments/gallery.py`` draws its viscosity figure with.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

import jaxsph
from jaxsph.viz.plotting import draw_frame, pyplot
from common import write_result

OUT = Path("experiments/out/viscosity_study")
DX = 0.04
VISCOSITIES = (0.0, 0.002, 0.02)
TIMES = (0.3, 0.6, 1.0, 1.5)
SWEEP = (0.0, 1e-4, 3e-4, 1e-3, 2e-3, 3e-3, 1e-2, 2e-2, 3e-2, 1e-1)
JITTER = 1e-6
#: the wheel's late-mean window, s, and the dam break's front times, s
LATE = (0.8, 1.5)
FRONT_TIMES = (0.2, 0.3, 0.4)


def jittered(case, seed: int):
    """``case`` with its fluid moved by ≤ JITTER·dx per axis (seed 0: unchanged)."""
    if seed == 0:
        return case
    x = np.asarray(case.state.fluid.x)
    rng = np.random.default_rng(seed)
    x = x + rng.uniform(-JITTER, JITTER, x.shape) * case.config.dx
    fluid = dataclasses.replace(case.state.fluid, x=jnp.asarray(x, case.state.fluid.x.dtype))
    return dataclasses.replace(case, state=dataclasses.replace(case.state, fluid=fluid))


def runs(viscosities=VISCOSITIES, scenarios=("dambreak", "waterwheel"), dx=DX, t_end=TIMES[-1],
         out=OUT, seeds=(0,), frame_every=None):
    """2D runs of each scenario at each viscosity ν (m²/s) and seed, written to
    ``out/{scenario}_nu{ν}[_seed{s}].h5`` (a frame per chunk unless ``frame_every``);
    returns {(scenario, ν): Trajectory} for seed 0 only when ``seeds == (0,)``, else
    {(scenario, ν, seed): Trajectory}."""
    trajs = {}
    Path(out).mkdir(parents=True, exist_ok=True)
    for scenario in scenarios:
        for nu in viscosities:
            base = getattr(jaxsph, scenario)(dim=2, dx=dx, viscosity=nu)
            for seed in seeds:
                case = jittered(base, seed)
                tag = "" if seed == 0 else f"_seed{seed}"
                path = Path(out) / f"{scenario}_nu{nu:g}{tag}.h5"
                res = jaxsph.simulate(case, t_end=t_end, out=path,
                                      frame_every=frame_every or case.config.chunk_length,
                                      progress=False, overwrite=True)
                s = res.summary
                print(f"{scenario:10} ν={nu:<6g} seed {seed}: {s['steps']} steps, "
                      f"{s['wall_time_s']:.1f} s, density error mean {s['density_error_mean']:.3%}"
                      + (f", peak ω {s['wheel_omega_peak_rad_s']:.3g} rad/s"
                         if scenario == "waterwheel" else ""), flush=True)
                key = (scenario, nu) if tuple(seeds) == (0,) else (scenario, nu, seed)
                trajs[key] = jaxsph.read_trajectory(path)
    return trajs


def velocity_noise(x, v, h):
    """RMS over particles of |v_i − v̂_i|, m/s, where v̂_i is the value at x_i of the
    linear least-squares fit of the velocities of the particles within ``h`` of i (itself
    included): the particle-scale disorder that viscosity damps and that grows in an
    inviscid SPH flow. A linear fit rather than a plain mean, so that a smooth shear or a
    one-sided neighbourhood at the free surface does not count as noise."""
    tree = cKDTree(x)
    dim = x.shape[1]
    res = []
    for i, row in enumerate(tree.query_ball_point(x, h)):
        if len(row) < dim + 2:
            continue  # too few neighbours for a fit (a stray splash particle)
        a = np.hstack([np.ones((len(row), 1)), x[row] - x[i]])
        coef, *_ = np.linalg.lstsq(a, v[row], rcond=None)
        res.append(v[i] - coef[0])
    return float(np.sqrt(np.mean(np.sum(np.square(res), -1))))


def measures(traj, scenario):
    """The study's numbers of one run (see the module docstring)."""
    t = traj.times
    dx = traj.config["dx"]
    h = 2 * dx
    last = traj.frame(-1)
    out = {"velocity_noise_end": velocity_noise(last["position"], last["velocity"], h),
           "density_error_peak": float(np.max(traj.observable("density_error_max")[2]))}
    if scenario == "waterwheel":
        _, tw, w = traj.observable("wheel/angular_velocity")
        moving = np.flatnonzero(w != 0)
        late = (tw >= LATE[0]) & (tw <= LATE[1])
        out.update(first_turn=float(tw[moving[0]]) if moving.size else float("nan"),
                   omega_peak=float(np.max(w)), omega_late_mean=float(np.mean(w[late])))
    else:
        for tf in FRONT_TIMES:
            i = int(np.argmin(np.abs(t - tf)))
            out[f"front_{tf:g}s"] = float(np.max(traj.frame(i)["position"][:, 0]) + 0.5 * dx)
    return out


def noise_series(traj, every=1):
    """(times, velocity noise) over the frames of ``traj``."""
    frames = range(0, traj.n_frames, every)
    h = 2 * traj.config["dx"]
    noise = [velocity_noise(f["position"], f["velocity"], h)
             for f in (traj.frame(i) for i in frames)]
    return np.array([traj.times[i] for i in frames]), np.array(noise)


def _snapshot_grid(axes, trajs, scenario, viscosities, times):
    """Row r, column c of ``axes``: the frame of run (scenario, ν_r) nearest t_c, speed-coloured."""
    for r, nu in enumerate(viscosities):
        traj = trajs[scenario, nu]
        for c, t in enumerate(times):
            i = int(np.argmin(np.abs(traj.times - t)))
            ax = axes[r][c]
            draw_frame(ax, traj, i, vmax=8.0)
            ax.set_title(f"ν = {nu:g} m²/s, t = {traj.times[i]:.2f} s", fontsize=8)
            ax.set_xlabel("")
            ax.set_ylabel("")
            ax.tick_params(labelsize=6)


def _omega_axes(ax, trajs, viscosities):
    for nu in viscosities:
        _, t, w = trajs["waterwheel", nu].observable("wheel/angular_velocity")
        ax.plot(t, w, label=f"ν = {nu:g} m²/s")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("ω [rad/s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def snapshot_figures(trajs, viscosities=VISCOSITIES, out=OUT):
    """Seed-0 snapshots of both scenarios, ``trajs[(scenario, ν)]``."""
    plt = pyplot()
    for scenario in ("dambreak", "waterwheel"):
        fig, axes = plt.subplots(len(viscosities), len(TIMES),
                                 figsize=(3.6 * len(TIMES), 1.9 * len(viscosities)), squeeze=False)
        _snapshot_grid(axes, trajs, scenario, viscosities, TIMES)
        fig.tight_layout()
        fig.savefig(Path(out) / f"snapshots_{scenario}.png", dpi=100)
        plt.close(fig)


def omega_figure(seeded, viscosities, seeds, out=OUT):
    """ω(t) per ν: the mean over seeds and the seeds' min–max band."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.8))
    for nu in viscosities:
        series = [seeded["waterwheel", nu, s].observable("wheel/angular_velocity") for s in seeds]
        n = min(len(w) for _, _, w in series)
        t = series[0][1][:n]
        w = np.stack([w[:n] for _, _, w in series])
        line, = ax.plot(t, w.mean(0), lw=1.2, label=f"ν = {nu:g} m²/s")
        ax.fill_between(t, w.min(0), w.max(0), color=line.get_color(), alpha=0.25, lw=0)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("ω [rad/s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"waterwheel, dx = {DX} m: ω(t), mean of {len(seeds)} seeds and their band",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(Path(out) / "omega.png", dpi=110)
    plt.close(fig)


def stability_figure(seeded, viscosities, out=OUT):
    """Velocity noise and peak density error against t per ν (seed 0, both scenarios)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for scenario, style in (("dambreak", "-"), ("waterwheel", "--")):
        for k, nu in enumerate(viscosities):
            traj = seeded[scenario, nu, 0]
            t, noise = noise_series(traj)
            axes[0].plot(t, noise, style, color=f"C{k}", label=f"{scenario}, ν = {nu:g}")
            _, td, err = traj.observable("density_error_max")
            axes[1].plot(td, 100 * err, style, color=f"C{k}", lw=0.8)
    axes[0].set_ylabel("velocity noise RMS|v − v̂| [m/s]")
    axes[1].set_ylabel("peak density error [%]")
    for ax in axes:
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(Path(out) / "stability.png", dpi=110)
    plt.close(fig)


def seed_table(seeded, viscosities, seeds):
    """{scenario: {ν: {measure: (mean, std, min, max)}}} over the seeds."""
    table = {}
    for scenario in ("dambreak", "waterwheel"):
        for nu in viscosities:
            rows = [measures(seeded[scenario, nu, s], scenario) for s in seeds]
            table.setdefault(scenario, {})[f"{nu:g}"] = {
                k: [float(np.mean(a)), float(np.std(a)), float(np.min(a)), float(np.max(a))]
                for k in rows[0] for a in [np.array([r[k] for r in rows])]}
    return table


def print_table(table):
    for scenario, by_nu in table.items():
        print(f"\n{scenario}: mean ± std over seeds (min … max)")
        for nu, row in by_nu.items():
            cells = [f"{k} {m:.4g} ± {sd:.2g} ({lo:.4g} … {hi:.4g})"
                     for k, (m, sd, lo, hi) in row.items()]
            print(f"  ν = {nu:<6}" + "; ".join(cells))


def pm(mean: float, sd: float, scale: float = 1.0, unit: str = "") -> str:
    """"mean ± sd" with the mean to the standard deviation's first digit (at most 4
    significant digits), ``scale``·values, ``unit`` after; the mean alone where sd is 0
    (or round-off: below 1e-12 of the mean)."""
    mean, sd = mean * scale, sd * scale
    text = f"{mean:#.4g}".rstrip(".")
    if sd > 1e-12 * abs(mean) and np.isfinite(sd):
        decimals = -int(np.floor(np.log10(sd)))
        digits = decimals + (int(np.floor(np.log10(abs(mean)))) + 1 if mean else 1)
        if 0 < decimals and digits <= 4:
            text = f"{mean:.{decimals}f}"
        text += " ± " + f"{sd:.1g}".replace("e-0", "e-")
    return text + unit


#: The docs table's rows: (scenario, measure, label, scale, unit).
DOC_ROWS = (("dambreak", f"front_{FRONT_TIMES[-1]:g}s",
             f"dam break: front at t = {FRONT_TIMES[-1]:g} s (m)", 1.0, ""),
            ("dambreak", "velocity_noise_end", "dam break: velocity noise at {t_end:g} s (m/s)",
             1.0, ""),
            ("dambreak", "density_error_peak", "dam break: peak density error", 100.0, " %"),
            ("waterwheel", "first_turn", "wheel: first turns at (s)", 1.0, ""),
            ("waterwheel", "omega_peak", "wheel: peak ω (rad/s)", 1.0, ""),
            ("waterwheel", "omega_late_mean",
             f"wheel: mean ω over {LATE[0]:g}–{LATE[1]:g} s (rad/s)", 1.0, ""),
            ("waterwheel", "velocity_noise_end", "wheel: velocity noise at {t_end:g} s (m/s)",
             1.0, ""))


def docs_table(table, seeded, viscosities, seeds, t_end) -> str:
    """The seeds' table as the docs show it: a row per measure, a column per ν."""
    n = seeded["dambreak", viscosities[0], 0].frame(0)["position"].shape[0]
    lines = [f"2D, dx = {DX} m ({n} fluid particles), float64, to {t_end:g} s; mean ± "
             f"standard deviation over {len(seeds)} seeds (seed 0 the builder's lattice, the "
             f"others with every particle moved by ≤ {JITTER:g} dx):".replace("e-0", "e-"), "",
             "| | " + " | ".join(f"ν = {nu:g}" for nu in viscosities) + " m²/s |",
             "| --- |" + " ---: |" * len(viscosities)]
    for scenario, key, label, scale, unit in DOC_ROWS:
        cells = [pm(*table[scenario][f"{nu:g}"][key][:2], scale, unit) for nu in viscosities]
        lines.append(f"| {label.format(t_end=t_end)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def sweep_table(sweep) -> str:
    """The dω/dν sweep: per ν the loss, AD's slope and the secant to the next point."""
    lines = [f"2D waterwheel, dx = {DX} m, float64: mean ω over the {sweep['window']} steps "
             f"after the surge reaches the wheel (step {sweep['hit_step']}), along ν in one "
             "vmapped forward-mode call:", "",
             "| ν (m²/s) | mean ω (rad/s) | AD dω̄/dν | secant to the next ν |",
             "| ---: | ---: | ---: | ---: |"]
    for r in sweep["rows"]:
        sec = f"{r['secant_to_next']:+.3g}" if "secant_to_next" in r else ""
        lines.append(f"| {r['viscosity']:g} | {r['mean_omega']:.4f} | {r['ad_slope']:+.3g} "
                     f"| {sec} |")
    return "\n".join(lines)


def study_figure(trajs, viscosities, times, out, dpi=80):
    """One picture of the waterwheel runs ``trajs[("waterwheel", ν)]``: rows ν, columns the
    frames nearest ``times`` (s), and below them ω(t) of every ν. Returns the path."""
    plt = pyplot()
    rows, cols = len(viscosities), len(times)
    fig = plt.figure(figsize=(3.2 * cols, 1.7 * rows + 2.6))
    grid = fig.add_gridspec(rows + 1, cols, height_ratios=[1.0] * rows + [1.5])
    axes = [[fig.add_subplot(grid[r, c]) for c in range(cols)] for r in range(rows)]
    _snapshot_grid(axes, trajs, "waterwheel", viscosities, times)
    ax = fig.add_subplot(grid[rows, :])
    _omega_axes(ax, trajs, viscosities)
    dx = trajs["waterwheel", viscosities[0]].config["dx"]
    ax.set_title(f"waterwheel, dx = {dx:g} m: wheel angular velocity per viscosity", fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def derivative_sweep():
    case = jaxsph.waterwheel(dim=2, dx=DX, viscosity=0.0)
    # the eager run also sizes the list the jitted sweep below uses
    _, obs, case.neighbours = jaxsph.rollout(case, n_steps=600, checkpoint=False,
                                             return_neighbours=True)
    hit = int(np.argmax(np.asarray(obs.wheel_angular_velocity) != 0))
    n, window = hit + 40, 40

    def mean_omega(nu):
        _, o = jaxsph.rollout(case, dataclasses.replace(case.params, viscosity=nu), n,
                              checkpoint=False)
        return jnp.mean(o.wheel_angular_velocity[-window:])

    nus = jnp.asarray(SWEEP)
    value_and_slope = jax.jit(jax.vmap(lambda nu: jax.jvp(mean_omega, (nu,), (jnp.ones_like(nu),))))
    values, slopes = (np.asarray(a) for a in value_and_slope(nus))
    secant = np.diff(values) / np.diff(np.asarray(SWEEP))
    rows = [{"viscosity": float(v), "mean_omega": float(w), "ad_slope": float(s)}
            for v, w, s in zip(SWEEP, values, slopes)]
    for i, sec in enumerate(secant):
        rows[i]["secant_to_next"] = float(sec)
    for r in rows:
        print(f"ν={r['viscosity']:<7g} mean ω {r['mean_omega']:+.4f} rad/s  AD dω/dν {r['ad_slope']:+.4e}"
              + (f"  secant to next {r['secant_to_next']:+.4e}" if "secant_to_next" in r else ""))

    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    x = np.asarray(SWEEP)
    a1.plot(x, values, "o-")
    for xi, yi, si in zip(x, values, slopes):  # AD tangent lines
        dxl = 0.25 * (x[-1] - x[0]) / len(x)
        a1.plot([xi - dxl, xi + dxl], [yi - si * dxl, yi + si * dxl], "r-", lw=1)
    a1.set_xscale("symlog", linthresh=1e-4)
    a1.set_xlabel("ν [m²/s]")
    a1.set_ylabel(f"mean ω, steps {hit}–{n} [rad/s]")
    a1.set_title("sweep (one vmapped call) with AD tangents (red)")
    mid = np.sqrt(np.maximum(x[:-1], 1e-5) * x[1:])
    a2.plot(x, slopes, "ro", label="AD dω/dν at the sweep points")
    a2.plot(mid, secant, "ks", label="finite slope between neighbours")
    a2.set_xscale("symlog", linthresh=1e-4)
    a2.set_yscale("symlog", linthresh=1.0)
    a2.set_xlabel("ν [m²/s]")
    a2.legend(fontsize=8)
    a2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(OUT / "domega_dnu.png", dpi=110)
    plt.close(fig)
    return {"hit_step": hit, "steps": n, "window": window, "rows": rows}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=4, help="runs per (scenario, ν)")
    parser.add_argument("--t-end", type=float, default=TIMES[-1], help="s")
    parser.add_argument("--no-sweep", action="store_true", help="skip the dω/dν sweep")
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)  # process-wide: scripts only, never the library
    OUT.mkdir(parents=True, exist_ok=True)
    seeds = tuple(range(args.seeds))
    seeded = runs(seeds=seeds, t_end=args.t_end)
    first = {(sc, nu): seeded[sc, nu, 0] for sc, nu, s in seeded if s == 0}
    snapshot_figures(first)
    omega_figure(seeded, VISCOSITIES, seeds)
    stability_figure(seeded, VISCOSITIES)
    table = seed_table(seeded, VISCOSITIES, seeds)
    print_table(table)
    summary = {"dx": DX, "viscosities": VISCOSITIES, "seeds": len(seeds), "jitter_dx": JITTER,
               "t_end": args.t_end, "late_window_s": LATE, "table": table}
    print(f"wrote {write_result('viscosity_study', docs_table(table, seeded, VISCOSITIES, seeds, args.t_end))}")
    if not args.no_sweep:
        summary["sweep"] = derivative_sweep()
        print(f"wrote {write_result('viscosity_study_sweep', sweep_table(summary['sweep']))}")
    (OUT / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    print(f"wrote {OUT}/")


if __name__ == "__main__":
    main()
