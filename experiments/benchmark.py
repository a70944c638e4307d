"""Throughput of the dam break and the waterwheel, one table: compile time, ms/step, steps
per simulated second, wall seconds per simulated second, particle-steps/s, neighbour share,
distance to a measured roofline, peak RSS, peak device memory, density error.

    python experiments/benchmark.py                # all cases but the GPU sizes, float32
    python experiments/benchmark.py --cases jaxsph-db sph-3d --repeats 5 --steps 50
    python experiments/benchmark.py --platform gpu --cases 3d-100k 3d-1m --steps 10
        # on a GPU (neighbour backend jax-cells by default there); experiments/gpu_benchmark.sh

Each case: build, compile one chunk (timed), advance ``--warmup`` steps so the flow is
moving (neighbour rebuilds happen; the waterwheel: 600 steps, until the surge drives the
wheel), then time ``--repeats`` chunks of ``--steps`` steps and
report medians. The neighbour share is 1 − (wall time of the same chunk with the neighbour
update switched off) / (wall time with it), measured back to back, plus the per-step pruning
of the rows to pairs within H. The roofline is (passes per step) × (one fused density pass
over the same rows, timed alone) + pruning + amortised rebuilds: what the step would cost if
every pass were as cheap as the cheapest one. For jaxsph-db the table also gives JAX-SPH's
wall time per simulated second measured earlier on this machine kind (issue 6).

Writes experiments/out/benchmark.json; ``--table`` also the table the docs include,
docs/results/benchmark.md and, with a peer's case among them, the targets against the
peers, benchmark_peers.md (``--table NAME``: NAME.md and NAME_peers.md; opt-in, since threads.py and
gpu_benchmark.sh run this script for their own numbers). ``--compare-skin 0`` runs every
case a second time at that skin and adds its ms/step, wall s per simulated s and neighbour
share as a last column (its rows follow the others in the JSON, marked "compare_skin").
Side by side (``--peer SCRIPT``, issue 27): each 3D case of ``PEER_TOLERANCE`` then also runs
its first ``--peer-sim-s`` simulated seconds whole (compiled beforehand) in turn with
SPlisHSPlasH through SCRIPT (``shared/peers/splishsplash.sh``, which says how its binary is
built; ``SPH_BIN`` points at it) at the matched ``maxError``, PCISPH and DFSPH, ``--repeats``
rounds; ``--table`` then also writes NAME_side_by_side.md. The docs' tables (~25 min on a
quiet 2-core machine, the peer's binary built):

    python experiments/benchmark.py --cases jaxsph-db 2d-5k sph-3d sph-3d-iisph sph-3d-tol \\
        sph-3d-iisph-tol wheel-2d 2d-50k 3d-50k --repeats 3 --steps 20 --warmup 100 \\
        --compare-skin 0 --peer ../shared/peers/splishsplash.sh --table
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxsph
from jaxsph.core.rigid import moving_positions
from jaxsph.run.rollout import compiled_rollout
from jaxsph.core.step import make_step

from common import timed, write_result
from peers import DEFAULT_BIN, run_splishsplash

# name → builder keyword arguments (+ 'builder', optional 'warmup' steps); float32 always.
CASES = {
    "2d-5k": dict(builder="dambreak", dim=2, dx=0.02),               # 5 000 fluid, a = 1 m
    # JAX-SPH's own 2D dam break: block 2 × 1 (H = 1) in a 5.366 × 2 tank, dx = 0.02, g = 1
    "jaxsph-db": dict(builder="dambreak", dim=2, dx=0.02, width=2.0, height=1.0,
                      tank_length=5.366, tank_height=2.0, gravity=1.0),
    "2d-50k": dict(builder="dambreak", dim=2, dx=1 / 158),           # 49 928 fluid
    "3d-7k": dict(builder="dambreak", dim=3, dx=1 / 15),             # 6 750 fluid
    # SPlisHSPlasH's DamBreakModel size: a 19³ = 6 859 particle block, dx = 0.05 m
    "sph-3d": dict(builder="dambreak", dim=3, dx=0.05, width=0.95, height=0.95, depth=0.95,
                   tank_length=4.0, tank_height=1.5),
    # the same, forward-only: iterate until the mean density error is below 1 % (as
    # PCISPH's maxError 0.01), at most 10 iterations
    "sph-3d-tol": dict(builder="dambreak", dim=3, dx=0.05, width=0.95, height=0.95,
                       depth=0.95, tank_length=4.0, tank_height=1.5, tolerance=0.01),
    # the same with IISPH (warm-started): 5 fixed iterations read the 0.07 % of iterative
    # SESPH's 10 (differentiable); with a tolerance of 1 % (cap 10, forward only)
    "sph-3d-iisph": dict(builder="dambreak", dim=3, dx=0.05, width=0.95, height=0.95,
                         depth=0.95, tank_length=4.0, tank_height=1.5, solver="iisph",
                         iterations=5),
    "sph-3d-iisph-tol": dict(builder="dambreak", dim=3, dx=0.05, width=0.95, height=0.95,
                             depth=0.95, tank_length=4.0, tank_height=1.5, solver="iisph",
                             tolerance=0.01),
    "3d-50k": dict(builder="dambreak", dim=3, dx=1 / 29),            # 48 778 fluid
    # the default waterwheel (README main job); warmed up until the surge drives the wheel
    "wheel-2d": dict(builder="waterwheel", dim=2, dx=0.02, warmup=600),
    # GPU sizes (issue 13): 3D dam breaks of ≈ 100k and ≈ 1M fluid particles (column 1 × 2 ×
    # 1 m); the 1M build exceeds the size guard's CPU memory estimate on small hosts: forced
    "3d-100k": dict(builder="dambreak", dim=3, dx=1 / 37),          # 101 306 fluid
    "3d-1m": dict(builder="dambreak", dim=3, dx=1 / 79, force=True),  # 986 078 fluid
}
#: What the docs' table calls each case.
LABELS = {"2d-5k": "2D dam break, dx = 0.02 m",
          "jaxsph-db": "JAX-SPH's dam break (2 × 1 in 5.366 × 2, g = 1)",
          "2d-50k": "2D, dx = 1/158 m", "3d-7k": "3D dam break, dx = 1/15 m",
          "sph-3d": "SPlisHSPlasH's size (19³ block, dx = 0.05 m)",
          "sph-3d-tol": "the same, `--tolerance 0.01` (forward only)",
          "sph-3d-iisph": "the same, `--solver iisph --iterations 5`",
          "sph-3d-iisph-tol": "the same, `--solver iisph --tolerance 0.01` (forward only)",
          "3d-50k": "3D, dx = 1/29 m", "wheel-2d": "waterwheel 2D (main job)",
          "3d-100k": "3D, dx = 1/37 m", "3d-1m": "3D, dx = 1/79 m"}
#: Cases left out of the default set (all cases): sized for a GPU.
GPU_CASES = ("3d-100k", "3d-1m")
#: Peers' numbers measured earlier on this machine kind (issue 6): wall seconds per simulated
#: second. The 3D cases are measured side by side instead with ``--peer`` (PEER_TOLERANCE).
PEERS = {"jaxsph-db": ("JAX-SPH", 123.0)}
#: Issue 27's targets against the peers: case → (what is asked, the least speed-up over the
#: peer's wall time per simulated second that meets it).
TARGETS = {"jaxsph-db": ("JAX-SPH's 2D dam break: ≥ 100× lower wall per unit t·√(g/H) than "
                         "its {peer_wall:g} s", 100.0)}
#: The 3D cases run side by side with SPlisHSPlasH (``--peer``): case → (the peer's
#: density-error tolerance maxError in %, the method the target names, what is asked).
PEER_TOLERANCE = {
    "sph-3d": (0.1, "pcisph", "10 fixed iterations (differentiable) ≤ PCISPH at maxError 0.1"),
    "sph-3d-iisph": (0.1, "pcisph", "IISPH, 5 fixed iterations (differentiable) ≤ PCISPH at "
                     "maxError 0.1"),
    "sph-3d-tol": (1.0, "dfsph", "tolerance 1 % (forward only) ≤ DFSPH at maxError 1.0"),
    "sph-3d-iisph-tol": (1.0, "dfsph", "IISPH, tolerance 1 % (forward only) ≤ DFSPH at "
                         "maxError 1.0"),
}
#: Issue 6's bound on the neighbour share at ~50k particles.
NEIGHBOUR_SHARE_50K = 0.25


def _chunk_without_neighbour_update(case, steps):
    step = make_step(case.config, case.neighbour_system, update_neighbours=False)

    def run(state, nbrs, params):
        def body(s, _):
            s, _, obs = step(s, nbrs, params)
            return s, obs.kinetic_energy
        return jax.lax.scan(body, state, None, length=steps)

    return run


def roofline_pass(case, nbrs, state, repeats):
    """Seconds of one fused gather-and-reduce pass over this step's rows: gather a vector per
    neighbour and contract it with a precomputed (N, K, D) weight, Σ_j g_ij · v_j — what each
    pressure iteration does twice (predicted density, pressure acceleration), with nothing
    else. The yardstick for the step's ~3 + 2·iterations passes."""
    nsys, cfg = case.neighbour_system, case.config
    rows, _ = jax.jit(lambda nb, xf, xb, xw: nsys.within_support(nb, xf, xb, x_moving=xw))(
        nbrs, state.fluid.x, state.boundary.x, moving_positions(state))
    n_all = nsys.n_total + 1
    v = jnp.ones((n_all, cfg.dim), state.fluid.x.dtype)
    g = jnp.ones(rows.shape + (cfg.dim,), state.fluid.x.dtype)

    @jax.jit
    def gather_reduce(v, g, rows):
        return jnp.einsum("nkd,nkd->n", g, v[rows])

    t, _ = timed(gather_reduce, v, g, rows, repeats=repeats)
    return t, rows.shape[1]


