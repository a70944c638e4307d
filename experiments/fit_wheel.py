"""Recover viscosity and stiffness from what the waterwheel does, by gradient descent.

    python experiments/fit_wheel.py                 # ~6 min on 2 cores
    python experiments/fit_wheel.py --iterations 150 --start-viscosity 5 --start-stiffness 0.2

Make targets with ν*, k* on the coarse 2D waterwheel (dx = 0.05 m, 800 fluid particles,
float64): the wheel's ω(t) over the first ``--window`` steps after the surge reaches it,
plus the run's kinetic energy and mean density error per step (ω alone barely depends on
k over a window short enough for trustworthy gradients: k mostly sets how compressed the
water gets, which the density error shows). Then start ν and k a factor off (2.5× and
0.4×) and let ``jaxsph.fit`` (Adam on log-parameters, cosine-decayed rate) recover them.
ν* = 0.05 m²/s because at water-like ν the wheel's ω barely depends on ν over the short
window where gradients are trustworthy (see gradient_horizon.py): with ν* = 0.01 the fit
stalls at 2× the truth. Writes
experiments/out/fit_wheel.{json,png}.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # process-wide: scripts only, never the library
import numpy as np  # noqa: E402

import jaxsph  # noqa: E402

OUT = Path("experiments/out")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--viscosity", type=float, default=0.05, help="ν*, m²/s")
    ap.add_argument("--start-viscosity", type=float, default=2.5, help="start ν = this × ν*")
    ap.add_argument("--start-stiffness", type=float, default=0.4, help="start k = this × k*")
    ap.add_argument("--window", type=int, default=40, help="ω steps after the hit in the loss")
    ap.add_argument("--iterations", type=int, default=150)
    ap.add_argument("--learning-rate", type=float, default=0.2)
    args = ap.parse_args()

    case = jaxsph.waterwheel(dim=2, dx=0.05, viscosity=args.viscosity)
    true = case.params
    _, obs = jaxsph.rollout(case, true, n_steps=400, checkpoint=False)
    hit = int(np.argmax(np.asarray(obs.wheel_angular_velocity) != 0))
    n = hit + args.window
    _, obs = jaxsph.rollout(case, true, n_steps=n, checkpoint=False)
    targets = {"wheel_angular_velocity": np.asarray(obs.wheel_angular_velocity)[-args.window:],
               "kinetic_energy": np.asarray(obs.kinetic_energy),
               "density_error_mean": np.asarray(obs.density_error_mean)}
    init = dataclasses.replace(true, viscosity=true.viscosity * args.start_viscosity,
                               stiffness=true.stiffness * args.start_stiffness)
    print(f"{case.n_fluid} fluid particles, {n} steps (surge reaches the wheel at step {hit}); "
          f"truth ν = {float(true.viscosity):g} m²/s, k = {float(true.stiffness):.4g} Pa; "
          f"start ν = {float(init.viscosity):g}, k = {float(init.stiffness):.4g}")
    res = jaxsph.fit(case, targets, n, init=init, iterations=args.iterations,
                     learning_rate=args.learning_rate)
    errors = {name: float(getattr(res.params, name)) / float(getattr(true, name)) - 1
              for name in ("viscosity", "stiffness")}
    print(f"best iteration {res.best_iteration} of {len(res.loss)}, loss {res.loss[0]:.3e} → "
          f"{res.loss[res.best_iteration]:.3e}, {res.wall_time_s:.0f} s wall")
    for name, e in errors.items():
        print(f"  {name}: fitted {float(getattr(res.params, name)):.5g}, error {e:+.2%}")

    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "fit_wheel.json").write_text(json.dumps({
        "fluid": case.n_fluid, "steps": n, "hit_step": hit, "window": args.window,
        "truth": {"viscosity": float(true.viscosity), "stiffness": float(true.stiffness)},
        "start": {"viscosity": float(init.viscosity), "stiffness": float(init.stiffness)},
        "fitted": {n_: float(getattr(res.params, n_)) for n_ in ("viscosity", "stiffness")},
        "relative_error": errors, "iterations": len(res.loss), "best_iteration": res.best_iteration,
        "wall_time_s": res.wall_time_s, "loss": res.loss.tolist(),
        "values": {k: v.tolist() for k, v in res.values.items()}}, indent=2))

    from jaxsph.viz.plotting import pyplot
    plt = pyplot()
    _, fitted_obs = jaxsph.rollout(case, res.params, n_steps=n, checkpoint=False)
    _, start_obs = jaxsph.rollout(case, init, n_steps=n, checkpoint=False)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.5))
    axes[0].semilogy(res.loss)
    axes[0].set_xlabel("iteration")
    axes[0].set_ylabel("loss")
    for name in ("viscosity", "stiffness"):
        axes[1].plot(res.values[name] / float(getattr(true, name)), label=name)
    axes[1].axhline(1, color="0.5", lw=0.5)
    axes[1].set_xlabel("iteration")
    axes[1].set_ylabel("value / truth")
    axes[1].legend()
    t = np.asarray(obs.time)
    for o, label, style in ((obs, "target", "k-"), (start_obs, "start", "C1--"),
                            (fitted_obs, "fitted", "C0:")):
        axes[2].plot(t, np.asarray(o.wheel_angular_velocity), style, label=label)
    axes[2].set_xlabel("t [s]")
    axes[2].set_ylabel("ω [rad/s]")
    axes[2].set_xlim(t[hit - 5], t[-1])
    axes[2].legend()
    fig.tight_layout()
    fig.savefig(OUT / "fit_wheel.png", dpi=110)
    print(f"wrote {OUT / 'fit_wheel.png'}")


if __name__ == "__main__":
    main()
