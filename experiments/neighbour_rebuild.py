"""Neighbour rebuild cost per backend, and the wall of an ensemble against one member.

    python experiments/neighbour_rebuild.py                       # sph-3d and 3d-50k
    python experiments/neighbour_rebuild.py --cases sph-3d --backends numba kdtree
    python experiments/neighbour_rebuild.py --ensemble            # + 4 members vs 1

Rebuild: each case is built as ``experiments/benchmark.py`` builds it (float32, default skin
dx/2, so the rows reach H + skin), and the backend's own ``update`` is jitted as the step
calls it, with a reference position moved far away so that every call rebuilds the fluid–
fluid (with the moving samples) and the fluid–wall rows. The median and the fastest of
``--repeats`` calls are reported (the machine is shared: the fastest is the least
disturbed).

Ensemble: ``jaxsph.ensemble`` over ``--members`` viscosities against the same call with one
member, ``--steps`` steps from a moving flow (after ``--warmup`` steps), medians of
``--ensemble-repeats``; under ``vmap`` a member rebuilds only when it moved past skin/2 (one
host call per step for all members), so B members should cost about B single members.

Writes ``experiments/out/neighbour_rebuild.json`` and the table the docs include,
``docs/results/neighbour_rebuild.md`` (timings: run it on a quiet machine).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxsph
from jaxsph.core.rigid import moving_positions

from benchmark import CASES  # noqa: E402  (the same case definitions as the benchmark)
from common import timed, write_result


def build(name: str, backend: str, skin=None):
    spec = dict(CASES[name])
    builder = spec.pop("builder")
    spec.pop("warmup", None)
    if skin is not None:
        spec["skin"] = skin * spec["dx"]
    return getattr(jaxsph, builder)(dtype=jnp.float32, neighbour_backend=backend, **spec)


def rebuild_row(name: str, backend: str, repeats: int) -> dict:
    case = build(name, backend)
    nsys, nbrs, state = case.neighbour_system, case.neighbours, case.state
    update = jax.jit(lambda xf, xb, xw, nb: nsys.update(nb, xf, xb, x_moving=xw))
    far = dataclasses.replace(nbrs, reference_position=nbrs.reference_position + 1e3)
    args = (state.fluid.x, state.boundary.x, moving_positions(state), far)
    out = update(*args)
    assert bool(jnp.all(out.reference_position == nsys.listed_positions(
        state.fluid.x, moving_positions(state)))), "the update did not rebuild"
    assert not bool(out.overflow.any())
    median, fastest = timed(update, *args, repeats=repeats)
    caps = nbrs.capacities
    return {"case": name, "backend": backend, "fluid": case.n_fluid,
            "walls": case.n_boundary, "moving": nsys.n_moving, "dim": case.config.dim,
            "dx_m": case.config.dx, "reach_m": nsys.reach, "dtype": "float32",
            "merged_capacity": caps.merged, "wall_capacity": caps.walls,
            "pairs": int(np.sum(np.asarray(out.merged) < nsys.n_total)),
            "repeats": repeats, "median_ms": 1e3 * median, "fastest_ms": 1e3 * fastest}


def ensemble_row(name: str, backend: str, members: int, steps: int, warmup: int,
                 repeats: int) -> dict:
    case = build(name, backend)
    state, _, nbrs = jaxsph.rollout(case, n_steps=warmup, checkpoint=False,
                                    return_neighbours=True)
    nu = float(case.params.viscosity)
    batch = jaxsph.sweep(case.params, viscosity=nu * np.linspace(1.0, 1.2, members))
    one = jaxsph.sweep(case.params, viscosity=[nu])

    def run(params):
        final, obs = jaxsph.ensemble(case, params, steps, state=state, neighbours=nbrs)
        return final.fluid.x, obs.neighbour_rebuilt

    nsys = case.neighbour_system
    runs = {"one": one, "batch": batch}
    for params in runs.values():
        run(params)  # compile
    # Interleaved (one, batch, one, batch, ...): load from other jobs hits both alike.
    times = {label: [] for label in runs}
    rebuilt = {}
    for _ in range(repeats):
        for label, params in runs.items():
            getattr(nsys, "stats", {}).clear()
            t0 = time.perf_counter()
            _, flags = jax.block_until_ready(run(params))
            times[label].append(time.perf_counter() - t0)
            rebuilt[label] = {"member_rebuilds": int(np.sum(np.asarray(flags))),
                              "host": dict(getattr(nsys, "stats", {}))}
    walls = {label: statistics.median(t) for label, t in times.items()}
    return {"case": name, "backend": backend, "fluid": case.n_fluid, "members": members,
            "steps": steps, "dtype": "float32", "repeats": repeats,
            "one_member_s": walls["one"], "members_s": walls["batch"],
            "ratio": walls["batch"] / walls["one"],
            "ratio_of_fastest": min(times["batch"]) / min(times["one"]), "rebuilds": rebuilt}


def table(rows, ens, args) -> str:
    """The rebuild rows (a column per backend) and the ensemble rows, as markdown."""
    lines = []
    if rows:
        backends = list(dict.fromkeys(r["backend"] for r in rows))
        lines += [f"Neighbour rebuild through the jitted update (fluid–fluid with the moving "
                  f"samples, and fluid–wall), float32, median (fastest) of {args.repeats} "
                  "calls, ms:", "",
                  "| case | fluid | walls | " + " | ".join(backends) + " |",
                  "| --- | ---: | ---: |" + " ---: |" * len(backends)]
        for name in dict.fromkeys(r["case"] for r in rows):
            by = {r["backend"]: r for r in rows if r["case"] == name}
            first = next(iter(by.values()))
            lines.append(f"| {name} | {first['fluid']} | {first['walls']} | " + " | ".join(
                f"{by[b]['median_ms']:.1f} ({by[b]['fastest_ms']:.1f})" if b in by else ""
                for b in backends) + " |")
    if ens:
        lines += [""] if lines else []
        lines += [f"Ensemble of {ens[0]['members']} members against one ({ens[0]['case']}, "
                  f"{ens[0]['steps']} steps from a moving flow, medians of {ens[0]['repeats']}):",
                  "", "| backend | one member s | members s | ratio (of the fastest) |",
                  "| --- | ---: | ---: | ---: |"]
        for r in ens:
            lines.append(f"| {r['backend']} | {r['one_member_s']:.2f} | {r['members_s']:.2f} "
                         f"| {r['ratio']:.2f} ({r['ratio_of_fastest']:.2f}) |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="*", default=["sph-3d", "3d-50k"], choices=list(CASES),
                    help="rebuild cases (none: only the ensemble)")
    ap.add_argument("--backends", nargs="+", default=["numba", "kdtree", "jax-md"])
    ap.add_argument("--repeats", type=int, default=9, help="rebuilds timed (median; >= 7)")
    ap.add_argument("--ensemble", action="store_true", help="also time an ensemble")
    ap.add_argument("--ensemble-case", default="wheel-2d", choices=list(CASES))
    ap.add_argument("--ensemble-backends", nargs="+", default=["numba", "kdtree"])
    ap.add_argument("--members", type=int, default=4)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--warmup", type=int, default=200)
    ap.add_argument("--ensemble-repeats", type=int, default=3)
    ap.add_argument("--out", default="experiments/out/neighbour_rebuild.json")
    args = ap.parse_args()
    if args.repeats < 7:
        ap.error(f"--repeats={args.repeats}: time at least 7 rebuilds for a median")

    rows = []
    print(f"{'case':8} {'backend':8} {'fluid':>7} {'walls':>7} {'pairs':>9} "
          f"{'median ms':>10} {'fastest ms':>10}")
    for name in args.cases:
        for backend in args.backends:
            r = rebuild_row(name, backend, args.repeats)
            rows.append(r)
            print(f"{name:8} {backend:8} {r['fluid']:7d} {r['walls']:7d} {r['pairs']:9d} "
                  f"{r['median_ms']:10.1f} {r['fastest_ms']:10.1f}", flush=True)
    ens = []
    if args.ensemble:
        print(f"\nensemble {args.ensemble_case}: {args.members} members vs 1, "
              f"{args.steps} steps")
        for backend in args.ensemble_backends:
            r = ensemble_row(args.ensemble_case, backend, args.members, args.steps,
                             args.warmup, args.ensemble_repeats)
            ens.append(r)
            print(f"  {backend:8} one {r['one_member_s']:.2f} s  {args.members} members "
                  f"{r['members_s']:.2f} s  ratio {r['ratio']:.2f} (fastest "
                  f"{r['ratio_of_fastest']:.2f})  rebuilds {r['rebuilds']}", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rebuild": rows, "ensemble": ens,
                               "threads": {"numba": _numba_threads()}}, indent=2))
    print(f"wrote {out}")
    if rows or ens:
        print(f"wrote {write_result('neighbour_rebuild', table(rows, ens, args))}")


def _numba_threads():
    try:
        import numba
    except ImportError:
        return None
    return numba.get_num_threads()


if __name__ == "__main__":
    main()