def device_peak_bytes():
    """Peak bytes in use on the default device (``memory_stats``), or None where the
    platform does not report it (CPUs)."""
    stats = jax.devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use")


def select_platform(platform):
    """Make ``platform`` ('cpu', 'gpu'; None: JAX's default) the default device, or exit
    with a message saying why not."""
    if platform is None:
        return
    try:
        devices = jax.devices(platform)
    except RuntimeError as e:
        devices, why = [], str(e)
    else:
        why = "no devices"
    if not devices:
        raise SystemExit(f"--platform {platform}: JAX finds no {platform.upper()} ({why}); "
                         "install a matching jaxlib plugin (GPU: pip install "
                         "\"jax[cuda12]==<your jax version>\") or choose --platform cpu")
    jax.config.update("jax_default_device", devices[0])


def bench(name, steps, repeats, warmup, skin=None, backend="auto", peer=None):
    spec = dict(CASES[name])
    builder = spec.pop("builder")
    warmup = spec.pop("warmup", warmup)
    case = getattr(jaxsph, builder)(dtype=jnp.float32, neighbour_backend=backend, **spec,
                                    **({} if skin is None else {"skin": skin * spec["dx"]}))
    params, nsys = case.params, case.neighbour_system
    fn = compiled_rollout(case.config, nsys, steps)
    t0 = time.perf_counter()
    compiled = fn.lower(case.state, case.neighbours, params).compile()
    compile_s = time.perf_counter() - t0
    # warm up into a moving flow (an eager rollout grows the list if it overflows, and
    # returns the grown one)
    if warmup:
        state, _, nbrs = jaxsph.rollout(case, params, n_steps=warmup, state=case.state,
                                        checkpoint=False, return_neighbours=True)
    else:  # --warmup 0: time from the start state
        state, nbrs = case.state, case.neighbours
    # the timed chunk itself may need more room than the warm-up did (a compressed flow,
    # or skin 0, whose rows have no slack): grow as a run would, from the chunk's start
    nbrs = jaxsph.rollout(case, params, n_steps=steps, state=state, neighbours=nbrs,
                          checkpoint=False, return_neighbours=True)[2]
    if nbrs.capacities != case.neighbours.capacities:
        compiled = fn.lower(state, nbrs, params).compile()  # the list grew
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
    update = jax.jit(lambda xf, xb, xw, nb: nsys.update(nb, xf, xb, x_moving=xw))
    # a reference far away forces a rebuild at the next update (any backend)
    far = dataclasses.replace(nbrs, reference_position=nbrs.reference_position + 1e3)
    t_rebuild, _ = timed(update, state.fluid.x, state.boundary.x, moving_positions(state), far,
                         repeats=repeats)
    prune = jax.jit(lambda nb, xf, xb, xw: nsys.within_support(nb, xf, xb, x_moving=xw)[0])
    t_prune, _ = timed(prune, nbrs, state.fluid.x, state.boundary.x, moving_positions(state),
                       repeats=repeats)
    # neighbour work = list updates and rebuilds (the step minus the same step with the
    # update switched off) + the per-step pruning to pairs within H
    nb_share = max(0.0, 1.0 - wall_frozen / wall) + t_prune * steps / wall
    t_pass, k_h = roofline_pass(case, nbrs, state, repeats)
    iterations = case.config.solver.iterations if hasattr(case.config.solver, "iterations") else 1
    passes = 3 + 2 * iterations  # pairs + density + viscosity, then 2 per pressure iteration
    roofline_ms = 1e3 * (passes * t_pass + t_prune + rebuilds / steps * t_rebuild)
    ms = 1e3 * wall / steps
    steps_per_s = 1.0 / case.config.dt
    row = {
        "case": name, "backend": case.config.neighbour_backend, "skin_dx": case.config.skin / case.config.dx, "dim": case.config.dim,
        "fluid": case.n_fluid, "boundary": case.n_boundary + nsys.n_moving,
        "wheel_samples": nsys.n_moving, "dx_m": case.config.dx, "dt_s": case.config.dt,
        "iterations": iterations,
        "iterations_used": float(np.mean(np.asarray(obs.iterations))), "steps": steps, "compile_s": compile_s, "ms_per_step": ms,
        "steps_per_sim_s": steps_per_s, "wall_per_sim_s": ms * steps_per_s / 1e3,
        "particle_steps_per_s": case.n_fluid * steps / wall,
        "rebuilds_per_100_steps": 100 * rebuilds / steps, "rebuild_ms": 1e3 * t_rebuild,
        "prune_ms": 1e3 * t_prune, "neighbour_share": nb_share,
        "pass_ms": 1e3 * t_pass, "passes": passes, "roofline_ms_per_step": roofline_ms,
        "x_roofline": ms / roofline_ms,
        "density_error_mean": float(np.mean(np.asarray(obs.density_error_mean))),
        "list_capacity": int(nbrs.capacities.merged), "support_capacity": int(k_h),
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
        "platform": jax.devices()[0].platform, "device": str(jax.devices()[0].device_kind),
        "device_peak_gb": None if device_peak_bytes() is None else device_peak_bytes() / 1e9,
    }
    if name in PEERS:
        peer_name, peer_wall = PEERS[name]
        row.update(peer=peer_name, peer_wall_per_sim_s=peer_wall,
                   speedup_vs_peer=peer_wall / row["wall_per_sim_s"])
    if peer is not None and name in PEER_TOLERANCE:
        row["side_by_side"] = side_by_side(name, case, params, peer["script"], peer["methods"],
                                           peer["sim_s"], repeats)
    return row


