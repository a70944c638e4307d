"""The power curve of an undershot waterwheel in a steady stream (issue 25 part 3).

    python experiments/power_curve.py                    # 2D, dx 0.02, 7 λ × 3 seeds, ~10 min
    python experiments/power_curve.py --lambdas 0 0.5 1 --seeds 1 --t-end 3   # a quick look

``jaxsph.scenes.river.river_wheel`` (a 6-paddle wheel, tips R = 1.25 h from the axle,
immersed d = h/2 in a stream of depth h at speed U) is held at a prescribed ω for each
tip-speed ratio λ = ω R_c / U, with R_c = R − d/2 the radius of the immersed paddles'
centre (where the momentum law applies its force). Over the steady window (the last
``--window`` seconds of ``--t-end``) the mean torque τ and power P = τω; the seeds start
the wheel at different angles (k/seeds of the paddle pitch), so their spread is the
window mean's dependence on the paddles' phase.

Impulse-momentum theory for flat paddles: the paddles turn the intercepted discharge Q
(per unit width in 2D) from U to the paddle speed ωR_c, so τ = ρQ(U − ωR_c)R_c =
ρQUR_c(1 − λ), P = τω = ρQU²λ(1 − λ), peak at λ = 1/2 with efficiency P/(½ρQU²) = 2λ(1 − λ)
≤ 1/2. Q is fitted (least squares of τ on the law over λ); the target: a straight-line fit
τ ≈ a + bλ of the measurements within 15 % of the law's intercept ρQUR_c and slope
−ρQUR_c, and the power peak (a parabola through the three highest points) in [0.35, 0.65].

Writes ``experiments/figures/power_curve.png`` (τ(λ), P(λ) with the law, efficiency),
``experiments/figures/power_curve.json`` and the table ``docs/results/power_curve.md``.
"""
from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

import jaxsph
from jaxsph.scenes.river import river_wheel

from common import write_result
from streams import depth_from_count

FIGURES = Path(__file__).resolve().parent / "figures"


