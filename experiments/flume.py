"""An open channel holding a uniform stream (issue 25 part 2), the long run.

    python experiments/flume.py                           # 2D, dx 0.01 (20 rows), ~2 min
    python experiments/flume.py --dx 0.02 --flow-throughs 4   # a quick look

A stream of depth h and speed U enters through the inlet buffer of
``jaxsph.scenes.open_channel.channel`` and leaves through its outlet buffer; it starts
uniform, so every change is the boundaries' doing. Over the second half of the run
(after ``--flow-throughs``/2 flow-through times L/U) the table gives the mass that entered
and left (their imbalance; the target is 1 %), the depth from the particle count in three
windows along the channel (its mean against h, target 2 %, and its spread), and what the
outlet reflects: the amplitude of the depth's oscillation at mid-channel (its standard
deviation over the frames) against that at the inlet window. A reflecting outlet would
build standing waves whose amplitude grows downstream and with time.

Writes ``experiments/figures/flume.png`` (depths and cumulative mass against time),
``experiments/figures/flume.json`` and the table ``docs/results/flume.md``.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

import jaxsph
from jaxsph.scenes.open_channel import channel

from common import write_result
from streams import depth_from_count

FIGURES = Path(__file__).resolve().parent / "figures"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dim", type=int, default=2, choices=(2, 3))
    ap.add_argument("--dx", type=float, default=0.01)
    ap.add_argument("--length", type=float, default=1.0)
    ap.add_argument("--depth", type=float, default=0.2)
    ap.add_argument("--speed", type=float, default=0.5)
    ap.add_argument("--width", type=float, default=0.2, help="3D only")
    ap.add_argument("--flow-throughs", type=float, default=10.0)
    ap.add_argument("--outflow", default="inflow", choices=("inflow", "frozen", "characteristic"))
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", False)
    case = channel(dim=args.dim, dx=args.dx, length=args.length, stream_depth=args.depth,
                   stream_speed=args.speed, stream_width=args.width, outflow=args.outflow)
    dx, L, h, U = args.dx, case.geometry["length"], case.geometry["depth"], args.speed
    t_end = args.flow_throughs * L / U
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "flume.h5"
        t0 = time.perf_counter()
        jaxsph.simulate(case, t_end=t_end, out=out, frame_every=case.config.chunk_length,
                        progress=False)
        wall = time.perf_counter() - t0
        traj = jaxsph.read_trajectory(out)
        _, t, m_in = traj.observable("open/mass_in")
        _, _, m_out = traj.observable("open/mass_out")
        _, _, m_back = traj.observable("open/mass_back")
        frames = [traj.frame(i) for i in range(traj.n_frames)]
        times = np.asarray(traj.times)
    windows = {"inlet": (0.0, L / 3), "middle": (L / 3, 2 * L / 3), "outlet": (2 * L / 3, L)}
    depth = {k: np.array([depth_from_count(f, lo, hi, dx, args.dim, args.width)
                          for f in frames]) for k, (lo, hi) in windows.items()}
    late, late_f = t > t_end / 2, times > t_end / 2
    fed, drained = float(m_in[late].sum()), float(m_out[late].sum())
    result = {
        "case": {k: v for k, v in vars(args).items()}, "capacity": case.n_fluid,
        "steps": int(len(t)), "wall_s": wall, "mass_in": fed, "mass_out": drained,
        "imbalance": (fed - drained) / fed, "mass_back": float(m_back.sum()),
        "depth_mean": {k: float(v[late_f].mean() / h - 1) for k, v in depth.items()},
        "depth_std": {k: float(v[late_f].std() / h) for k, v in depth.items()},
    }
    FIGURES.mkdir(exist_ok=True)
    (FIGURES / "flume.json").write_text(json.dumps(result, indent=1))
    rows = [f"| {k} ({lo:.2f}–{hi:.2f} m) | {100 * result['depth_mean'][k]:+.2f} % | "
            f"{100 * result['depth_std'][k]:.2f} % |" for k, (lo, hi) in windows.items()]
    table = "\n".join([
        f"{args.dim}D flume, L = {L:g} m, h = {h:g} m, U = {U:g} m/s, dx = {dx:g} m "
        f"({int(round(h / dx))} rows), outflow '{args.outflow}', {args.flow_throughs:g} "
        f"flow-through times ({len(t)} steps, capacity {case.n_fluid}, {wall:.0f} s wall); "
        f"the second half: mass in {fed:.2f}, out {drained:.2f} kg"
        + ("/m" if args.dim == 2 else "") + f" — imbalance {100 * result['imbalance']:+.3f} % "
        f"(target 1 %); lost upstream {result['mass_back']:g}.",
        "", "| window | depth − h (mean, from the particle count) | spread (std) |",
        "| --- | --- | --- |", *rows])
    print(table)
    print("wrote", write_result("flume", table))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.4))
    for k, v in depth.items():
        a1.plot(times, v / h, label=k)
    a1.axhline(1.0, color="0.5", lw=0.5)
    a1.set_xlabel("t [s]"); a1.set_ylabel("depth / h"); a1.legend(); a1.set_title("depth")
    a2.plot(t, np.cumsum(m_in), label="in"); a2.plot(t, np.cumsum(m_out), "--", label="out")
    a2.set_xlabel("t [s]"); a2.set_ylabel("cumulative mass"); a2.legend()
    a2.set_title("mass through the planes")
    fig.tight_layout(); fig.savefig(FIGURES / "flume.png", dpi=110)
    print("wrote", FIGURES / "flume.png")


if __name__ == "__main__":
    main()
