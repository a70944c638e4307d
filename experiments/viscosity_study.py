"""How viscosity changes the flow: dam break with and without the wheel, ν = 0, small, large.

    python experiments/viscosity_study.py            # ~3 min on 2 cores

Reproduces the original project's comparison at dx = 0.04 m (1 250 fluid particles,
float64): for ν ∈ {0, 1e-3, 1e-1} m²/s both scenarios run to 1.5 s. Figures in
experiments/out/viscosity_study/:

* ``snapshots_dambreak.png``, ``snapshots_waterwheel.png`` — rows ν, columns equal times;
* ``omega.png`` — wheel ω(t) per viscosity;
* ``domega_dnu.png`` — the mean ω over the first 40 steps after the surge reaches the
  wheel, along a denser ν sweep (one vmapped call), with dω/dν from forward-mode AD at
  every sweep point next to the finite slope between neighbouring points.

``runs`` and ``study_figure`` (snapshots and ω(t) in one picture) are also what
``experiments/gallery.py`` draws its viscosity figure with, at the course project's values
ν = 0, 0.002, 0.02 m²/s.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxsph
from jaxsph.viz.plotting import draw_frame, pyplot

OUT = Path("experiments/out/viscosity_study")
DX = 0.04
VISCOSITIES = (0.0, 1e-3, 1e-1)
TIMES = (0.3, 0.6, 1.0, 1.5)
SWEEP = (0.0, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1)


def runs(viscosities=VISCOSITIES, scenarios=("dambreak", "waterwheel"), dx=DX, t_end=TIMES[-1],
         out=OUT):
    """2D runs of each scenario at each viscosity ν (m²/s), a frame per chunk, written to
    ``out/{scenario}_nu{ν}.h5``; returns {(scenario, ν): Trajectory}."""
    trajs = {}
    Path(out).mkdir(parents=True, exist_ok=True)
    for scenario in scenarios:
        for nu in viscosities:
            case = getattr(jaxsph, scenario)(dim=2, dx=dx, viscosity=nu)
            path = Path(out) / f"{scenario}_nu{nu:g}.h5"
            res = jaxsph.simulate(case, t_end=t_end, out=path, frame_every=case.config.chunk_length,
                                  progress=False, overwrite=True)
            s = res.summary
            print(f"{scenario:10} ν={nu:<6g} {s['steps']} steps, {s['wall_time_s']:.1f} s, density "
                  f"error mean {s['density_error_mean']:.3%}"
                  + (f", peak ω {s['wheel_omega_peak_rad_s']:.3g} rad/s" if scenario == "waterwheel" else ""),
                  flush=True)
            trajs[scenario, nu] = jaxsph.read_trajectory(path)
    return trajs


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


def snapshot_figures(trajs):
    plt = pyplot()
    for scenario in ("dambreak", "waterwheel"):
        fig, axes = plt.subplots(len(VISCOSITIES), len(TIMES),
                                 figsize=(3.6 * len(TIMES), 1.9 * len(VISCOSITIES)), squeeze=False)
        _snapshot_grid(axes, trajs, scenario, VISCOSITIES, TIMES)
        fig.tight_layout()
        fig.savefig(OUT / f"snapshots_{scenario}.png", dpi=100)
        plt.close(fig)


def omega_figure(trajs):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    _omega_axes(ax, trajs, VISCOSITIES)
    ax.set_title(f"waterwheel, dx = {DX} m: wheel angular velocity per viscosity")
    fig.tight_layout()
    fig.savefig(OUT / "omega.png", dpi=110)
    plt.close(fig)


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
    jax.config.update("jax_enable_x64", True)  # process-wide: scripts only, never the library
    OUT.mkdir(parents=True, exist_ok=True)
    trajs = runs()
    snapshot_figures(trajs)
    omega_figure(trajs)
    sweep = derivative_sweep()
    summary = {"dx": DX, "viscosities": VISCOSITIES, "sweep": sweep}
    for nu in VISCOSITIES:
        s = trajs["waterwheel", nu].summary
        summary[f"waterwheel_nu{nu:g}"] = {k: s[k] for k in s if k.startswith("wheel_")}
    (OUT / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    print(f"wrote {OUT}/")


if __name__ == "__main__":
    main()
