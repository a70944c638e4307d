"""Fit a floating body's unknown density from its observed heave, by multiple shooting
(``fit_reference``): a twin experiment.

The reference: a box (0.2 × 0.1 m, 2D) of density ρ* released 1 cm above its draft in still
water heaves and settles; ``simulate`` writes its trajectory (frames every ``frame_every``
steps, float64). The fit starts from a wrong density and recovers ρ* from the box's
centre height alone (``quantities={'body_position': 1}``), segments restarted from the
reference's frames (``run.shooting``: the bodies' pose and velocity from each frame's
restart record, the density the fit's).

    python experiments/fit_body_density.py                 # ρ* = 600, start 450
    python experiments/fit_body_density.py --true 750 --start 500

Writes experiments/results/fit_body_density.json.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxsph  # noqa: E402

RESULTS = Path(__file__).parent / "results"


def heave_case(density, dx=0.02, lift=0.01, chunk_length=10):
    """The box of ``density`` at its draft + ``lift`` (m) in a tank of still water."""
    h, fill = 0.1, 0.3
    bottom = fill - density / 1000.0 * h + lift
    return jaxsph.hydrostatic_tank(2, dx, width=0.6, fill=fill, viscosity=0.002,
                                   dtype="float64", chunk_length=chunk_length, bodies=[
                                       {"lower": [0.2, bottom], "upper": [0.4, bottom + h],
                                        "density": density}])


def twin(true_density, start_density, t_end=0.6, frame_every=10, segment_steps=20,
         iterations=12, folder=None, progress=False):
    """(the fit's result, the reference case): ρ* recovered from a start guess."""
    folder = Path(folder or tempfile.mkdtemp())
    case = heave_case(true_density)
    reference = folder / "heave_reference.h5"
    jaxsph.simulate(case, t_end, reference, frame_every=frame_every, progress=progress,
                    overwrite=True)
    init = dataclasses.replace(case.params, body_density=jnp.asarray([start_density]))
    t0 = time.perf_counter()
    result = jaxsph.fit_reference(case, reference, quantities={"body_position": 1.0},
                                  names=("body_density[0]",), init=init,
                                  segment_steps=segment_steps, iterations=iterations,
                                  progress=progress, check_horizon=False)
    return result, case, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--true", type=float, default=600.0)
    ap.add_argument("--start", type=float, default=450.0)
    args = ap.parse_args(argv)
    result, case, wall = twin(args.true, args.start, progress=True)
    found = float(result.params.body_density[0])
    row = {"true": args.true, "start": args.start, "found": found,
           "error": found / args.true - 1.0, "iterations": len(result.loss) - 1,
           "loss": [float(v) for v in result.loss], "stop": result.stop_reason,
           "wall_s": wall, "n_fluid": case.n_fluid}
    print(f"density: true {args.true:g}, start {args.start:g}, found {found:.2f} "
          f"({row['error']:+.2%}) in {row['iterations']} iterations, {wall:.0f} s "
          f"({result.stop_reason})")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "fit_body_density.json").write_text(json.dumps(row, indent=1))


if __name__ == "__main__":
    main()
