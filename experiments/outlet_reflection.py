"""How much of a wave the open channel's outlet (and inlet) reflects (issue 25 part 2).

    python experiments/outlet_reflection.py           # 2D, dx 0.01, ~3 min
    python experiments/outlet_reflection.py --outflow frozen

A uniform stream (h = 0.2 m, U = 0.5 m/s) in ``jaxsph.channel`` starts with a trough: the
top ``--rows`` rows of water over 0.4 m in the middle of the channel are parked. The
trough splits into a wave running downstream to the outlet and one running upstream to
the inlet; water-height gauges ('wetted', per step) 0.5 m downstream and upstream of it
record them passing, and later whatever each boundary sends back.

What comes back is measured against a reference: the same stream and trough in a
channel twice as long (4 m), the trough and the gauges at the same distances from each
other but each boundary 1 m further away, so its echoes reach the gauges only after the
run. The difference of the two gauge traces is the echo of the short channel's outlet
(downstream gauge) and inlet (upstream gauge); the reflection coefficient is its largest
|difference| in the window around the echo's arrival over the largest |deviation| of the
passing wave at the same gauge (each from the undisturbed depth).

Writes ``experiments/figures/outlet_reflection.png``, ``.json`` and
``docs/results/outlet_reflection.md``.
"""
from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

import jax
import numpy as np

import jaxsph
from jaxsph.core.open_boundary import FLUID

from common import write_result
from streams import parked

FIGURES = Path(__file__).resolve().parent / "figures"
H, U = 0.2, 0.5  # m, m/s


def run(args, length):
    """Gauge traces (steps, 2) of the trough run in a channel ``length`` long (trough in
    the middle, gauges 0.5 m upstream and downstream of it): (t, depth − h before it)."""
    x0 = 0.5 * length
    case = jaxsph.channel(dx=args.dx, length=length, stream_depth=H, stream_speed=U,
                          outflow=args.outflow, chunk_length=10)
    case = jaxsph.with_probes(case, jaxsph.Probes(gauge=(x0 - 0.5, x0 + 0.5)))
    x, kind = np.asarray(case.state.fluid.x), np.asarray(case.state.fluid.kind)
    case = parked(case, (kind == FLUID) & (np.abs(x[:, 0] - x0) < 0.2)
                  & (x[:, 1] > H - args.rows * args.dx))
    with tempfile.TemporaryDirectory() as tmp:
        jaxsph.simulate(case, t_end=args.t_end, out=Path(tmp) / "r.h5", progress=False)
        _, t, g = jaxsph.read_trajectory(Path(tmp) / "r.h5").observable("probes/gauge")
    return np.asarray(t), np.asarray(g) - H


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dx", type=float, default=0.01)
    ap.add_argument("--rows", type=int, default=3, help="rows of water taken out")
    ap.add_argument("--outflow", default="inflow", choices=("inflow", "frozen", "characteristic"))
    ap.add_argument("--t-end", type=float, default=2.0)
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", False)
    t, short = run(args, 2.0)
    t_ref, ref = run(args, 4.0)
    n = min(len(t), len(t_ref))
    t, short, ref = t[:n], short[:n], ref[:n]
    c = math.sqrt(9.81 * H)
    # the echoes' arrivals at the gauges (long-wave speeds U ± c; the waves run slower):
    # 0.5 m out to the boundary from the trough's edge at 0.3 m … then back 0.5 m
    echo = {"outlet": (1, 0.8 / (U + c) + 0.5 / (c - U)),
            "inlet": (0, 0.8 / (c - U) + 0.5 / (U + c))}
    rows, result = [], {"case": vars(args), "c": c}
    # the two runs' particle noise (±2–3 mm, uncorrelated once they differ) smoothed over
    # 0.1 s, the wave's own time scale; what the difference reads before any echo can
    # arrive is its noise floor
    width = max(1, int(round(0.1 / float(np.median(np.diff(t))))))

    def smooth(y):
        return np.convolve(y, np.ones(width) / width, mode="same")

    for name, (k, t_echo) in echo.items():
        passing = float(np.abs(smooth(ref[:, k])[t < t_echo - 0.2]).max())
        diff = smooth(short[:, k] - ref[:, k])
        early, window = t < t_echo - 0.2, (t >= t_echo - 0.2) & (t <= t_echo + 0.5)
        floor, back = float(np.abs(diff[early]).max()), float(np.abs(diff[window]).max())
        result[name] = {"passing_m": passing, "echo_m": back, "noise_m": floor,
                        "R": back / passing, "R_noise": floor / passing, "t_echo": t_echo}
        rows.append(f"| {name} | {1e3 * passing:.2f} mm | {t_echo:.2f} s | "
                    f"{1e3 * back:.2f} mm | {1e3 * floor:.2f} mm | {back / passing:.2f} "
                    f"(noise {floor / passing:.2f}) |")
    FIGURES.mkdir(exist_ok=True)
    name = "outlet_reflection" + ("" if args.outflow == "inflow" else f"_{args.outflow}")
    (FIGURES / f"{name}.json").write_text(json.dumps(result, indent=1))
    table = "\n".join([
        f"2D flume, 2 m long, h = {H:g} m, U = {U:g} m/s, dx = {args.dx:g} m, outflow "
        f"'{args.outflow}': a trough {args.rows} rows ({args.rows * args.dx:g} m) deep over "
        "0.4 m in the middle at t = 0; gauges 0.5 m downstream (outlet) and upstream (inlet) "
        "of it; reference: the same in a 4 m channel.", "",
        "| boundary | the wave passing the gauge | echo expected after | echo (short − "
        "reference, 0.1 s means) | the difference before it (noise) | reflection R |",
        "| --- | --- | --- | --- | --- | --- |", *rows, "",
        "The short channel's water also stays lower after the echoes: the trough's deficit "
        "spreads over 2 m instead of 4 m" + (", and the outlet drains at U whatever the depth."
                                              if args.outflow == "inflow" else ".")])
    print(table)
    print("wrote", write_result(name, table))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.4), sharey=True)
    for ax, (what, (k, t_echo)) in zip(axes, echo.items()):
        ax.plot(t, 1e3 * ref[:, k], lw=0.8, label="4 m channel (reference)")
        ax.plot(t, 1e3 * short[:, k], lw=0.8, label="2 m channel")
        ax.plot(t, 1e3 * smooth(short[:, k] - ref[:, k]), lw=1.0, color="k",
                label="difference (0.1 s means): the echo")
        ax.axvline(t_echo, color="0.6", lw=0.5)
        ax.set_xlabel("t [s]"); ax.set_title(f"gauge 0.5 m from the trough, toward the {what}")
    axes[0].set_ylabel("depth − h [mm]"); axes[0].legend(fontsize=8)
    fig.tight_layout(); fig.savefig(FIGURES / f"{name}.png", dpi=110)
    print("wrote", FIGURES / f"{name}.png")


if __name__ == "__main__":
    main()
