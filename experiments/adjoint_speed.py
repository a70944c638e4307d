"""Reverse mode vs forward run, adjoint='custom' vs 'autodiff', in one process.

    python experiments/adjoint_speed.py                    # 500 and 2000 steps
    python experiments/adjoint_speed.py --steps 500 --repeats 3

Case: the default 2D waterwheel (5 000 fluid particles, float32, iterative SESPH, 10
iterations). Loss: mean wheel ω over the last quarter of the rollout. Modes: forward
(``checkpoint=False``), reverse with each adjoint (``jax.grad`` w.r.t. all Params,
``checkpoint=True``: per-step rematerialisation, nested √n segments from 256 steps on).
The calls are interleaved (forward, custom, autodiff, forward, …) and each time is the
median of ``--repeats`` calls after a first (compiling) one, wall clock and process CPU
time, so the ratios compare runs under the same machine load. Peak RSS is the process's
(all modes together). Writes experiments/out/adjoint_speed.json.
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

import jaxsph
from common import write_result


def with_adjoint(case, adjoint):
    return dataclasses.replace(case, config=dataclasses.replace(case.config, adjoint=adjoint))


def measure(steps: int, repeats: int) -> dict:
    case = jaxsph.waterwheel(dim=2, dtype=jnp.float32)
    window = max(1, steps // 4)
    # size the neighbour list eagerly (under jit/grad an overflow could not be redone)
    _, _, case.neighbours = jaxsph.rollout(case, case.params, steps, checkpoint=False,
                                           return_neighbours=True)

    def loss(params, c, checkpoint=True):
        _, obs = jaxsph.rollout(c, params, steps, checkpoint=checkpoint)
        return jnp.mean(obs.wheel_angular_velocity[-window:])

    fns = {"forward": jax.jit(lambda q: loss(q, case, checkpoint=False))}
    for adj in ("custom", "autodiff"):
        c = with_adjoint(case, adj)
        c.neighbours = case.neighbours
        fns[f"reverse_{adj}"] = jax.jit(jax.grad(lambda q, c=c: loss(q, c)))
    first = {}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        jax.block_until_ready(fn(case.params))
        first[name] = time.perf_counter() - t0
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            jax.block_until_ready(fn(case.params))
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    row = {"steps": steps, "fluid": case.n_fluid, "dtype": "float32", "repeats": repeats,
           "first_call_s": first,
           "wall_s": {k: statistics.median(v) for k, v in wall.items()},
           "cpu_s": {k: statistics.median(v) for k, v in cpu.items()},
           "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6}
    row["ratio_wall"] = {k: v / row["wall_s"]["forward"] for k, v in row["wall_s"].items()}
    row["ratio_cpu"] = {k: v / row["cpu_s"]["forward"] for k, v in row["cpu_s"].items()}
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, nargs="+", default=[500, 2000])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="experiments/out/adjoint_speed.json")
    args = ap.parse_args()
    rows = []
    for steps in args.steps:
        r = measure(steps, args.repeats)
        rows.append(r)
        for k in r["wall_s"]:
            print(f"{steps:5d} steps {k:17s} wall {r['wall_s'][k]:7.1f} s "
                  f"({r['ratio_wall'][k]:.2f}× fwd)  cpu {r['cpu_s'][k]:7.1f} s "
                  f"({r['ratio_cpu'][k]:.2f}× fwd)", flush=True)
        print(f"      peak RSS {r['peak_rss_gb']:.2f} GB (all modes in one process)", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=2))
    print(f"wrote {args.out}")
    lines = ["| steps | fluid | dtype | forward wall s | reverse `autodiff` s (× fwd) "
             "| reverse `custom` s (× fwd) | peak RSS (all modes) |",
             "| ---: | ---: | --- | ---: | ---: | ---: | ---: |"]
    for r in rows:
        w, x = r["wall_s"], r["ratio_wall"]
        lines.append(f"| {r['steps']} | {r['fluid']} | {r['dtype']} | {w['forward']:.1f} "
                     f"| {w['reverse_autodiff']:.1f} ({x['reverse_autodiff']:.2f}×) "
                     f"| {w['reverse_custom']:.1f} ({x['reverse_custom']:.2f}×) "
                     f"| {r['peak_rss_gb']:.2f} GB |")
    print(f"wrote {write_result('adjoint_speed', chr(10).join(lines))}")


if __name__ == "__main__":
    main()