def side_by_side(name, case, params, script, methods, sim_s, repeats):
    """Our dam break over its first ``sim_s`` simulated seconds (compiled beforehand: the
    compile is left out, as the peer's start-up is) and SPlisHSPlasH's, in turn, ``repeats``
    rounds, after one untimed run of each (compile; the peer's boundary-sample cache).

    Returns the medians: ours (wall s per simulated s, mean density error and iterations
    over the steps) and, per peer method, its time steps' wall per simulated s
    (``simstep_per_sim_s``, the comparison) and its whole process's (``wall_per_sim_s``),
    with the ratio peer/ours (> 1: jaxsph faster)."""
    max_error = PEER_TOLERANCE[name][0]
    n = int(round(sim_s / case.config.dt))
    # the first run compiles and grows the list if it must; later runs start with the grown
    # capacities (its first step rebuilds the rows: the particles moved since)
    _, _, nbrs = jaxsph.rollout(case, params, n_steps=n, checkpoint=False,
                                return_neighbours=True)
    for m in methods:
        run_splishsplash(script, m, max_error, sim_s)
    ours, theirs = [], {m: [] for m in methods}
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, obs = jaxsph.rollout(case, params, n_steps=n, neighbours=nbrs, checkpoint=False)
        jax.block_until_ready(state)
        ours.append(time.perf_counter() - t0)
        for m in methods:
            theirs[m].append(run_splishsplash(script, m, max_error, sim_s))
    simulated = n * case.config.dt
    out = {"sim_s": simulated, "peer_max_error_percent": max_error,
           "whole_flow_per_sim_s": statistics.median(ours) / simulated,
           "whole_flow_runs_s": ours,
           "whole_flow_density_error": float(np.mean(np.asarray(obs.density_error_mean))),
           "whole_flow_iterations": float(np.mean(np.asarray(obs.iterations))), "peers": {}}
    for m, runs in theirs.items():
        step_s = statistics.median(r["simstep_per_sim_s"] for r in runs)
        out["peers"][m] = {
            "simstep_per_sim_s": step_s,
            "wall_per_sim_s": statistics.median(r["wall_per_sim_s"] for r in runs),
            "avg_dt_ms": statistics.median(r["avg_dt_ms"] for r in runs),
            "steps": statistics.median(r["steps"] for r in runs),
            "runs_simstep_per_sim_s": [r["simstep_per_sim_s"] for r in runs],
            "ratio": step_s / out["whole_flow_per_sim_s"]}
    return out


