"""Wall time and peak memory of forward runs vs reverse- and forward-mode gradients.

    python experiments/gradient_memory.py                      # 100, 500, 2000 steps
    python experiments/gradient_memory.py --steps 100 500 --repeats 1

Case: the default 2D waterwheel (5 000 fluid particles, float32). Loss: mean wheel ω over
the last quarter of the rollout. Modes:

* forward  — ``rollout(..., checkpoint=False)`` and the loss (no derivative);
* reverse  — ``jax.grad`` w.r.t. all Params (``checkpoint=True``: per-step rematerialisation,
  nested √n segments from 256 steps on);
* jvp      — ``jax.jvp`` w.r.t. viscosity and stiffness (two forward-mode passes, i.e.
  ``jacfwd`` of the two parameters).

Each (mode, steps) runs in its own process, so its peak RSS (ru_maxrss, which includes
~0.4 GB of Python/JAX/XLA) is its own. Time: the first call (compile + run) and the median
of ``--repeats`` further calls. Writes experiments/out/gradient_memory.json and the table the
docs include, docs/results/gradient_memory.md (timings: run it on a quiet machine).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

from common import write_result

#: The table's column per mode.
COLUMNS = {"forward": "forward", "reverse": "reverse (`grad`, all params)",
           "jvp": "forward mode (2 `jvp`s: ν, k)"}


def worker(mode: str, steps: int, repeats: int) -> dict:
    import resource

    import dataclasses
    import jax
    import jax.numpy as jnp

    import jaxsph

    case = jaxsph.waterwheel(dim=2, dtype=jnp.float32)
    p = case.params
    window = max(1, steps // 4)
    # size the neighbour list eagerly (under jit/grad an overflow could not be redone)
    _, _, case.neighbours = jaxsph.rollout(case, p, steps, checkpoint=False, return_neighbours=True)

    def loss(params, checkpoint=True):
        _, obs = jaxsph.rollout(case, params, steps, checkpoint=checkpoint)
        return jnp.mean(obs.wheel_angular_velocity[-window:])

    if mode == "forward":
        fn = jax.jit(lambda q: loss(q, checkpoint=False))
    elif mode == "reverse":
        fn = jax.jit(jax.grad(loss))
    elif mode == "jvp":
        zero = jax.tree_util.tree_map(jnp.zeros_like, p)
        tangents = [dataclasses.replace(zero, **{n: jnp.ones_like(getattr(p, n))})
                    for n in ("viscosity", "stiffness")]
        fn = jax.jit(lambda q: [jax.jvp(lambda r: loss(r, checkpoint=False), (q,), (t,))[1]
                                for t in tangents])
    else:
        raise ValueError(mode)
    t0 = time.perf_counter()
    jax.block_until_ready(fn(p))
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(p))
        runs.append(time.perf_counter() - t0)
    return {"mode": mode, "steps": steps, "fluid": case.n_fluid, "dtype": "float32",
            "first_call_s": first, "run_s": statistics.median(runs) if runs else first,
            "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6}


def table(rows, modes, repeats) -> str:
    """A row per step count: each mode's time (× forward) and the peak RSS of each."""
    steps = list(dict.fromkeys(r["steps"] for r in rows))
    fluid = rows[0]["fluid"]
    lines = [f"Default 2D waterwheel ({fluid} fluid particles, {rows[0]['dtype']}), loss = mean ω "
             f"over the last quarter; each (mode, steps) its own process, the median of "
             f"{repeats} calls after the first (compiling) one; peak RSS includes the process's "
             "Python/JAX/XLA:", "",
             "| steps | " + " | ".join(COLUMNS.get(m, m) for m in modes) + " | peak RSS "
             + " / ".join({"forward": "fwd", "reverse": "rev"}.get(m, m) for m in modes) + " |",
             "| ---: |" + " ---: |" * (len(modes) + 1)]
    for n in steps:
        by = {r["mode"]: r for r in rows if r["steps"] == n}
        cells = [f"{by[m]['run_s']:.1f} s" + (f" ({by[m]['ratio_to_forward']:.2f}×)"
                                              if by[m].get("ratio_to_forward") and m != "forward"
                                              else "") for m in modes]
        lines.append(f"| {n} | " + " | ".join(cells) + " | "
                     + " / ".join(f"{by[m]['peak_rss_gb']:.2f}" for m in modes) + " GB |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, nargs="+", default=[100, 500, 2000])
    ap.add_argument("--modes", nargs="+", default=["forward", "reverse", "jvp"])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", default="experiments/out/gradient_memory.json")
    ap.add_argument("--worker", nargs=3, metavar=("MODE", "STEPS", "REPEATS"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker[0], int(args.worker[1]), int(args.worker[2]))))
        return
    rows = []
    print(f"{'steps':>6} {'mode':8} {'first call s':>12} {'run s':>8} {'× forward':>9} {'peak RSS GB':>11}")
    for steps in args.steps:
        base = None
        for mode in args.modes:
            out = subprocess.run([sys.executable, __file__, "--worker", mode, str(steps),
                                  str(args.repeats)], capture_output=True, text=True)
            if out.returncode:
                print(out.stderr[-2000:])
                raise SystemExit(f"{mode} at {steps} steps failed")
            r = json.loads(out.stdout.strip().splitlines()[-1])
            base = r["run_s"] if mode == "forward" else base
            r["ratio_to_forward"] = r["run_s"] / base if base else None
            rows.append(r)
            ratio = f"{r['ratio_to_forward']:9.2f}" if base else f"{'':9}"
            print(f"{steps:6d} {mode:8} {r['first_call_s']:12.1f} {r['run_s']:8.1f} {ratio} "
                  f"{r['peak_rss_gb']:11.2f}", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=2))
    print(f"wrote {args.out}")
    print(f"wrote {write_result('gradient_memory', table(rows, args.modes, args.repeats))}")


if __name__ == "__main__":
    main()
