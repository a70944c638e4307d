"""Where a shooting fit's time goes: the twin fit of (ν, k) on the default 2D waterwheel,
against one forward run of its reference.

    python experiments/fit_profile.py                     # ν* = 0.002, dx 0.04, 1 s, float64
    python experiments/fit_profile.py --viscosity 0.02 --top 40

Writes the reference with ``jaxsph.simulate`` (timed twice: the first run compiles, the
second is the forward run alone), then runs ``jaxsph.fit_reference`` from 3 ν*, 0.5 k* under
``cProfile`` and prints the fit's wall time as a multiple of (one forward run + its
compile), the issue's yardstick, with the cumulative time of the fit's phases: the
sensitivity run that sets the segment length, building the segments, the residual-and-
Jacobian evaluations (the first compiles), the XLA compiles among them, the rejected trial
steps. Writes
``docs/results/fit_profile.md``.
"""
from __future__ import annotations

import argparse
import cProfile
import dataclasses
import pstats
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # process-wide: scripts only, never the library

import jaxsph  # noqa: E402
from common import stamp, write_result  # noqa: E402

OUT = Path("experiments/out")

#: (label, file, function in the profile) of the fit's phases, in the order they run.
PHASES = [
    ("segment length (the sensitivity run, its compiles included)", "shooting.py",
     "default_segment_steps"),
    ("segments (start states, lists)", "shooting.py", "make_segments"),
    ("residual-and-Jacobian evaluations (jacfwd over the vmapped segments; the first one "
     "compiles)", "shooting.py", "evaluate"),
    ("of all the above: XLA compiles", "compiler.py", "backend_compile_and_load"),
]


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--viscosity", type=float, default=0.002, help="ν*, m²/s")
    ap.add_argument("--dx", type=float, default=0.04)
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--frame-every", type=int, default=10)
    ap.add_argument("--friction", type=float, default=10.0)
    ap.add_argument("--top", type=int, default=25, help="profile lines to print")
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    case = jaxsph.waterwheel(dim=2, dx=args.dx, viscosity=args.viscosity,
                             wheel=jaxsph.PaddleWheel(friction=args.friction),
                             chunk_length=args.frame_every)
    ref = OUT / f"fit_profile_reference_nu{args.viscosity:g}.h5"
    walls = []
    for _ in range(2):  # the first compiles, the second is the forward run alone
        t0 = time.perf_counter()
        jaxsph.simulate(case, t_end=args.t_end, out=ref, frame_every=args.frame_every,
                        progress=False, overwrite=True)
        walls.append(time.perf_counter() - t0)
    forward, first = walls[1], walls[0]
    steps = int(jaxsph.read_trajectory(ref).steps[-1])
    print(f"{case.n_fluid} fluid, {steps} steps: reference run {first:.1f} s with its compile, "
          f"{forward:.1f} s alone", flush=True)
    names = ("viscosity", "stiffness")
    init = dataclasses.replace(case.params, viscosity=case.params.viscosity * 3.0,
                               stiffness=case.params.stiffness * 0.5)
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    res = jaxsph.fit_reference(case, ref, names=names, init=init, progress=False)
    prof.disable()
    wall = time.perf_counter() - t0
    stats = pstats.Stats(prof)
    cum = {}
    for (file, _, func), (_, ncalls, _, ct, _) in stats.stats.items():
        for label, where, name in PHASES:
            if func == name and file.endswith(where):
                n, t = cum.get(label, (0, 0.0))
                cum[label] = (n + ncalls, t + ct)
    yard = forward + (first - forward)  # one forward run + its compile = the first run
    err = {n: float(getattr(res.params, n)) / float(getattr(case.params, n)) - 1 for n in names}
    print(f"fit {wall:.1f} s = {wall / yard:.1f}× (one forward run + compile, {yard:.1f} s); "
          f"{len(res.loss) - 1} iterations, {res.evaluations} evaluations, "
          f"{res.segments.n_segments} segments of {res.segments.steps} steps; rejected trials "
          f"{res.rejected_seconds:.1f} s; errors " + ", ".join(f"{n} {e:+.1e}" for n, e in err.items()))
    rows = []
    for label, _, _ in PHASES:
        n, t = cum.get(label, (0, 0.0))
        rows.append((label, n, t))
        print(f"  {label[:70]:70s} {n:3d} calls {t:7.1f} s ({t / wall:.0%})")
    stats.sort_stats("cumulative").print_stats(args.top)
    lines = [f"Twin fit of (ν, k) from 3 ν*, 0.5 k* on the default 2D waterwheel, dx = "
             f"{args.dx:g} m ({case.n_fluid} fluid particles, {steps} steps, float64), ν* = "
             f"{args.viscosity:g} m²/s: the fit took **{wall:.0f} s = {wall / yard:.1f}×** one "
             f"forward run with its compile ({first:.1f} s; {forward:.1f} s without the compile) — "
             f"{len(res.loss) - 1} Gauss–Newton iterations, {res.evaluations} evaluations, "
             f"{res.segments.n_segments} segments of {res.segments.steps} steps. Where it went "
             f"(cumulative, cProfile; {stamp()}):", "",
             "| phase | calls | s | share of the fit |", "| --- | ---: | ---: | ---: |"]
    for label, n, t in rows:
        lines.append(f"| {label} | {n} | {t:.1f} | {t / wall:.0%} |")
    lines.append(f"| rejected trial steps (part of the above) | | {res.rejected_seconds:.1f} | "
                 f"{res.rejected_seconds / wall:.0%} |")
    print(f"wrote {write_result('fit_profile', chr(10).join(lines))}")


if __name__ == "__main__":
    main()