def side_by_side_table(rows, args) -> str:
    """The docs' 3D table against SPlisHSPlasH, measured in this run (``--peer``)."""
    methods = args.peer_methods
    skin = 0.5 if args.skin is None else args.skin
    lines = [f"3D dam break, 19³ = 6 859 fluid particles, float32 (both), 2 CPU threads (both), "
             f"jaxsph's skin {skin:g} dx, the first {args.peer_sim_s:g} s of the flow; medians of {args.repeats} rounds, "
             "jaxsph and SPlisHSPlasH 2.16 in turn in one process "
             "(`shared/peers/splishsplash.sh`, Akinci boundaries on both sides). Wall seconds "
             "per simulated second; the peers' time steps alone (their whole process, start-up "
             "and boundary sampling included, in brackets); ours without the compile. Ratio: "
             "peer ÷ jaxsph (> 1: jaxsph faster).", "",
             "| case | jaxsph | its density error, iterations per step | maxError | "
             + " | ".join(f"SPlisHSPlasH {m.upper()}" for m in methods) + " | target | |",
             "| --- | ---: | ---: | ---: |" + " ---: |" * len(methods) + " --- | --- |"]
    for r in rows:
        sb = r.get("side_by_side")
        if not sb:
            continue
        _, target_method, target = PEER_TOLERANCE[r["case"]]
        cells = []
        for m in methods:
            p = sb["peers"][m]
            cells.append(f"{p['simstep_per_sim_s']:.3g} ({p['wall_per_sim_s']:.3g}); "
                         f"ratio {p['ratio']:.2f}")
        ratio = sb["peers"].get(target_method, {}).get("ratio")
        met = ("met" if ratio is not None and ratio >= 1 else "not met: "
               f"{1 / ratio:.2f}× {target_method.upper()}'s" if ratio else "peer not run")
        lines.append(f"| {LABELS.get(r['case'], r['case'])} | {sb['whole_flow_per_sim_s']:.3g} "
                     f"| {sb['whole_flow_density_error']:.3%}, "
                     f"{sb['whole_flow_iterations']:.2f} | {sb['peer_max_error_percent']:g} % | "
                     + " | ".join(cells) + f" | {target} | {met} |")
    return "\n".join(lines)


