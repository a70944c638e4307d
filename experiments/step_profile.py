"""Where one step of the 3D SPlisHSPlasH-sized dam break goes: XLA's own trace of a compiled
chunk, op by op, and the two fixes the issue proposes measured against it.

    python experiments/step_profile.py                        # sph-3d-iisph-tol, after 150 steps
    python experiments/step_profile.py --case sph-3d --warmup 300 --top 30
    python experiments/step_profile.py --case wheel-2d --reverse      # jax.grad of a chunk

1. The chunk (``--steps`` steps of ``benchmark.py``'s case, float32) runs under
   ``jax.profiler.trace``; the Perfetto trace's per-op events are summed per step, and each
   op is named by the jaxpr primitive XLA kept for it (``op_name``).
2. The host rebuild alone (``_host_build``, numba) against the step's ``pure_callback`` op
   that wraps it: the most an XLA FFI handler (zero-copy rows, no Python) could save.
3. The pair passes with the particles in their current order and sorted by cell (a
   permutation of the state and rows, as a locality-sorted state would hold them): what
   sorting would save at this size.

``--reverse``: the same trace of ``jax.grad`` of the chunk's mean kinetic energy w.r.t. every
``Params`` field (``checkpoint=True``, as a fit differentiates), against the forward chunk,
op by op (parts 2 and 3 are skipped). Writes ``docs/results/step_profile.md`` (with
``--reverse``: ``step_profile_reverse.md``).
"""
from __future__ import annotations

import argparse
import collections
import dataclasses
import glob
import gzip
import json
import re
import shutil
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxsph
from jaxsph.core import physics
from jaxsph.core.pairs import build_pairs
from jaxsph.run.rollout import compiled_rollout
from benchmark import CASES
from common import stamp, timed, write_result


def trace_chunk(compiled, args, repeats, steps):
    """{op name: (ms per step, calls per step, jaxpr op_name)} of the compiled chunk."""
    folder = tempfile.mkdtemp(prefix="jaxsph-trace-")
    try:
        with jax.profiler.trace(folder, create_perfetto_trace=True):
            for _ in range(repeats):
                jax.block_until_ready(compiled(*args))
        path = glob.glob(f"{folder}/**/perfetto_trace.json.gz", recursive=True)[0]
        data = json.load(gzip.open(path))
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    events = data["traceEvents"] if isinstance(data, dict) else data
    total, count = collections.Counter(), collections.Counter()
    for e in events:
        if e.get("ph") == "X":
            total[e["name"]] += e["dur"]
            count[e["name"]] += 1
    hlo = compiled.as_text()
    out = {}
    for name, us in total.items():
        m = re.search(r"^\s*(?:ROOT )?%?" + re.escape(name) + r" = [^\n]*", hlo, re.M)
        if m is None:
            continue  # not an op of the program (the runtime's own spans)
        op = re.findall(r'op_name="([^"]+)"', m.group(0))
        what = op[0].replace("jit(run)/while/body/closed_call/", "") if op else ""
        out[name] = (us / 1e3 / repeats / steps, count[name] / repeats / steps, what)
    return out


def sorted_by_cell(case, state, nbrs):
    """The state's fluid and the merged rows renumbered so the fluid is in cell order."""
    n, h = case.n_fluid, case.config.support_radius
    x = np.asarray(state.fluid.x)
    cell = np.floor((x - x.min(0)) / h).astype(np.int64)
    key = (cell[:, 0] * 4096 + cell[:, 1]) * 4096 + (cell[:, 2] if x.shape[1] == 3 else 0)
    perm = np.argsort(key, kind="stable")
    inv = np.empty_like(perm)
    inv[perm] = np.arange(n)
    rows = np.asarray(nbrs.merged)[perm]
    rows = np.where(rows < n, inv[np.minimum(rows, n - 1)], rows)
    fluid = dataclasses.replace(state.fluid, x=state.fluid.x[perm], v=state.fluid.v[perm],
                                rho=state.fluid.rho[perm], p=state.fluid.p[perm])
    return (dataclasses.replace(state, fluid=fluid),
            dataclasses.replace(nbrs, merged=jnp.asarray(rows, jnp.int32)))