def run(args, omega, angle, dt):
    """One run at prescribed ω: (window-mean torque N·m/m, its std over the window, upstream
    and downstream depth in the window / h, wall s)."""
    case = river_wheel(dim=2, dx=args.dx, length=args.length, stream_depth=args.depth,
                       stream_speed=args.speed, immersion=args.immersion,
                       paddles=args.paddles, wheel_motion="prescribed", wheel_omega=omega,
                       wheel_angle=angle, dt=dt)
    every = case.config.chunk_length * max(1, int(round(0.1 / (dt * case.config.chunk_length))))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        jaxsph.simulate(case, t_end=args.t_end, out=Path(tmp) / "w.h5", frame_every=every,
                        progress=False)
        wall = time.perf_counter() - t0
        traj = jaxsph.read_trajectory(Path(tmp) / "w.h5")
        _, t, tau = traj.observable("wheel_torque")
        times = np.asarray(traj.times)
        late = times >= args.t_end - args.window
        axle = case.geometry["wheel"]["axle"][0]
        r = case.geometry["wheel"]["swept_radius"]
        up, down = [], []
        for i in np.flatnonzero(late):
            f = traj.frame(i)
            up.append(depth_from_count(f, axle - r - 0.4, axle - r - 0.05, args.dx))
            down.append(depth_from_count(f, axle + r + 0.05, axle + r + 0.4, args.dx))
    window = t >= args.t_end - args.window
    h = case.geometry["depth"]
    return (float(np.mean(tau[window])), float(np.std(tau[window])),
            float(np.mean(up) / h), float(np.mean(down) / h), wall)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dx", type=float, default=0.02)
    ap.add_argument("--length", type=float, default=2.0)
    ap.add_argument("--depth", type=float, default=0.2)
    ap.add_argument("--speed", type=float, default=0.5)
    ap.add_argument("--immersion", type=float, default=0.1)
    ap.add_argument("--paddles", type=int, default=6)
    ap.add_argument("--lambdas", type=float, nargs="+",
                    default=[0.0, 0.2, 0.4, 0.5, 0.6, 0.8, 1.0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--t-end", type=float, default=6.0)
    ap.add_argument("--window", type=float, default=3.0,
                    help="the steady window: the last this many seconds, s")
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", False)
    probe = river_wheel(dim=2, dx=args.dx, length=args.length, stream_depth=args.depth,
                        stream_speed=args.speed, immersion=args.immersion,
                        paddles=args.paddles)
    g = probe.geometry["wheel"]
    R = g["tip_radius"]
    d = args.depth - (g["axle"][1] - R)
    Rc = R - 0.5 * d
    U, rho = args.speed, float(probe.params.rest_density)
    omegas = [lam * U / Rc for lam in args.lambdas]
    # one dt for every λ (the fastest wheel's CFL step): one compiled program for all
    dt = river_wheel(dim=2, dx=args.dx, length=args.length, stream_depth=args.depth,
                     stream_speed=args.speed, immersion=args.immersion, paddles=args.paddles,
                     wheel_motion="prescribed", wheel_omega=max(omegas)).config.dt
    pitch = 2 * math.pi / g["paddles"]
    rows = []
    for lam, omega in zip(args.lambdas, omegas):
        for k in range(args.seeds):
            tau, tau_std, up, down, wall = run(args, omega, pitch * k / args.seeds, dt)
            rows.append({"lambda": lam, "omega": omega, "seed": k, "torque": tau,
                         "torque_std": tau_std, "power": tau * omega, "upstream_depth": up,
                         "downstream_depth": down, "wall_s": wall})
            print(f"λ={lam:.2f} ω={omega:.3f} seed {k}: τ = {tau:.4g} N·m/m "
                  f"(±{tau_std:.3g} over the window), P = {tau * omega:.4g} W/m, "
                  f"depth up {up:.3f} h, down {down:.3f} h, {wall:.0f} s", flush=True)
    lam = np.array([r["lambda"] for r in rows])
    tau = np.array([r["torque"] for r in rows])
    lams = np.array(args.lambdas)
    mean = np.array([tau[lam == v].mean() for v in lams])
    spread = np.array([tau[lam == v].std() for v in lams])
    # the law τ = ρQUR_c(1 − λ): Q by least squares; the measured line a + bλ
    basis = rho * U * Rc * (1 - lam)
    Q = float(basis @ tau / (basis @ basis))
    b, a = np.polyfit(lam, tau, 1)
    law = rho * Q * U * Rc
    power = mean * lams * U / Rc
    top = np.argsort(power)[-3:]
    cpoly = np.polyfit(lams[top], power[top], 2)
    lam_star = float(-cpoly[1] / (2 * cpoly[0])) if cpoly[0] < 0 else float(lams[np.argmax(power)])
    eff = power / (0.5 * rho * Q * U**2)
    result = {"case": vars(args), "tip_radius": R, "immersion": d, "R_c": Rc, "dt": dt,
              "rows": rows, "Q_fit": Q, "Q_geometric": U * d, "intercept": a, "slope": b,
              "law_intercept": law, "law_slope": -law,
              "intercept_error": a / law - 1, "slope_error": b / -law - 1,
              "lambda_star": lam_star, "efficiency": eff.tolist(),
              "efficiency_max": float(eff.max())}
    FIGURES.mkdir(exist_ok=True)
    (FIGURES / "power_curve.json").write_text(json.dumps(result, indent=1))
    lines = [f"| {v:.2f} | {m:.4g} ± {s:.2g} | {m * v * U / Rc:.4g} | {e:.3f} | "
             f"{np.mean([r['upstream_depth'] for r in rows if r['lambda'] == v]):.3f} | "
             f"{np.mean([r['downstream_depth'] for r in rows if r['lambda'] == v]):.3f} |"
             for v, m, s, e in zip(lams, mean, spread, eff)]
    table = "\n".join([
        f"2D river wheel: {g['paddles']} flat paddles, tip radius R = {R:g} m, immersed "
        f"d = {d:.3g} m (R_c = R − d/2 = {Rc:.3g} m) in a stream h = {args.depth:g} m deep at "
        f"U = {U:g} m/s; dx = {args.dx:g} m, dt = {dt:.3g} s, float32; ω prescribed, means "
        f"over t = {args.t_end - args.window:g}…{args.t_end:g} s, {args.seeds} seeds (start "
        f"angles) per λ = ωR_c/U, ± their spread (std).",
        "",
        "| λ | τ, N·m/m | P, W/m | P/(½ρQU²) | depth upstream / h | downstream / h |",
        "| --- | --- | --- | --- | --- | --- |", *lines, "",
        f"Momentum law τ = ρQU R_c(1 − λ) fitted: Q = {Q:.4g} m²/s ({Q / (U * d):.2f} × the "
        f"paddles' geometric share U·d = {U * d:.3g} m²/s). Measured line τ = a + bλ: "
        f"a = {a:.4g} (law {law:.4g}: {100 * (a / law - 1):+.1f} %), b = {b:.4g} (law "
        f"{-law:.4g}: {100 * (b / -law - 1):+.1f} %); target ±15 %. Power peak at "
        f"λ* = {lam_star:.2f} (target 0.35–0.65), efficiency at most {eff.max():.3f} "
        f"(law ≤ 0.5)."])
    print(table)
    print("wrote", write_result("power_curve", table))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fine = np.linspace(0, max(1.0, lams.max()), 100)
    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(13, 3.6))
    a1.plot(lam, tau, ".", color="0.6", label="seeds")
    a1.errorbar(lams, mean, spread, fmt="o", label="mean ± spread")
    a1.plot(fine, law * (1 - fine), "k--", label="ρQUR_c(1−λ), Q fitted")
    a1.set_xlabel("λ = ωR_c/U"); a1.set_ylabel("τ [N·m/m]"); a1.legend(); a1.set_title("torque")
    a2.plot(lams, power, "o-", label="measured")
    a2.plot(fine, law * fine * (1 - fine) * U / Rc, "k--", label="momentum law")
    a2.axvline(lam_star, color="C1", lw=0.8)
    a2.set_xlabel("λ"); a2.set_ylabel("P [W/m]"); a2.legend(); a2.set_title("power")
    a3.plot(lams, eff, "o-", label="P/(½ρQU²)")
    a3.plot(fine, 2 * fine * (1 - fine), "k--", label="2λ(1−λ)")
    a3.set_xlabel("λ"); a3.set_ylabel("efficiency"); a3.legend(); a3.set_title("efficiency")
    fig.tight_layout(); fig.savefig(FIGURES / "power_curve.png", dpi=110)
    print("wrote", FIGURES / "power_curve.png")


if __name__ == "__main__":
    main()
