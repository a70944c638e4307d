"""The three boundary-pressure rules side by side: akinci (the default), mirror, adami.

For each rule (2D, float32 unless --x64):

* the tank at rest (``hydrostatic_tank``, ν = 0.01 m²/s to damp the start): after
  ``--settle`` s, the first four fluid layers' pressure over ρ0 g (fill − y) − 1, particle
  by particle in the middle 60 % of the width, averaged over 10 states in the next 0.5 s;
  the same for a wall probe (``jaxsph.wall_probe`` on the left wall at a quarter of the
  fill height, its mean over every step of that 0.5 s); the mean kinetic energy over that
  0.5 s (J/m: the spurious motion of water at rest); and the walls' vertical load over the
  water's weight (``run.loads.boundary_loads``);
* the closed box without gravity (the README's energy check): water filling a box, ν =
  1e-6, 2000 steps of 5e-4 s, with the basic and the iterative solver: the largest kinetic
  energy over the last 500 steps over the largest over steps 100–400 (walls that do net
  work make it grow);
* the cost (a timing: ``--no-cost`` leaves it out on a busy machine): the 2D waterwheel
  (dx = 0.02 m, 5 000 particles) 300 steps into its run, then 5 pairs of 100-step runs,
  akinci and adami in turn: the median ms per step of each and the median of the pairs'
  ratios.

    python experiments/wall_pressure.py [--dx 0.05 0.025] [--x64] [--no-cost]

Writes docs/results/wall_pressure.md (the tank and the closed box) and, with the cost,
docs/results/wall_pressure_cost.md: the tables the docs include; prints them.
"""
from __future__ import annotations

import argparse
import statistics
import time
import numpy as np

from common import write_result

RULES = ("akinci", "mirror", "adami")
G, RHO0 = 9.81, 1000.0


def tank(rule: str, dx: float, settle: float):
    """(layers (4,), wall probe, kinetic energy J/m, floor load / weight, fluid count) of a
    settled tank; layers and probe as p / (ρ0 g depth) − 1."""
    import jaxsph
    from jaxsph.run.loads import boundary_loads

    case = jaxsph.hydrostatic_tank(dim=2, dx=dx, viscosity=0.01, boundary_pressure=rule)
    fill = case.geometry["fill_height"]
    probe = jaxsph.wall_probe([float(case.geometry["tank_lower"][0]), 0.25 * fill], [1.0, 0.0],
                              dx)
    case = jaxsph.with_probes(case, jaxsph.Probes(pressure=[probe]))
    dt = case.config.dt
    state, _ = jaxsph.rollout(case, n_steps=int(round(settle / dt)), checkpoint=False)
    layers, ke, probed = [], [], []
    for _ in range(10):
        state, obs = jaxsph.rollout(case, n_steps=int(round(0.05 / dt)), state=state,
                                    checkpoint=False)
        x, p = np.asarray(state.fluid.x), np.asarray(state.fluid.p)
        middle = (x[:, 0] > 0.2) & (x[:, 0] < 0.8)
        rows = []
        for k in range(4):
            b = middle & (np.abs(x[:, 1] - (k + 0.5) * dx) < 0.5 * dx)
            rows.append(np.mean(p[b] / (RHO0 * G * (fill - x[b, 1]))) - 1)
        layers.append(rows)
        ke.append(float(np.mean(np.asarray(obs.kinetic_energy))))
        probed.append(np.asarray(obs.probe_pressure)[:, 0])
    walls = boundary_loads(case, state)["walls"]
    weight = case.n_fluid * RHO0 * case.config.particle_volume * G
    floor = -float(walls["force_pressure"][1] + walls["force_viscous"][1]) / weight
    wall = float(np.mean(np.concatenate(probed)) / (RHO0 * G * (fill - probe[1]))) - 1
    return np.mean(layers, axis=0), wall, float(np.mean(ke)), floor, case.n_fluid


