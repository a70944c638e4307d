"""Throughput of the dam break and the waterwheel: compile time, ms/step, particle-steps/s,
neighbour share.

    python experiments/benchmark.py                # the five default cases, float32
    python experiments/benchmark.py --cases 2d-5k wheel-2d --repeats 5 --steps 100

Each case: build, compile one chunk (timed), advance ``--warmup`` steps so the flow is
moving (neighbour rebuilds happen; the waterwheel: 600 steps, until the surge drives the
wheel), then time ``--repeats`` chunks of ``--steps`` steps and
report medians. The neighbour share is 1 − (wall time of the same chunk with the neighbour update
switched off) / (wall time with it), measured back to back.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxsph
from jaxsph.rigid import moving_positions
from jaxsph.rollout import _scan_fn
from jaxsph.step import make_step

# name → (builder, dim, particles per column width a, warm-up steps or None for --warmup);
# fluid count = 2·n² (2D) or 2·n³ (3D)
CASES = {
    "2d-5k": ("dambreak", 2, 50, None),      # dx = 0.02 m, 5 000 fluid
    "2d-50k": ("dambreak", 2, 158, None),    # 49 928 fluid
    "3d-7k": ("dambreak", 3, 15, None),      # 6 750 fluid
    "3d-50k": ("dambreak", 3, 29, None),     # 48 778 fluid
    # the default waterwheel (README main job); warmed up until the surge drives the wheel
    "wheel-2d": ("waterwheel", 2, 50, 600),
}


def timed(fn, *args, repeats=5):
    out = fn(*args)
    jax.block_until_ready(out)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(*args)
        jax.block_until_ready(out)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def _chunk_without_neighbour_update(case, steps):
    step = make_step(case.config, case.neighbour_system, update_neighbours=False)

    def run(state, nbrs, params):
        def body(s, _):
            s, _, obs = step(s, nbrs, params)
            return s, obs.kinetic_energy
        return jax.lax.scan(body, state, None, length=steps)

    return run


def bench(name, steps, repeats, warmup, skin=None):
    builder, dim, n, case_warmup = CASES[name]
    warmup = warmup if case_warmup is None else case_warmup
    case = getattr(jaxsph, builder)(dim=dim, dx=1.0 / n, dtype=jnp.float32,
                                    skin=None if skin is None else skin / n)
    params, nsys = case.params, case.neighbour_system
    fn = _scan_fn(case.config, nsys, steps, False)
    t0 = time.perf_counter()
    compiled = fn.lower(case.state, case.neighbours, params).compile()
    compile_s = time.perf_counter() - t0
    capacity = case.neighbours.max_occupancy
    # warm up into a moving flow (eager rollout re-allocates the list if it overflows)
    state, _ = jaxsph.rollout(case, params, n_steps=warmup, state=case.state, checkpoint=False)
    if case.neighbours.max_occupancy != capacity:  # the list grew: shapes changed
        compiled = fn.lower(state, case.neighbours, params).compile()
    nbrs = case.neighbours
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        new_state, new_nbrs, obs = compiled(state, nbrs, params)
        jax.block_until_ready(new_state)
        walls.append(time.perf_counter() - t0)
        assert not bool(np.any(np.asarray(obs.neighbour_overflow)))
    wall = statistics.median(walls)
    rebuilds = int(np.sum(np.asarray(obs.neighbour_rebuilt)))

    no_update = jax.jit(_chunk_without_neighbour_update(case, steps))
    wall_frozen, _ = timed(no_update, state, nbrs, params, repeats=repeats)
    nb_share = max(0.0, 1.0 - wall_frozen / wall)
    update = jax.jit(lambda xf, xb, xw, nb: nsys.update(nb, xf, xb, x_moving=xw))
    far = dataclasses.replace(nbrs, fluid=dataclasses.replace(
        nbrs.fluid, reference_position=nbrs.fluid.reference_position + 1e3))
    t_rebuild, _ = timed(update, state.fluid.x, state.boundary.x, moving_positions(state), far,
                         repeats=repeats)
    return {
        "case": name, "skin_dx": case.config.skin / case.config.dx, "dim": dim, "fluid": case.n_fluid,
        "boundary": case.n_boundary + nsys.n_moving, "wheel_samples": nsys.n_moving,
        "dx_m": case.config.dx, "dt_s": case.config.dt, "iterations": case.config.solver.iterations,
        "steps": steps, "compile_s": compile_s, "ms_per_step": 1e3 * wall / steps,
        "particle_steps_per_s": case.n_fluid * steps / wall,
        "rebuilds_per_100_steps": 100 * rebuilds / steps, "rebuild_ms": 1e3 * t_rebuild,
        "neighbour_share": nb_share,
        "density_error_mean": float(np.mean(np.asarray(obs.density_error_mean))),
        "neighbours_per_particle": int(nbrs.max_occupancy),
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=150)
    ap.add_argument("--skin", type=float, default=None, help="neighbour skin in units of dx")
    ap.add_argument("--out", default="experiments/out/benchmark.json")
    args = ap.parse_args()
    rows = []
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}, float32, "
          f"medians of {args.repeats} × {args.steps} steps")
    head = (f"{'case':8} {'fluid':>7} {'bound':>7} {'compile s':>9} {'ms/step':>8} "
            f"{'p-steps/s':>10} {'rebuild/100':>11} {'nbr share':>9} {'rho err':>8}")
    print(head)
    for name in args.cases:
        r = bench(name, args.steps, args.repeats, args.warmup, args.skin)
        rows.append(r)
        print(f"{r['case']:8} {r['fluid']:7d} {r['boundary']:7d} {r['compile_s']:9.1f} "
              f"{r['ms_per_step']:8.1f} {r['particle_steps_per_s']:10.3g} "
              f"{r['rebuilds_per_100_steps']:11.0f} {r['neighbour_share']:9.0%} "
              f"{r['density_error_mean']:8.2%}", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
