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
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # process-wide: scripts only, never the library
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxsph  # noqa: E402
from jaxsph.viz.plotting import draw_frame, pyplot  # noqa: E402

OUT = Path("experiments/out/viscosity_study")
DX = 0.04
VISCOSITIES = (0.0, 1e-3, 1e-1)
TIMES = (0.3, 0.6, 1.0, 1.5)
SWEEP = (0.0, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1)


def runs():
    trajs = {}
    for scenario in ("dambreak", "waterwheel"):
        for nu in VISCOSITIES:
            case = getattr(jaxsph, scenario)(dim=2, dx=DX, viscosity=nu)
            path = OUT / f"{scenario}_nu{nu:g}.h5"
            res = jaxsph.simulate(case, t_end=TIMES[-1], out=path, frame_every=case.config.chunk_length,
                                  progress=False)
            s = res.summary
            print(f"{scenario:10} ν={nu:<6g} {s['steps']} steps, {s['wall_time_s']:.1f} s, density "
                  f"error mean {s['density_error_mean']:.3%}"
                  + (f", peak ω {s['wheel_omega_peak_rad_s']:.3g} rad/s" if scenario == "waterwheel" else ""),
                  flush=True)
            trajs[scenario, nu] = jaxsph.read_trajectory(path)
    return trajs


def snapshot_figures(trajs):
    plt = pyplot()
    for scenario in ("dambreak", "waterwheel"):
        fig, axes = plt.subplots(len(VISCOSITIES), len(TIMES),
                                 figsize=(3.6 * len(TIMES), 1.9 * len(VISCOSITIES)), squeeze=False)
        for r, nu in enumerate(VISCOSITIES):
            traj = trajs[scenario, nu]
            for c, t in enumerate(TIMES):
                i = int(np.argmin(np.abs(traj.times - t)))
                ax = axes[r, c]
                draw_frame(ax, traj, i, vmax=8.0)
                ax.set_title(f"ν = {nu:g} m²/s, t = {traj.times[i]:.2f} s", fontsize=8)
                ax.set_xlabel("")
                ax.set_ylabel("")
                ax.tick_params(labelsize=6)
        fig.tight_layout()
        fig.savefig(OUT / f"snapshots_{scenario}.png", dpi=100)
        plt.close(fig)


def omega_figure(trajs):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for nu in VISCOSITIES:
        _, t, w = trajs["waterwheel", nu].observable("wheel/angular_velocity")
        ax.plot(t, w, label=f"ν = {nu:g} m²/s")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("ω [rad/s]")
    ax.set_title(f"waterwheel, dx = {DX} m: wheel angular velocity per viscosity")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(OUT / "omega.png", dpi=110)
    plt.close(fig)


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