def pair_passes(case, state, nbrs, repeats):
    """ms of the per-step pruning, the pairs and one pressure-force + divergence pass."""
    nsys, cfg, params = case.neighbour_system, case.config, case.params
    xw = jnp.zeros((0, cfg.dim), state.fluid.x.dtype)
    prune = jax.jit(lambda nb, xf, xb: nsys.within_support(nb, xf, xb, x_moving=xw)[0])
    rows = prune(nbrs, state.fluid.x, state.boundary.x)
    mass = params.rest_density * cfg.particle_volume
    weights = physics.sender_weights(case.n_fluid, mass, state.boundary.volume,
                                     params.rest_density)

    @jax.jit
    def pairs_of(xf, xb, rows):
        return build_pairs(nbrs, xf, xb, weights, cfg.kernel, cfg.support_radius, cfg.dim,
                           rows=rows)

    pairs = pairs_of(state.fluid.x, state.boundary.x, rows)

    @jax.jit
    def passes(pairs, p, rho, v):
        a = physics.pressure_acceleration(pairs, p, rho, cfg.boundary_pressure)
        return a, physics.velocity_divergence_rate(pairs, v, jnp.zeros_like(p))

    t_prune = timed(prune, nbrs, state.fluid.x, state.boundary.x, repeats=repeats)[0]
    t_pairs = timed(pairs_of, state.fluid.x, state.boundary.x, rows, repeats=repeats)[0]
    t_pass = timed(passes, pairs, state.fluid.p, state.fluid.rho, state.fluid.v,
                   repeats=repeats)[0]
    return 1e3 * t_prune, 1e3 * t_pairs, 1e3 * t_pass