def wheel_cost(rules=("akinci", "adami"), repeats=5):
    """{rule: median s per step} and the median ratio of the last rule's to the first's,
    from paired 100-step runs of the 2D waterwheel (dx = 0.02 m) 300 steps in."""
    import jaxsph

    runs = {}
    for rule in rules:
        case = jaxsph.waterwheel(dim=2, dx=0.02, boundary_pressure=rule)
        state, _ = jaxsph.rollout(case, n_steps=300, checkpoint=False)  # compiles too
        runs[rule] = (case, state, [])
    for _ in range(repeats):
        for rule in rules:
            case, state, times = runs[rule]
            t0 = time.perf_counter()
            _, obs = jaxsph.rollout(case, n_steps=100, state=state, checkpoint=False)
            np.asarray(obs.kinetic_energy)
            times.append((time.perf_counter() - t0) / 100)
    first, last = runs[rules[0]][2], runs[rules[-1]][2]
    return ({r: statistics.median(t) for r, (_, _, t) in runs.items()},
            statistics.median(b / a for a, b in zip(first, last)))


def closed_box(rule: str, solver: str) -> float:
    """max KE over the last 500 steps / max KE over steps 100–400 of the closed box."""
    import jaxsph
    from jaxsph.scenes.geometry import fluid_block, tank_walls

    cfg = jaxsph.Config(dim=2, dx=0.05, dt=5e-4, solver=solver, boundary_pressure=rule)
    params = jaxsph.Params.create(2, viscosity=1e-6, stiffness=2e5, gravity=0.0)
    case = jaxsph.make_case(fluid_block([0, 0], [1, 1], 0.05), tank_walls([0, 0], [1, 1], 0.05),
                            cfg, params, tank_lower=[0, 0], tank_upper=[1, 1], v_ref=1.0)
    _, obs = jaxsph.rollout(case, n_steps=2000, checkpoint=False)
    ke = np.asarray(obs.kinetic_energy)
    return float(ke[-500:].max() / ke[100:400].max())


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dx", type=float, nargs="+", default=[0.05, 0.025])
    ap.add_argument("--settle", type=float, default=2.0, help="s before the averages")
    ap.add_argument("--x64", action="store_true", help="float64")
    ap.add_argument("--no-cost", action="store_true",
                    help="leave out the timing (the waterwheel's ms per step per rule)")
    ap.add_argument("--out", default="wall_pressure",
                    help="name of the tables under docs/results/ (NAME.md, NAME_cost.md)")
    args = ap.parse_args()
    if args.x64:
        import jax
        jax.config.update("jax_enable_x64", True)
    dtype = "float64" if args.x64 else "float32"
    lines = [f"Tank at rest (2D, {dtype}, ν = 0.01 m²/s, {args.settle:g} s to settle, then the "
             "mean over 0.5 s): pressure / ρ0 g depth − 1 of the first four fluid layers "
             "(middle 60 % of the width) and of a wall probe on the side wall at a quarter of "
             "the fill height; the kinetic energy left; the walls' vertical load.", "",
             "| rule | dx m | fluid | layer 1 | layer 2 | layer 3 | layer 4 | wall probe "
             "| KE at rest J/m | floor load / weight |", "|" + "---|" * 10]
    for dx in args.dx:
        for rule in RULES:
            layers, wall, ke, floor, n = tank(rule, dx, args.settle)
            lines.append(f"| {rule} | {dx:g} | {n} | " + " | ".join(f"{v:+.1%}" for v in layers)
                         + f" | {wall:+.1%} | {ke:.3g} | {floor:.3f} |")
            print(lines[-1], flush=True)
    lines += ["", f"Closed box without gravity (2D, {dtype}, dx = 0.05 m, 2 000 steps of 5e-4 s): "
              "peak kinetic energy over the last 500 steps / over steps 100–400 (walls that do "
              "net work make it grow).", "",
              "| rule | basic solver | iterative SESPH |", "|---|---|---|"]
    for rule in RULES:
        lines.append(f"| {rule} | {closed_box(rule, 'basic'):.2f} | "
                     f"{closed_box(rule, 'sesph'):.2f} |")
        print(lines[-1], flush=True)
    print(f"wrote {write_result(args.out, chr(10).join(lines))}")
    if args.no_cost:
        return
    per_step, ratio = wheel_cost()
    cost = ("Cost: the 2D waterwheel, dx = 0.02 m (5 000 particles, "
            f"{dtype}), median of 5 paired 100-step runs: "
            + ", ".join(f"{r} {1e3 * t:.1f} ms/step" for r, t in per_step.items())
            + f"; adami / akinci {ratio:.3f} ({ratio - 1:+.0%} per step)")
    print(cost, flush=True)
    print(f"wrote {write_result(args.out + '_cost', cost)}")


if __name__ == "__main__":
    main()
