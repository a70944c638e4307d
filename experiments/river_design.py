"""Design derivatives of the river wheel's mean power for the paddles' pitch and length
(issue 25 part 4; the load and the axle height: ``river_gradients.py``).

    python experiments/river_design.py        # 2D, dx 0.04, float64, ~6 min

The wheel of ``notebooks/river_wheel.ipynb`` (dx 0.04, I = 0.2 kg·m²/m held fixed) turns
free against τ_L = 4 N·m/m; P = τ_L · mean ω over the last 2 s of 3 s. Each design
(``jaxsph.wheel_design``: pitch β, the paddles' tilt about their roots; or their length)
starts from the river carved for it: the water within dx of the designed wheel's samples
is parked, so no design starts inside the water. The carving is a discrete choice made at
the design point; the derivative there holds it (a change smaller than the dx clearance
moves no particle into the wheel). dP/d(design) by ``jax.grad`` with truncated horizons
K is set against the slope of a sweep (central differences).

Writes ``docs/results/river_design.md``.
"""
from __future__ import annotations

import dataclasses

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

import jaxsph  # noqa: E402
from jaxsph.core.open_boundary import FLUID  # noqa: E402

from common import write_result  # noqa: E402
from streams import parked  # noqa: E402

LOAD = 4.0  # N·m/m
HORIZONS = (10, 25)
VARIABLES = {  # name: (sweep, the points where the derivative is taken, unit)
    "pitch": (np.round(np.linspace(-0.4, 0.4, 5), 3), (-0.2, 0.0, 0.2), "rad"),
    "paddle_length": (np.round(np.linspace(0.16, 0.24, 5), 3), (0.18, 0.2, 0.22), "m"),
}


def carved(case, *designs):
    """``case``'s start with the water within dx of each design's wheel parked. (Each
    design is made on the river with its wheel's whole circle emptied, since
    ``wheel_design`` refuses a wheel that starts inside the water; then only the water
    within dx of its samples is cut.)"""
    x, kind = np.asarray(case.state.fluid.x), np.asarray(case.state.fluid.kind)
    g = case.geometry["wheel"]
    circle = np.linalg.norm(x[:, :2] - np.asarray(g["axle"][:2]), axis=1) < 1.5 * g["tip_radius"]
    empty = parked(case, (kind == FLUID) & circle)
    cut = np.zeros(len(x), bool)
    for design in designs:
        body = jaxsph.wheel_design(empty, inertia="fixed", **design).state.wheel_body
        samples = np.asarray(body.samples) + np.asarray(body.axle)  # θ = 0 at the start
        gap, _ = cKDTree(samples).query(x, k=1)
        cut |= (kind == FLUID) & (gap < case.config.dx)
    return parked(case, cut)


def main():
    base = jaxsph.river_wheel(dx=0.04, length=1.2, wheel_inertia=0.2, wheel_load=LOAD,
                              dtype=jnp.float64)
    n = int(round(3.0 / base.config.dt))
    w = int(round(2.0 / base.config.dt))
    parts = []
    for name, (sweep, points, unit) in VARIABLES.items():
        designs = [{name: float(v)} for v in (sweep[0], sweep[-1])]
        case = dataclasses.replace(base, neighbours=jaxsph.design_neighbours(
            carved(base, *designs), designs, n))

        def power(value, start, k=None):
            d = jaxsph.wheel_design(start, inertia="fixed", **{name: value})
            _, obs = jaxsph.rollout(d, n_steps=n, gradient_horizon=k)
            return d.params.wheel_load * jnp.mean(obs.wheel_angular_velocity[-w:])

        p = np.array([float(power(float(v), carved(case, {name: float(v)}))) for v in sweep])
        slope = np.gradient(p, sweep)
        rows = []
        for k in HORIZONS:
            rows.append((k, [float(jax.grad(lambda x, s=carved(case, {name: v}):
                                            power(x, s, k))(jnp.asarray(v)))
                             for v in points]))
            print(name, k, rows[-1][1], flush=True)
        at = [float(slope[np.argmin(np.abs(sweep - v))]) for v in points]
        head = " | ".join(f"{name} = {v:g} {unit}" for v in points)
        parts.append("\n".join([
            f"{name} (dP/d{name}, W/m per {unit}):", "",
            f"| derivative | {head} |", "| --- | " + " | ".join("---" for _ in points) + " |",
            *[f"| K = {k} | " + " | ".join(f"{x:+.4g}" for x in g) + " |" for k, g in rows],
            "| sweep slope | " + " | ".join(f"{x:+.4g}" for x in at) + " |", "",
            f"Sweep P({name}), {name} = " + ", ".join(f"{v:g}" for v in sweep) + f" {unit}: "
            + ", ".join(f"{x:.2f}" for x in p) + " W/m."]))
    table = "\n\n".join([
        f"2D river wheel, dx 0.04, float64, I = 0.2 kg·m²/m, τ_L = {LOAD:g} N·m/m, {n} steps "
        f"of {base.config.dt:.4f} s, P over the last {w}; each design starts from the water "
        "carved for it.", *parts])
    print(table)
    print("wrote", write_result("river_design", table))


if __name__ == "__main__":
    main()