def reverse_profile(case, state, nbrs, args):
    """The trace of one reverse-mode chunk beside the forward one: the docs' table."""
    params = case.params

    def energy(p):
        _, obs = jaxsph.rollout(case, p, n_steps=args.steps, state=state, neighbours=nbrs,
                                checkpoint=True)
        return jnp.mean(obs.kinetic_energy)

    def forward(p):
        _, obs = jaxsph.rollout(case, p, n_steps=args.steps, state=state, neighbours=nbrs,
                                checkpoint=False)
        return jnp.mean(obs.kinetic_energy)

    rows = {}
    for mode, fn in (("forward", forward), ("reverse", jax.grad(energy))):
        compiled = jax.jit(fn).lower(params).compile()
        jax.block_until_ready(compiled(params))
        t0 = time.perf_counter()
        for _ in range(args.repeats):
            jax.block_until_ready(compiled(params))
        ms = 1e3 * (time.perf_counter() - t0) / args.repeats / args.steps
        rows[mode] = (ms, trace_chunk(compiled, (params,), args.repeats, args.steps))
    (fwd_ms, _), (rev_ms, ops) = rows["forward"], rows["reverse"]
    by_kind = collections.Counter()
    for _, (ms, _, what) in ops.items():
        by_kind[what.split("/")[-1] or "(unnamed)"] += ms
    top = sorted(ops.items(), key=lambda kv: -kv[1][0])[:args.top]
    print(f"{args.case}: forward {fwd_ms:.2f} ms/step, reverse {rev_ms:.2f} ms/step "
          f"({rev_ms / fwd_ms:.2f}×)")
    for kind, ms in by_kind.most_common(12):
        print(f"  {ms:7.2f} ms  {kind}")
    lines = [f"`{args.case}` ({case.n_fluid} fluid particles, float32, 2 CPU cores) after "
             f"{args.warmup} steps, chunks of {args.steps} steps: forward **{fwd_ms:.1f} ms per "
             f"step**, `jax.grad` of the mean kinetic energy w.r.t. every parameter "
             f"(`checkpoint=True`) **{rev_ms:.1f} ms per step = {rev_ms / fwd_ms:.2f}×** "
             f"(medians of {args.repeats}; {stamp()}). The reverse chunk's time by the jaxpr "
             "primitive XLA kept for each op, then its costliest ops:", "",
             "| ms per step | primitive |", "| ---: | --- |"]
    lines += [f"| {ms:.2f} | `{kind}` |" for kind, ms in by_kind.most_common(10)]
    lines += ["", "| ms per step | calls per step | op | what |", "| ---: | ---: | --- | --- |"]
    lines += [f"| {ms:.2f} | {calls:.1f} | `{name}` | `{what}` |"
              for name, (ms, calls, what) in top]
    print(f"wrote {write_result('step_profile_reverse', chr(10).join(lines))}")


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", default="sph-3d-iisph-tol", choices=list(CASES))
    ap.add_argument("--warmup", type=int, default=150, help="steps before the profile")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--top", type=int, default=15, help="ops in the table")
    ap.add_argument("--reverse", action="store_true", help="profile jax.grad of the chunk")
    args = ap.parse_args()
    spec = dict(CASES[args.case])
    builder = spec.pop("builder")
    spec.pop("warmup", None)
    case = getattr(jaxsph, builder)(dtype=jnp.float32, **spec)
    state, _, nbrs = jaxsph.rollout(case, n_steps=args.warmup, checkpoint=False,
                                    return_neighbours=True)
    if args.reverse:
        return reverse_profile(case, state, nbrs, args)
    fn = compiled_rollout(case.config, case.neighbour_system, args.steps)
    compiled = fn.lower(state, nbrs, case.params).compile()
    run = (state, nbrs, case.params)
    _, _, obs = jax.block_until_ready(compiled(*run))
    t0 = time.perf_counter()
    for _ in range(args.repeats):
        jax.block_until_ready(compiled(*run))
    step_ms = 1e3 * (time.perf_counter() - t0) / args.repeats / args.steps
    ops = trace_chunk(compiled, run, args.repeats, args.steps)
    traced = sum(ms for ms, _, _ in ops.values())
    rebuilds = float(np.mean(np.asarray(obs.neighbour_rebuilt)))
    iterations = float(np.mean(np.asarray(obs.iterations)))

    nsys = case.neighbour_system
    xl = np.asarray(nsys.listed_positions(state.fluid.x, None))
    xb = np.asarray(nsys.shift(state.boundary.x))
    caps = nbrs.capacities
    walls = np.empty((nsys.n_fluid, caps.walls), np.int32)
    merged = np.empty((nsys.n_fluid, caps.merged), np.int32)
    host = 1e3 * timed(lambda: nsys._host_build(xl, xb, walls, merged),
                       repeats=args.repeats)[0]
    callback = sum(ms for _, (ms, _, what) in ops.items() if what.endswith("pure_callback"))

    plain = pair_passes(case, state, nbrs, args.repeats)
    ordered = pair_passes(case, *sorted_by_cell(case, state, nbrs), args.repeats)

    top = sorted(ops.items(), key=lambda kv: -kv[1][0])[:args.top]
    print(f"{args.case}: {case.n_fluid} fluid, {case.n_boundary} wall samples, step "
          f"{step_ms:.2f} ms ({traced:.2f} ms in the traced ops), rebuilt {rebuilds:.0%} of "
          f"the steps, {iterations:.2f} iterations")
    for name, (ms, calls, what) in top:
        print(f"  {ms:7.3f} ms  ×{calls:4.1f}  {name:28s} {what}")
    print(f"host rebuild {host:.2f} ms, its pure_callback op {callback / max(rebuilds, 1e-9):.2f} "
          f"ms per rebuild; pruning, pairs, one force + divergence pass: "
          f"{'/'.join(f'{t:.2f}' for t in plain)} ms in the run's order, "
          f"{'/'.join(f'{t:.2f}' for t in ordered)} ms sorted by cell")
    lines = [f"`{args.case}` ({case.n_fluid} fluid particles, {case.n_boundary} wall samples, "
             f"float32, 2 CPU cores) after {args.warmup} steps: **{step_ms:.1f} ms per step** "
             f"(medians of {args.repeats} chunks of {args.steps} steps; the list was rebuilt at "
             f"{rebuilds:.0%} of them; {iterations:.2f} pressure iterations per step). XLA's "
             f"trace, the {args.top} costliest ops ({traced:.1f} ms per step summed over the "
             f"traced ops, a `cond` counting the ops inside it again; {stamp()}):", "",
             "| ms per step | calls per step | op | what (the jaxpr primitive) |",
             "| ---: | ---: | --- | --- |"]
    for name, (ms, calls, what) in top:
        lines.append(f"| {ms:.2f} | {calls:.1f} | `{name}` | `{what}` |")
    lines += ["", f"The rebuild: numba's host search alone {host:.2f} ms, the step's "
              f"`pure_callback` op {callback / max(rebuilds, 1e-9):.2f} ms per rebuild, so "
              "an FFI handler could save at most their difference per rebuild. "
              "Sorting the particles by cell: pruning / pairs / one pressure force and "
              f"divergence {' / '.join(f'{t:.2f}' for t in plain)} ms in the run's order, "
              f"{' / '.join(f'{t:.2f}' for t in ordered)} ms sorted."]
    print(f"wrote {write_result('step_profile', chr(10).join(lines))}")


if __name__ == "__main__":
    main()
