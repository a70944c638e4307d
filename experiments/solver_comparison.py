"""Pressure solvers side by side on the dam break: iterations, density error, surge front.

    python experiments/solver_comparison.py                 # 2D, dx = a/50 (2 500 fluid), T ≤ 3
    python experiments/solver_comparison.py --n 25 --t-end 2 --converged
    python experiments/solver_comparison.py --dim 3         # sph-3d (6 859 fluid), first 1 s

Each solver runs the same dam break (iterative SESPH, the seed's scheme and the default;
IISPH warm-started and from zero; with fixed iterations and with a tolerance). For each it
reports the mean pressure iterations per step, the mean and largest (over steps) mean
density error (ρ*/ρ0 − 1)⁺, the surge front's largest lead over Martin & Moyce (1952) and
the wall time of the run (first chunk's compile included, so compare iterations, not
seconds). ``--converged`` adds both solvers at a tolerance of 1e-5 (cap 300): the flow the
iterations converge to. ``--dim 3``: ``benchmark.py``'s ``sph-3d`` geometry over its first
simulated second (no front: the 3D tank has no Martin & Moyce column). Writes
``docs/results/solver_comparison.md`` (3D: ``solver_comparison_3d.md``).
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

import jaxsph
from common import stamp, write_result
from jaxsph.core.solvers import get_solver

#: (label, solver settings) in the order of the table.
SOLVERS = [
    ("sesph, 10 iterations (default)", dict(solver="sesph", iterations=10)),
    ("iisph, 5 iterations, warm 0.5", dict(solver="iisph", iterations=5)),
    ("iisph, 10 iterations, warm 0.5", dict(solver="iisph", iterations=10)),
    ("iisph, 10 iterations, from zero", dict(solver=get_solver("iisph", warm_start=0.0))),
    ("sesph, tolerance 0.1 % (cap 100)", dict(solver="sesph", iterations=100, tolerance=1e-3)),
    ("iisph, tolerance 0.1 % (cap 100), warm 0.5", dict(solver="iisph", iterations=100,
                                                        tolerance=1e-3)),
    ("iisph, tolerance 0.1 % (cap 100), from zero", dict(solver=get_solver(
        "iisph", warm_start=0.0, iterations=100, tolerance=1e-3))),
    ("sesph, tolerance 1 % (cap 10)", dict(solver="sesph", iterations=10, tolerance=1e-2)),
    ("iisph, tolerance 1 % (cap 10), warm 0.5", dict(solver="iisph", iterations=10,
                                                     tolerance=1e-2)),
]
#: The converged flow (``--converged``).
CONVERGED = [
    ("sesph, tolerance 1e-5 (cap 300)", dict(solver="sesph", iterations=300, tolerance=1e-5)),
    ("iisph, tolerance 1e-5 (cap 300), warm 0.5", dict(solver="iisph", iterations=300,
                                                       tolerance=1e-5)),
]
#: ``--dim 3``: benchmark.py's sph-3d tank and block.
SPH_3D = dict(dim=3, dx=0.05, width=0.95, height=0.95, depth=0.95, tank_length=4.0,
              tank_height=1.5)


def run(n: int, t_end_T: float, settings: dict, dim: int = 2):
    """One dam break: (case, T, Z, iterations (steps,), density errors (steps,), wall s).
    2D: dx = a/n to T = t√(2g/a) ≤ t_end_T, front Z = z/a; 3D: SPH_3D to t_end_T seconds,
    no front (T, Z empty)."""
    if dim == 3:
        case = jaxsph.dambreak(**SPH_3D, **settings)
        t0 = time.perf_counter()
        _, obs = jaxsph.rollout(case, n_steps=int(round(t_end_T / case.config.dt)),
                                checkpoint=False)
        its, errs = np.asarray(obs.iterations), np.asarray(obs.density_error_mean)
        return case, None, None, its, errs, time.perf_counter() - t0
    case = jaxsph.dambreak(dim=2, dx=1.0 / n, **settings)
    a = case.geometry["column_width"]
    scale = math.sqrt(2 * 9.81 / a)
    state, T, Z, its, errs = case.state, [0.0], [1.0], [], []
    chunk = max(1, int(round(0.05 / scale / case.config.dt)))
    t0 = time.perf_counter()
    while T[-1] < t_end_T:
        state, obs = jaxsph.rollout(case, n_steps=chunk, state=state, checkpoint=False)
        its.append(np.asarray(obs.iterations))
        errs.append(np.asarray(obs.density_error_mean))
        T.append(float(state.time) * scale)
        Z.append(jaxsph.surge_front(state.fluid.x, case.config.dx) / a)
    return (case, np.array(T), np.array(Z), np.concatenate(its), np.concatenate(errs),
            time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dim", type=int, choices=(2, 3), default=2)
    ap.add_argument("--n", type=int, default=50, help="2D: particles across the column width a")
    ap.add_argument("--t-end", type=float, default=None,
                    help="2D: T = t√(2g/a) (default 3); 3D: simulated seconds (default 1)")
    ap.add_argument("--converged", action="store_true", help="add both solvers at 1e-5")
    ap.add_argument("--only", type=int, nargs="+", default=None,
                    help="indices into the solver list (default: all)")
    args = ap.parse_args()
    t_end = args.t_end or (3.0 if args.dim == 2 else 1.0)
    ref = jaxsph.martin_moyce()
    ref = ref[ref[:, 0] <= t_end]
    solvers = SOLVERS + (CONVERGED if args.converged else [])
    chosen = [solvers[i] for i in (args.only or range(len(solvers)))]
    rows = []
    for label, settings in chosen:
        case, T, Z, its, errs, wall = run(args.n, t_end, settings, args.dim)
        lead = (float(np.max((np.interp(ref[:, 0], T, Z) - ref[:, 1]) / ref[:, 1]))
                if T is not None else None)
        rows.append((label, its.mean(), its.max(), errs.mean(), errs.max(), lead, wall,
                     case.n_fluid, len(its)))
        front = "" if lead is None else f"  front lead ≤ {lead:+.1%}"
        print(f"{label:45s} iterations {its.mean():6.2f} (max {its.max():3d})  density error "
              f"mean {errs.mean():.4%} max {errs.max():.3%}{front}  {wall:6.1f} s  "
              f"({case.n_fluid} fluid, {len(its)} steps)", flush=True)
    if args.dim == 2:
        what = (f"2D dam break, dx = a/{args.n} ({rows[0][7]} fluid particles), T = t√(2g/a) ≤ "
                f"{t_end:g} ({rows[0][8]} steps)")
    else:
        what = (f"3D dam break of `benchmark.py`'s `sph-3d` ({rows[0][7]} fluid particles), "
                f"the first {t_end:g} s ({rows[0][8]} steps)")
    lines = [f"{what}, float32, the default stiffness and dt. Density error: the mean over the "
             "fluid of (ρ*/ρ0 − 1)⁺ after the last iteration, its mean and its largest value "
             "over the steps."
             + (" Front: the largest lead over Martin & Moyce (1952) at their sample times."
                if args.dim == 2 else "")
             + f" Wall: the whole run with its compile, on 2 CPU cores ({stamp()}).", "",
             "| solver | iterations per step (mean, max) | density error (mean, max) | "
             + ("front lead | " if args.dim == 2 else "") + "wall s |",
             "| --- | ---: | ---: |" + (" ---: |" if args.dim == 2 else "") + " ---: |"]
    for label, it_mean, it_max, e_mean, e_max, lead, wall, _, _ in rows:
        lines.append(f"| {label} | {it_mean:.2f}, {it_max} | {e_mean:.3%}, {e_max:.2%} | "
                     + (f"{lead:+.1%} | " if lead is not None else "") + f"{wall:.0f} |")
    name = "solver_comparison" + ("_3d" if args.dim == 3 else "")
    if args.only is None:
        print(f"wrote {write_result(name, chr(10).join(lines))}")
    else:
        print("\n".join(lines))


if __name__ == "__main__":
    main()
