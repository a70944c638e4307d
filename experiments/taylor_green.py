"""The 2D Taylor–Green vortex at Re = 100 (unit periodic box, U = 1 m/s, ν = 0.01 m²/s):
kinetic energy E(t) against E(0)·exp(−16π²νt/L²), the fitted decay rate and its error vs
16π²/Re, for both kernels and both solvers, with and without particle shifting.

    .venv/bin/python experiments/taylor_green.py [N] [t_end]     (default N = 30, 0.6 s)

Writes experiments/figures/taylor_green.png and prints one row per run (particles, steps,
wall time, rate/theory over t ≥ FIT_START). Builder defaults (scenes.vortex.taylor_green:
pressure_clamp='none', jitter 0.1·dx, shifting DEFAULT_SHIFTING) apart from the setting
compared; "off" is shifting=0 with everything else the same.
"""
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jaxsph  # noqa: E402
from jaxsph.scenes.vortex import DEFAULT_SHIFTING, energy_decay_rate, taylor_green  # noqa: E402

#: The fit leaves out the start-up (the jittered start settles within ~0.2 s).
FIT_START = 0.2


def run(n, t_end, kernel, solver, shifting):
    case = taylor_green(dx=1.0 / n, kernel=kernel, solver=solver, shifting=shifting)
    steps = int(round(t_end / case.config.dt))
    t0 = time.perf_counter()
    _, obs = jaxsph.rollout(case, n_steps=steps)
    ke = np.asarray(obs.kinetic_energy)
    wall = time.perf_counter() - t0
    t = np.asarray(obs.time)
    ke0 = 0.5 * float(case.params.rest_density) * case.config.particle_volume * float(
        np.sum(np.asarray(case.state.fluid.v) ** 2))
    keep = t >= FIT_START
    rate = -np.polyfit(t[keep], np.log(ke[keep]), 1)[0]
    theory = energy_decay_rate(float(case.params.viscosity))
    return dict(t=t, e=ke / ke0, ratio=rate / theory, steps=steps, wall=wall,
                n=case.state.fluid.x.shape[0], dt=case.config.dt, theory=theory)


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    t_end = float(sys.argv[2]) if len(sys.argv) > 2 else 0.6
    fig, axes = plt.subplots(1, 4, figsize=(16, 4), sharey=True)
    print(f"N = {n}×{n}, t_end = {t_end} s, float64; rate fitted over t ≥ {FIT_START} s")
    print("kernel    solver  shifting  particles steps  dt        wall_s  rate/theory")
    for ax, (kernel, solver) in zip(axes, [(k, s) for k in ("cubic", "wendland")
                                             for s in ("sesph", "basic")]):
        for shifting in (0.0, DEFAULT_SHIFTING):
            r = run(n, t_end, kernel, solver, shifting)
            print(f"{kernel:9s} {solver:6s}  {shifting:8.3g}  {r['n']:9d} {r['steps']:5d}  "
                  f"{r['dt']:.3e}  {r['wall']:6.1f}  {r['ratio']:.4f}", flush=True)
            ax.semilogy(r["t"], r["e"], label=f"shifting {shifting:g}: rate {r['ratio']:.3f}×")
        ax.semilogy(r["t"], np.exp(-r["theory"] * r["t"]), "k--", label="exp(−16π²t/Re)")
        ax.set_title(f"{kernel}, {solver}")
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("E / E(0)")
    fig.suptitle(f"Taylor–Green vortex, Re = 100, {n}×{n} particles")
    fig.tight_layout()
    fig.savefig("experiments/figures/taylor_green.png", dpi=120)


if __name__ == "__main__":
    main()
