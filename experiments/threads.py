"""One CPU core against all of them: the same benchmark cases pinned to 1 core and to N.

    python experiments/threads.py                      # 2d-5k and sph-3d, 1 vs all cores
    python experiments/threads.py --cases sph-3d --rounds 3

Each round runs ``experiments/benchmark.py`` once pinned to core 0 and once on every core
this process may use (``taskset``), alternating, so both see the same machine load. XLA's
CPU client sizes its intra-op thread pool from the cores the process may run on, and numba
(the 'numba' neighbour backend) from ``NUMBA_NUM_THREADS``, set here to the same count.
Reports the median ms/step over the rounds and the speed-up of N cores over 1; writes
experiments/out/threads.json and the table the docs include, docs/results/threads.md
(timings: run it on a quiet machine).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

from common import write_result  # noqa: E402


def run(cases, cores, steps, repeats, warmup, backend):
    """One benchmark.py run on ``cores`` (a list of core ids); its rows."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.json"
        env = dict(os.environ, NUMBA_NUM_THREADS=str(len(cores)))
        cmd = ["taskset", "-c", ",".join(map(str, cores)), sys.executable,
               str(HERE / "benchmark.py"), "--cases", *cases, "--steps", str(steps),
               "--repeats", str(repeats), "--warmup", str(warmup), "--backend", backend,
               "--out", str(out)]
        subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
        return json.loads(out.read_text())


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=["2d-5k", "sph-3d"])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--out", default="experiments/out/threads.json")
    args = ap.parse_args()
    if shutil.which("taskset") is None:
        sys.exit("threads.py needs taskset (util-linux) to pin the benchmark to cores")
    every = sorted(os.sched_getaffinity(0))
    if len(every) < 2:
        sys.exit(f"this process may use only {len(every)} core: nothing to compare")
    layouts = {1: every[:1], len(every): every}
    ms = {(c, n): [] for c in args.cases for n in layouts}
    for r in range(args.rounds):
        for n, cores in layouts.items():
            for row in run(args.cases, cores, args.steps, args.repeats, args.warmup,
                           args.backend):
                ms[(row["case"], n)].append(row["ms_per_step"])
                backend = row["backend"]
            print(f"round {r + 1}/{args.rounds}, {n} core(s) done", flush=True)
    rows = []
    print(f"\nbackend {backend}, float32, median ms/step over {args.rounds} rounds "
          f"(each a median of {args.repeats} × {args.steps} steps)")
    print(f"{'case':10} " + " ".join(f"{f'{n} core(s)':>10}" for n in layouts) + "  speed-up")
    for case in args.cases:
        med = {n: statistics.median(ms[(case, n)]) for n in layouts}
        n_max = max(layouts)
        rows.append({"case": case, "backend": backend, "rounds": args.rounds,
                     **{f"ms_per_step_{n}_cores": med[n] for n in layouts},
                     "runs": {str(n): ms[(case, n)] for n in layouts},
                     "speedup": med[1] / med[n_max]})
        print(f"{case:10} " + " ".join(f"{med[n]:10.1f}" for n in layouts)
              + f"  {med[1] / med[n_max]:.2f}×")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=2))
    print(f"wrote {args.out}")
    n_max = max(layouts)
    lines = [f"`benchmark.py` pinned with `taskset` to 1 core and to {n_max}, alternating, "
             f"{args.rounds} rounds (each a median of {args.repeats} × {args.steps} steps), "
             f"backend {backend}, float32; median ms/step:", "",
             f"| case | 1 core | {n_max} cores | speed-up |", "| --- | ---: | ---: | ---: |"]
    for r in rows:
        lines.append(f"| {r['case']} | {r['ms_per_step_1_cores']:.1f} "
                     f"| {r[f'ms_per_step_{n_max}_cores']:.1f} | {r['speedup']:.2f}× |")
    print(f"wrote {write_result('threads', chr(10).join(lines))}")


if __name__ == "__main__":
    main()
