"""A multiple-shooting fit from a reference written with ``simulate``'s default frames.

    python experiments/shooting_defaults.py                      # dx 0.04, ν* 0.005, t_end 1 s
    python experiments/shooting_defaults.py --dx 0.1 --viscosity 0.02 --friction 20
    python experiments/shooting_defaults.py --frame-every 10    # the dense reference, to compare

Writes the reference with ``jaxsph.simulate(case, t_end, out)`` and nothing else (frames every
chunk_length = 50 steps for runs under ~3 750 steps), then fits (ν, k) from 3ν*, 0.5k* with
every default of ``jaxsph.fit_reference(case, ...)``. ``--frame-every F`` writes the
reference with frames every F steps instead (chunks of F steps) and fits the same way. Prints the segments chosen, the
iterations, the relative errors and the wall time.
"""
from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # process-wide: scripts only, never the library

import jaxsph  # noqa: E402

OUT = Path("experiments/out")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dx", type=float, default=0.04)
    ap.add_argument("--viscosity", type=float, default=0.005)
    ap.add_argument("--friction", type=float, default=0.0)
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--segment-steps", type=int, default=None)
    ap.add_argument("--frame-every", type=int, default=None,
                    help="frames every F steps (default: simulate's, one per 50-step chunk)")
    ap.add_argument("--quantities", nargs="*", default=None)
    ap.add_argument("--progress", action="store_true")
    args = ap.parse_args()
    case = jaxsph.waterwheel(dim=2, dx=args.dx, viscosity=args.viscosity,
                             wheel=jaxsph.PaddleWheel(friction=args.friction))
    true = case.params
    OUT.mkdir(parents=True, exist_ok=True)
    ref = OUT / f"shooting_defaults_dx{args.dx:g}_nu{args.viscosity:g}_f{args.frame_every}.h5"
    t0 = time.perf_counter()
    if args.frame_every is None:
        jaxsph.simulate(case, t_end=args.t_end, out=ref, progress=False, overwrite=True)
    else:
        dense = dataclasses.replace(case, config=dataclasses.replace(
            case.config, chunk_length=args.frame_every))
        jaxsph.simulate(dense, t_end=args.t_end, out=ref, progress=False, overwrite=True,
                        frame_every=args.frame_every)
    traj = jaxsph.read_trajectory(ref)
    print(f"reference: {case.n_fluid} fluid particles, dt {case.config.dt:.4g} s, "
          f"{int(traj.steps[-1])} steps, frames at {traj.steps.tolist()} "
          f"({time.perf_counter() - t0:.0f} s)", flush=True)
    names = ("viscosity", "stiffness")
    init = dataclasses.replace(true, viscosity=true.viscosity * 3, stiffness=true.stiffness * 0.5)
    t0 = time.perf_counter()
    res = jaxsph.fit_reference(case, ref, names=names, init=init, progress=args.progress,
                     iterations=args.iterations, segment_steps=args.segment_steps,
                     quantities=args.quantities)
    wall = time.perf_counter() - t0
    seg = res.segments
    err = {n: float(getattr(res.params, n)) / float(getattr(true, n)) - 1 for n in names}
    print(f"fit: {seg.n_segments} segments of {seg.steps} steps from frames "
          f"{seg.start_frames.tolist()}, quantities {list(seg.quantities)}; "
          f"{len(res.loss) - 1} iterations, {res.evaluations} evaluations, loss "
          f"{res.loss[0]:.3e} → {res.loss[res.best_iteration]:.3e}; "
          + ", ".join(f"error {n} {e:+.2e}" for n, e in err.items())
          + f"; ν path {[f'{v:.4g}' for v in res.values['viscosity']]}; {wall:.0f} s", flush=True)


if __name__ == "__main__":
    main()
