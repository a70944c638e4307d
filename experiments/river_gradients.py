"""Which derivative of the river wheel's mean power stays informative (issue 25 part 4).

    python experiments/river_gradients.py        # 2D, dx 0.04, float64, ~5 min

The wheel of ``notebooks/river_wheel.ipynb`` (dx 0.04, I = 0.2 kg·m²/m) turns free against
a load torque τ_L; P(τ_L) = τ_L · mean ω over the last 2 s of a 3 s run. The table gives
dP/dτ_L by ``jax.grad`` through the whole run at three loads, exact and with truncated
horizons K (``rollout(gradient_horizon=K)``), next to the slope of a sweep of P (central
differences of the sweep at 1 N·m/m spacing). A derivative is informative where its sign
(and roughly its size) follows the sweep's slope.

The same for one geometry parameter, the axle height (``jaxsph.wheel_design``) at
τ_L = 4 N·m/m: the case is built with the lowest axle (immersion 0.14 m), so a raised
design leaves a water-free room that fills during the start-up instead of starting inside
the water.

Writes ``docs/results/river_gradients.md``.
"""
from __future__ import annotations

import dataclasses

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxsph  # noqa: E402

from common import write_result  # noqa: E402

LOADS = (2.0, 4.0, 6.0)
HORIZONS = (10, 25, 50, 100, None)
HEIGHTS = (0.33, 0.37, 0.41)  # m: the axle heights where dP/dh is taken
GEOMETRY_HORIZONS = (10, 25, 50)


def main():
    case = jaxsph.river_wheel(dx=0.04, length=1.2, wheel_inertia=0.2, dtype=jnp.float64)
    n = int(round(3.0 / case.config.dt))
    w = int(round(2.0 / case.config.dt))
    _, _, nbrs = jaxsph.rollout(case, params={"wheel_load": 0.0}, n_steps=n, checkpoint=False,
                                return_neighbours=True)
    case = dataclasses.replace(case, neighbours=nbrs)

    def power(load, k=None):
        _, obs = jaxsph.rollout(case, params={"wheel_load": load}, n_steps=n,
                                gradient_horizon=k)
        return load * jnp.mean(obs.wheel_angular_velocity[-w:])

    sweep = np.arange(0.0, 9.01, 1.0)
    p = np.array([float(power(v)) for v in sweep])
    slope = np.gradient(p, sweep)
    rows = []
    for k in HORIZONS:
        grad = jax.value_and_grad(lambda v: power(v, k))
        g = [float(grad(v)[1]) for v in LOADS]
        rows.append((k, g))
        print(k, g, flush=True)
    at = [float(slope[np.argmin(np.abs(sweep - v))]) for v in LOADS]
    head = " | ".join(f"τ_L = {v:g}" for v in LOADS)
    lines = [f"| {'exact' if k is None else f'K = {k}'} | "
             + " | ".join(f"{x:+.3g}" for x in g) + " |" for k, g in rows]
    table = "\n".join([
        f"2D river wheel, dx 0.04 ({case.n_fluid} particles with the parked), float64, "
        f"I = 0.2 kg·m²/m, {n} steps of {case.config.dt:.4f} s, P over the last {w}: "
        "dP/dτ_L, W/m per N·m/m.", "",
        f"| derivative | {head} |", "| --- | " + " | ".join("---" for _ in LOADS) + " |",
        *lines, "| sweep slope | " + " | ".join(f"{x:+.3g}" for x in at) + " |", "",
        "Sweep P(τ_L), τ_L = 0…9 N·m/m: " + ", ".join(f"{x:.2f}" for x in p) + " W/m."])
    table += "\n\n" + axle_table(n, w)
    print(table)
    print("wrote", write_result("river_gradients", table))


def axle_table(n, w) -> str:
    """dP/d(axle height) at τ_L = 4 N·m/m against a sweep, as the table's second part."""
    case = jaxsph.river_wheel(dx=0.04, length=1.2, wheel_inertia=0.2, wheel_load=4.0,
                              immersion=0.14, dtype=jnp.float64)
    low = case.geometry["wheel"]["axle"][1]
    sweep = np.round(low + np.arange(7) * 0.02, 4)
    nbrs = jaxsph.design_neighbours(case, [{"axle_height": float(v)} for v in
                                           (sweep[0], sweep[-1])], n)
    case = dataclasses.replace(case, neighbours=nbrs)

    def power(height, k=None):
        c = jaxsph.wheel_design(case, axle_height=height, inertia="fixed")
        _, obs = jaxsph.rollout(c, n_steps=n, gradient_horizon=k)
        return c.params.wheel_load * jnp.mean(obs.wheel_angular_velocity[-w:])

    p = np.array([float(power(float(v))) for v in sweep])
    slope = np.gradient(p, sweep)
    rows = []
    for k in GEOMETRY_HORIZONS:
        grad = jax.value_and_grad(lambda v: power(v, k))
        rows.append((k, [float(grad(v)[1]) for v in HEIGHTS]))
        print("axle", k, rows[-1][1], flush=True)
    at = [float(slope[np.argmin(np.abs(sweep - v))]) for v in HEIGHTS]
    head = " | ".join(f"h_axle = {v:g} m" for v in HEIGHTS)
    lines = [f"| K = {k} | " + " | ".join(f"{x:+.4g}" for x in g) + " |" for k, g in rows]
    return "\n".join([
        f"The axle height at τ_L = 4 N·m/m (built at {low:g} m, immersion 0.14 m; "
        "dP/dh_axle, W/m per m):", "",
        f"| derivative | {head} |", "| --- | " + " | ".join("---" for _ in HEIGHTS) + " |",
        *lines, "| sweep slope | " + " | ".join(f"{x:+.4g}" for x in at) + " |", "",
        "Sweep P(h_axle), h_axle = " + ", ".join(f"{v:g}" for v in sweep) + " m: "
        + ", ".join(f"{x:.2f}" for x in p) + " W/m."])


if __name__ == "__main__":
    main()
