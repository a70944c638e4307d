"""Wheel design by gradient, checked against a sweep: mean power against a load over the impact.

The design variable (``--variable``: pitch, paddle_length or axle_height) is swept over a
coarse grid, and at every grid point the exact derivative of the same objective is taken by
``jax.grad`` through ``jaxsph.wheel_design``; then a few gradient-ascent steps start from
``--start``. Reported: the sweep, the gradient's sign against the sweep's slope (central
differences of neighbouring grid points), the sweep's best point and where the ascent ends.

The objective: the surge arrives at a wheel at rest (the run restarts from the baseline
case's state ``--lead`` steps before the first contact, the wheel reset to rest at phase φ);
P = τ_load · mean ω over the next ``--window`` steps, averaged over ``--phases`` wheel phases
spread over one paddle spacing (the design should not depend on which paddle the front
meets first, and the average smooths the splash's particle-level jumps). The window stays
inside the trustworthy horizon (``jaxsph.sensitivity``; ~20–40 steps after contact): past
it, the exact derivative measures the chaos of the splash, not the design.

    python experiments/design_sweep.py                      # 2D, dx 0.1 (the notebook's size)
    python experiments/design_sweep.py --dx 0.05 --window 56  # twice the resolution, same 0.13 s
    python experiments/design_sweep.py --variable pitch --phases 3 --window 35
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxsph  # noqa: E402

GRIDS = {"pitch": np.radians(np.arange(-40.0, 40.1, 10.0)),
         "paddle_length": np.linspace(0.24, 0.44, 11),
         "axle_height": np.linspace(0.55, 0.75, 9)}


def impact_setup(dx: float, load: float, lead: int, clamp: str = "hard"):
    """(baseline case, its state ``lead`` steps before the surge first touches the wheel,
    the neighbour list there, the step of first contact)."""
    case = jaxsph.waterwheel(dim=2, dx=dx, viscosity=1e-3, dtype=jnp.float64,
                             wheel=jaxsph.PaddleWheel(paddle_thickness=2 * dx, load=load),
                             pressure_clamp=clamp)
    probe = dataclasses.replace(case, params=dataclasses.replace(case.params,
                                                                 wheel_load=jnp.asarray(0.0)))
    _, obs = jaxsph.rollout(probe, n_steps=int(1.2 / case.config.dt), checkpoint=False)
    contact = int(np.argmax(np.abs(np.asarray(obs.wheel_torque)) > 0))
    state, _, nbrs = jaxsph.rollout(case, n_steps=contact - lead, checkpoint=False,
                                    return_neighbours=True)
    return case, state, nbrs, contact


def power_objective(case, state, nbrs, window: int, phases: int, paddles: int):
    """loss(**design) → P: τ_load · mean ω over ``window`` steps from ``state`` with the wheel
    at rest, averaged over ``phases`` phases in [0, 2π/paddles)."""
    angles = [2 * math.pi / paddles * k / phases for k in range(phases)]

    def loss(**design):
        total = 0.0
        for a in angles:
            wheel = jaxsph.WheelState(angle=jnp.asarray(a), angular_velocity=jnp.asarray(0.0))
            start = dataclasses.replace(case, state=dataclasses.replace(state, wheel=wheel),
                                        neighbours=nbrs)
            c = jaxsph.wheel_design(start, **design)
            _, obs = jaxsph.rollout(c, n_steps=window)
            total = total + jnp.mean(obs.wheel_angular_velocity) * c.params.wheel_load
        return total / len(angles)

    return loss


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variable", default="paddle_length", choices=sorted(GRIDS))
    ap.add_argument("--dx", type=float, default=0.1)
    ap.add_argument("--load", type=float, default=40.0, help="τ_load, N·m/m")
    ap.add_argument("--lead", type=int, default=6, help="steps before first contact to start")
    ap.add_argument("--window", type=int, default=28, help="steps of the objective")
    ap.add_argument("--phases", type=int, default=1)
    ap.add_argument("--clamp", default="hard", choices=["hard", "smooth"])
    ap.add_argument("--start", type=float, default=None, help="ascent start (default: grid[1])")
    ap.add_argument("--steps", type=int, default=6, help="gradient-ascent steps")
    ap.add_argument("--rate", type=float, default=None,
                    help="step = rate · sign-preserving normalised gradient (default: grid spacing)")
    ap.add_argument("--json", default=None, help="write the numbers here")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    case, state, nbrs, contact = impact_setup(args.dx, args.load, args.lead, args.clamp)
    paddles = case.geometry["wheel"]["paddles"]
    grid = GRIDS[args.variable]
    print(f"2D waterwheel dx={args.dx}: {case.n_fluid} fluid, "
          f"{case.state.wheel_body.n_samples} wheel samples, dt={case.config.dt:.4g} s, "
          f"first contact at step {contact}; objective: {args.window} steps from step "
          f"{contact - args.lead}, {args.phases} phases, load {args.load} N·m/m, "
          f"clamp {args.clamp} ({time.perf_counter() - t0:.1f} s setup)")

    vg = jax.value_and_grad(lambda x: loss(**{args.variable: x}))
    t1 = time.perf_counter()
    values, grads = [], []
    at_start = dataclasses.replace(case, state=state, neighbours=nbrs)
    # one list for the whole grid (grown eagerly: under jax.grad it cannot grow)
    nbrs = jaxsph.design_neighbours(at_start, [{args.variable: float(x)} for x in grid],
                                    args.window)
    loss = power_objective(case, state, nbrs, args.window, args.phases, paddles)
    for x in grid:
        jaxsph.check_wheel_design(at_start, **{args.variable: float(x)})  # traced: unchecked
        v, g = vg(jnp.asarray(float(x)))
        values.append(float(v))
        grads.append(float(g))
        print(f"  {args.variable}={x:8.4f}  P={float(v):8.3f} W/m  dP/d{args.variable}="
              f"{float(g):10.3f}", flush=True)
    sweep_s = time.perf_counter() - t1
    values, grads = np.asarray(values), np.asarray(grads)
    slope = np.gradient(values, grid)
    agree = np.sign(slope) == np.sign(grads)
    best = float(grid[int(np.argmax(values))])
    print(f"sweep: best {args.variable}={best:.4f} (P={values.max():.3f}); gradient sign agrees "
          f"with the sweep's slope at {int(agree.sum())}/{len(grid)} points ({sweep_s:.1f} s)")

    # Gradient ascent: fixed-length steps along the gradient's sign (the noisy magnitude is
    # not trusted), halved whenever the sign flips.
    x = float(grid[1] if args.start is None else args.start)
    rate = float(grid[1] - grid[0]) if args.rate is None else args.rate
    path, last = [], 0.0
    for _ in range(args.steps):
        v, g = vg(jnp.asarray(x))
        path.append((x, float(v), float(g)))
        s = float(np.sign(g))
        if s * last < 0:
            rate *= 0.5
        last = s
        x = float(np.clip(x + rate * s, grid[0], grid[-1]))
    print("ascent: " + " → ".join(f"{p[0]:.4f} (P {p[1]:.2f})" for p in path) + f" → {x:.4f}")
    print(f"ascent ends at {x:.4f}, sweep optimum {best:.4f}, grid spacing "
          f"{grid[1] - grid[0]:.4f}; total {time.perf_counter() - t0:.1f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "grid": grid.tolist(), "power": values.tolist(),
                       "gradient": grads.tolist(), "sweep_slope": slope.tolist(),
                       "best": best, "ascent": path, "end": x, "contact_step": contact,
                       "n_fluid": case.n_fluid}, f, indent=1)


if __name__ == "__main__":
    main()
