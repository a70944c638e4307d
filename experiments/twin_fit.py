"""Twin experiments for multiple-shooting fits: recover ν, k (and the wheel's friction) from a
reference trajectory of the default 2D waterwheel.

    nice -n 5 python experiments/twin_fit.py             # both ν*, dx 0.04, float64
    python experiments/twin_fit.py --viscosity 0.002 --dx 0.04 --t-end 1.0

For each ν* (default 0.002 and 0.02 m²/s, the original project's study values) with the
default stiffness k* and a wheel friction c_f* (``--friction``, default 10 N·m·s per m: the
builder's default is 0, which a fit of c_f could not see): write a reference with
``jaxsph.simulate`` (frames every ``--frame-every`` steps, each with its restart record),
then two fits with ``jaxsph.fit_reference(case, ...)``:

1. (ν, k) from 3 ν*, 0.5 k*, c_f held at its truth, with every default: the segment length
   measured by ``jaxsph.sensitivity`` at the start values (``shooting.default_segment_steps``:
   where the state's derivative has grown 10× after the surge hits the wheel), segments
   covering the whole reference, scored on the wheel's ω and the particles' velocities,
   all in one vmapped batch, Gauss–Newton on log-parameters;
2. (ν, k, c_f) from 3 ν*, 0.5 k*, ``--friction-start`` × c_f* (default 2), same segments.

Prints per fit the segment length, number of segments, iterations, every fitted parameter's
relative error and the wall time; writes experiments/out/twin_fit.{json,png} and the table
the docs include, docs/results/twin_fit.md (~25 min for both ν* on 2 cores).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # process-wide: scripts only, never the library

import jaxsph  # noqa: E402
from jaxsph.run import shooting  # noqa: E402
from common import write_result  # noqa: E402

OUT = Path("experiments/out")


def twin(nu, args):
    case = jaxsph.waterwheel(dim=2, dx=args.dx, viscosity=nu,
                             wheel=jaxsph.PaddleWheel(friction=args.friction),
                             chunk_length=args.frame_every)
    true = case.params
    ref = OUT / f"twin_reference_nu{nu:g}.h5"
    t0 = time.perf_counter()
    jaxsph.simulate(case, t_end=args.t_end, out=ref, frame_every=args.frame_every,
                    progress=False, overwrite=True)
    t_ref = time.perf_counter() - t0
    traj = jaxsph.read_trajectory(ref)
    print(f"ν* = {nu:g} m²/s: {case.n_fluid} fluid particles, dt = {case.config.dt:.4g} s, "
          f"{int(traj.steps[-1])} steps, {traj.n_frames} frames (reference {t_ref:.0f} s)")
    out = {"viscosity": nu, "fluid": case.n_fluid, "dt": case.config.dt,
           "steps": int(traj.steps[-1]), "frames": traj.n_frames, "reference_wall_s": t_ref,
           "truth": {n: float(getattr(true, n)) for n in ("viscosity", "stiffness",
                                                          "wheel_friction")},
           "fits": {}}
    start = {"viscosity": 3.0, "stiffness": 0.5, "wheel_friction": args.friction_start}
    results, k = {}, None
    for names in (("viscosity", "stiffness"), ("viscosity", "stiffness", "wheel_friction")):
        init = dataclasses.replace(true, **{n: getattr(true, n) * start[n] for n in names})
        t0 = time.perf_counter()
        # the first fit measures the default segment length; the second reuses it
        res = jaxsph.fit_reference(case, ref, names=names, init=init, progress=args.progress,
                         iterations=args.iterations, segment_steps=k)
        measured = k is None
        if measured:
            sens = res.sensitivity
            grown = {n: shooting.grown_after_impact(sens, n, shooting.DEFAULT_SEGMENT_GROWTH)
                     for n in shooting.informative_names(sens)}
            print(f"  sensitivity at the start values: steps after the impact until the "
                  f"derivative grew {shooting.DEFAULT_SEGMENT_GROWTH:g}×: {grown}; "
                  f"{sens.growth_factor:g}× (the trustworthy horizon): {sens.horizon}")
            out["horizon_steps"] = sens.horizon
            out["growth_10x_steps"] = grown
        k = res.segments.steps
        wall = time.perf_counter() - t0
        err = {n: float(getattr(res.params, n)) / float(getattr(true, n)) - 1 for n in names}
        seg = res.segments
        print(f"  fit {'+'.join(names)}: {seg.n_segments} segments of {seg.steps} steps, "
              f"{len(res.loss) - 1} iterations ({res.evaluations} evaluations), loss "
              f"{res.loss[0]:.3e} → {res.loss[res.best_iteration]:.3e}, {wall:.0f} s wall "
              f"(incl. {'the horizon measurement and ' if measured else ''}compile)")
        for n, e in err.items():
            print(f"    {n}: {float(getattr(res.params, n)):.6g} (truth "
                  f"{float(getattr(true, n)):.6g}), relative error {e:+.2e}")
        results[names] = res
        out["fits"]["+".join(names)] = {
            "start": {n: float(getattr(init, n)) for n in names},
            "fitted": {n: float(getattr(res.params, n)) for n in names},
            "relative_error": err, "iterations": len(res.loss) - 1,
            "evaluations": res.evaluations, "segments": seg.n_segments,
            "segment_steps": seg.steps, "wall_time_s": wall,
            "loss": res.loss.tolist(), "values": {k: v.tolist() for k, v in res.values.items()}}
    return case, true, traj, results, out


SHORT = {"viscosity": "ν", "stiffness": "k", "wheel_friction": "c_f"}


def table(runs, args) -> str:
    """A row per fit: ν*, what was fitted, iterations, each parameter's relative error."""
    first = runs[0][-1]
    fits = [f for r in runs for f in r[-1]["fits"].values()]
    segments = sorted({(f["segments"], f["segment_steps"]) for f in fits})
    lines = [f"Default 2D waterwheel, dx = {args.dx:g} m, {first['fluid']} fluid particles, "
             f"float64; reference {first['steps']} steps = {args.t_end:g} s with frames every "
             f"{args.frame_every} steps, wheel friction c_f* = {args.friction:g} N·m·s/m; start "
             f"3ν*, 0.5k*, {args.friction_start:g}c_f*; "
             + ", ".join(f"{n} segments of {k} steps" for n, k in segments)
             + "; wall time compile included:", "",
             "| ν* (m²/s) | fitted | iterations | error ν | error k | error c_f | wall |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for *_, out in runs:
        for names, f in out["fits"].items():
            err = f["relative_error"]
            cells = [f"{abs(err[n]):.0e}" if n in err else "–" for n in SHORT]
            lines.append(f"| {out['viscosity']:g} | "
                         + ", ".join(SHORT[n] for n in names.split("+"))
                         + f" | {f['iterations']} | " + " | ".join(cells)
                         + f" | {f['wall_time_s']:.0f} s |")
    return "\n".join(lines)


def plot(runs):
    from jaxsph.viz.plotting import pyplot
    plt = pyplot()
    fig, axes = plt.subplots(len(runs), 3, figsize=(14, 3.6 * len(runs)), squeeze=False)
    for row, (case, true, traj, results, out) in zip(axes, runs):
        names = ("viscosity", "stiffness", "wheel_friction")
        res = results[names]
        row[0].semilogy(res.loss, "o-", ms=3)
        row[0].set_xlabel("iteration")
        row[0].set_ylabel("loss")
        row[0].set_title(f"ν* = {out['viscosity']:g} m²/s")
        for n in names:
            row[1].plot(res.values[n] / float(getattr(true, n)), "o-", ms=3, label=n)
        row[1].axhline(1, color="0.5", lw=0.5)
        row[1].set_xlabel("iteration")
        row[1].set_ylabel("value / truth")
        row[1].legend(fontsize=8)
        seg = res.segments
        start = dataclasses.replace(true, **{n: res.values[n][0] for n in names})
        _, t_ref, om_ref = traj.observable("wheel/angular_velocity")
        row[2].plot(t_ref, om_ref, "k-", lw=1.5, label="reference")
        for params, style, label in ((start, "C1", "start"), (res.params, "C0", "fitted")):
            pred = shooting.segment_predictions(case, params, seg)["wheel_angular_velocity"]
            for b in range(seg.n_segments):
                row[2].plot(seg.time[b], pred[b], style, lw=0.9,
                            label=label if b == 0 else None)
        row[2].set_xlabel("t [s]")
        row[2].set_ylabel("ω [rad/s]")
        row[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "twin_fit.png", dpi=100)
    print(f"wrote {OUT / 'twin_fit.png'}")


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--viscosity", type=float, nargs="+", default=[0.002, 0.02], help="ν*, m²/s")
    ap.add_argument("--dx", type=float, default=0.04, help="particle spacing, m")
    ap.add_argument("--t-end", type=float, default=1.0, help="reference length, s")
    ap.add_argument("--frame-every", type=int, default=10, help="steps between frames")
    ap.add_argument("--friction", type=float, default=10.0,
                    help="c_f*, N·m·s per m (the default wheel's I is ~15 kg·m²/m at dx 0.04)")
    ap.add_argument("--friction-start", type=float, default=2.0,
                    help="start of the friction fit, × c_f* (e.g. 2 or 0.5)")
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--progress", action="store_true", help="show the fits' progress bars")
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = [twin(nu, args) for nu in args.viscosity]
    total = time.perf_counter() - t0
    (OUT / "twin_fit.json").write_text(json.dumps(
        {"dx": args.dx, "t_end": args.t_end, "frame_every": args.frame_every,
         "dtype": "float64", "devices": [str(d) for d in jax.devices()], "total_wall_s": total,
         "runs": [r[-1] for r in runs]}, indent=2))
    print(f"total {total:.0f} s wall; wrote {OUT / 'twin_fit.json'}")
    print(f"wrote {write_result('twin_fit', table(runs, args))}")
    plot(runs)


if __name__ == "__main__":
    main()