def grouped(n: int) -> str:
    """An integer with its thousands apart: 49 928."""
    return f"{n:,}".replace(",", " ")


def table(rows, args, compared=None) -> str:
    """The docs' table: a row per case; ``compared`` {case: row} at ``--compare-skin``."""
    r0 = rows[0]
    skin = 0.5 if args.skin is None else args.skin
    lines = [f"{r0['platform']} ({r0['device']}), float32, neighbour backend {r0['backend']}, "
             f"skin {skin:g} dx; medians of {args.repeats} chunks of {args.steps} steps after a "
             f"{args.warmup}-step warm-up (the waterwheel: {CASES['wheel-2d']['warmup']}), one "
             "process for the whole table (peak RSS cumulative):", "",
             "| case | fluid | boundary | compile | ms/step | steps per sim. s | wall s per sim. s "
             "| particle-steps/s | neighbour share | × roofline | peak RSS | density error |"
             + (f" skin {args.compare_skin:g}: ms/step, wall s per sim. s, share |"
                if compared else ""),
             "| --- |" + " ---: |" * (11 + bool(compared))]
    for r in rows:
        wall = f"{r['wall_per_sim_s']:.3g}"
        if "peer" in r:
            wall = f"**{wall}**"
        boundary = (f"{grouped(r['boundary'] - r['wheel_samples'])} + "
                    f"{grouped(r['wheel_samples'])}" if r["wheel_samples"]
                    else grouped(r["boundary"]))
        line = (f"| {LABELS.get(r['case'], r['case'])} | {grouped(r['fluid'])} | {boundary} "
                f"| {r['compile_s']:.1f} s | {r['ms_per_step']:.3g} "
                f"| {grouped(round(r['steps_per_sim_s']))} | {wall} "
                f"| {r['particle_steps_per_s']:.2g} | {r['neighbour_share']:.0%} "
                f"| {r['x_roofline']:.2f} | {r['peak_rss_gb']:.1f} GB "
                f"| {r['density_error_mean']:.2%} |")
        if compared:
            c = compared.get(r["case"])
            line += (f" {c['ms_per_step']:.3g}, {c['wall_per_sim_s']:.3g}, "
                     f"{c['neighbour_share']:.0%} |" if c else " |")
        lines.append(line)
    return "\n".join(lines)


def _measured(r) -> str:
    ratio = r["speedup_vs_peer"]
    how = f"{ratio:.3g}× lower" if ratio >= 1 else f"{1 / ratio:.3g}× the peer's"
    return f"{r['wall_per_sim_s']:.3g} s ({how})"


def peers_table(rows, compared=None) -> str:
    """The docs' table against the peers: each peer case's target, what this run measured
    (and at ``--compare-skin``) and whether it is met; then the neighbour share at 50k."""
    lines = ["| target | measured | |", "| --- | --- | --- |"]
    for r in rows:
        if r["case"] not in TARGETS:
            continue
        text, least = TARGETS[r["case"]]
        target = text.format(peer=r["peer"], peer_wall=r["peer_wall_per_sim_s"],
                             double=2 * r["peer_wall_per_sim_s"])
        c = (compared or {}).get(r["case"])
        measured = _measured(r)
        if c is not None:
            measured += f"; skin {c['skin_dx']:g}: {_measured(c)}"
        met = ("met" if r["speedup_vs_peer"] >= least else
               f"met with skin {c['skin_dx']:g}" if c is not None and
               c["speedup_vs_peer"] >= least else "not met")
        lines.append(f"| {target} | {measured} | {met} |")
    big = [r for r in rows if r["case"] in ("2d-50k", "3d-50k")]
    if big:
        shares = ", ".join(f"{r['neighbour_share']:.0%} ({r['dim']}D)" for r in big)
        small = [(compared or {}).get(r["case"]) for r in big]
        measured = f"{shares} at skin {big[0]['skin_dx']:g} dx"
        if all(small):
            measured += "; skin {:g}: ".format(small[0]["skin_dx"]) + ", ".join(
                f"{c['neighbour_share']:.0%}" for c in small)
        met = ("met" if all(r["neighbour_share"] <= NEIGHBOUR_SHARE_50K for r in big) else
               "met with skin {:g} only".format(small[0]["skin_dx"]) if all(small) and all(
                   c["neighbour_share"] <= NEIGHBOUR_SHARE_50K for c in small) else "not met")
        lines.append(f"| neighbour share ≤ {NEIGHBOUR_SHARE_50K:.0%} at 50k | {measured} "
                     f"| {met} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", choices=list(CASES),
                    default=[c for c in CASES if c not in GPU_CASES],
                    help=f"default: all but the GPU sizes {', '.join(GPU_CASES)}")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=150)
    ap.add_argument("--skin", type=float, default=None, help="neighbour skin in units of dx")
    ap.add_argument("--backend", default=None,
                    help="neighbour backend (default: auto; jax-cells with --platform gpu)")
    ap.add_argument("--platform", choices=("cpu", "gpu"), default=None,
                    help="device to run on (default: JAX's default); gpu fails unless JAX "
                         "finds one")
    ap.add_argument("--compare-skin", type=float, default=None,
                    help="also run every case at this skin (units of dx): a last column")
    ap.add_argument("--peer", default=None, metavar="SCRIPT",
                    help="run SPlisHSPlasH through SCRIPT (shared/peers/splishsplash.sh) in "
                         "turn with the 3D cases (" + ", ".join(PEER_TOLERANCE) + "), each "
                         "at its matched maxError: the side-by-side table")
    ap.add_argument("--peer-methods", nargs="+", default=["pcisph", "dfsph"],
                    choices=("wcsph", "pcisph", "iisph", "dfsph"))
    ap.add_argument("--peer-sim-s", type=float, default=1.0,
                    help="simulated seconds of each side-by-side run (default 1)")
    ap.add_argument("--out", default="experiments/out/benchmark.json")
    ap.add_argument("--table", nargs="?", const="benchmark", default=None, metavar="NAME",
                    help="write the docs' table docs/results/NAME.md (default NAME: benchmark)")
    args = ap.parse_args()
    if args.peer is not None:
        # before any case runs: a missing script or binary would end the run after ours
        if not Path(args.peer).is_file():
            ap.error(f"--peer {args.peer}: no such script (the project's is "
                     "../shared/peers/splishsplash.sh)")
        binary = os.environ.get("SPH_BIN", DEFAULT_BIN)
        if not os.access(binary, os.X_OK):
            ap.error(f"--peer: the SPlisHSPlasH binary {binary} is not there or not "
                     "executable: build it as the script's header says and point SPH_BIN "
                     "at it")
    select_platform(args.platform)
    if args.backend is None:
        args.backend = "jax-cells" if args.platform == "gpu" else "auto"
    rows = []
    print(f"jax {jax.__version__} on {jax.devices()[0].platform} "
          f"({jax.devices()[0].device_kind}), float32, "
          f"medians of {args.repeats} × {args.steps} steps, neighbour backend {args.backend}, "
          f"skin {0.5 if args.skin is None else args.skin}·dx")
    head = (f"{'case':9} {'fluid':>6} {'bound':>6} {'comp s':>6} {'ms/step':>7} {'step/s':>6} "
            f"{'wall/s':>7} {'p-step/s':>8} {'nbr':>4} {'×roof':>5} {'RSS GB':>6} {'ρ err':>6}"
            f"{'  dev GB' if args.platform == 'gpu' else ''}")
    print(head)
    for name in args.cases:
        r = bench(name, args.steps, args.repeats, args.warmup, args.skin, args.backend,
                  peer=None if args.peer is None else dict(
                      script=args.peer, methods=args.peer_methods, sim_s=args.peer_sim_s))
        rows.append(r)
        peer = (f"  ({r['peer']}: {r['peer_wall_per_sim_s']:g} s → {r['speedup_vs_peer']:.2f}×)"
                if "peer" in r else "")
        print(f"{r['case']:9} {r['fluid']:6d} {r['boundary']:6d} {r['compile_s']:6.1f} "
              f"{r['ms_per_step']:7.1f} {r['steps_per_sim_s']:6.0f} {r['wall_per_sim_s']:7.2f} "
              f"{r['particle_steps_per_s']:8.3g} {r['neighbour_share']:4.0%} "
              f"{r['x_roofline']:5.2f} {r['peak_rss_gb']:6.2f} {r['density_error_mean']:6.2%}"
              + ("" if args.platform != "gpu" or r["device_peak_gb"] is None
                 else f" {r['device_peak_gb']:7.2f}")
              + peer, flush=True)
        if "side_by_side" in r:
            sb = r["side_by_side"]
            print(f"{'':9} side by side, first {sb['sim_s']:.2f} s: jaxsph "
                  f"{sb['whole_flow_per_sim_s']:.2f} s per sim. s (ρ err "
                  f"{sb['whole_flow_density_error']:.3%}, {sb['whole_flow_iterations']:.2f} it); "
                  + "; ".join(f"{m} {p['simstep_per_sim_s']:.2f} (process {p['wall_per_sim_s']:.2f})"
                              f" → {p['ratio']:.2f}×" for m, p in sb["peers"].items())
                  + f" at maxError {sb['peer_max_error_percent']:g} %", flush=True)
    compared = {}
    if args.compare_skin is not None:
        for name in args.cases:
            r = compared[name] = bench(name, args.steps, args.repeats, args.warmup,
                                       args.compare_skin, args.backend)
            print(f"{name:9} skin {args.compare_skin:g}·dx: {r['ms_per_step']:7.1f} ms/step "
                  f"{r['wall_per_sim_s']:7.2f} wall s per sim. s, neighbour share "
                  f"{r['neighbour_share']:.0%}", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    extra = [{**r, "compare_skin": args.compare_skin} for r in compared.values()]
    Path(args.out).write_text(json.dumps(rows + extra, indent=2))
    print(f"wrote {args.out}")
    if args.table:
        print(f"wrote {write_result(args.table, table(rows, args, compared))}")
        if any(r["case"] in TARGETS for r in rows):
            print(f"wrote {write_result(args.table + '_peers', peers_table(rows, compared))}")
        if any("side_by_side" in r for r in rows):
            print(f"wrote {write_result(args.table + '_side_by_side', side_by_side_table(rows, args))}")


if __name__ == "__main__":
    main()
