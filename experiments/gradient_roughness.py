"""Gradients at the seed's viscosities: roughness, ensemble gradients, the clamp's width.

    python experiments/gradient_roughness.py             # all four tables, ~40 min on 2 cores
    python experiments/gradient_roughness.py --part diagnostic   # or ensemble, clamp, horizon
    python experiments/gradient_roughness.py --members 32        # a cheaper ensemble

Case: the coarse 2D waterwheel (dx = 0.05 m, 800 fluid particles, float64, iterative
SESPH, the hard clamp unless said), at the seed study's viscosities ν = 0.002, 0.01,
0.02 m²/s (and 1e-6, the builder's default). "impact" = the first step after which the
wheel turns at that ν; losses = mean ω over the W steps after it (W = 10, 20, 40).

1. diagnostic: for each ν and W, ``jaxsph.sensitivity(..., loss=...)``: the exact p·∂L/∂p
   against the central secants at relative steps 1e-2, 1e-3, 1e-4, whether the loss is
   trusted (``loss_trusted``), the growth horizon and the per-step rough step.
2. ensemble: for W = 20 at each ν, ``jaxsph.ensemble_gradient`` (``--members`` runs, spread
   σ = 2 %, jitter 1e-6 dx) with ``check=True``: first order, zeroth order, combined,
   against the secant of the ensemble-mean loss over ±2 % (same members), and at ν = 0.01
   the jitter-only ensemble (σ = 1e-7: the pathwise mean over start positions alone).
3. clamp: at ν = 0.01, W = 20, the hard clamp and the smooth one at ε = 1e-4, 1e-3, 1e-2:
   the loss, its AD, FD at 1e-2 … 1e-6, the impact step, the peak ω and the
   spread of the hard clamp's loss over 16 start jitters of 1e-6 dx (the seed spread).
4. horizon: ``sensitivity`` at ν = 0, 1e-6, 0.002, 0.02 over the impact + 160 steps, w.r.t.
   ν (not at 0: its tangent is relative), k and the wheel's inertia: the 1e3× horizon
   and the rough step.

Writes experiments/out/gradient_roughness.{json,md}.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # process-wide: scripts only, never the library
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxsph  # noqa: E402
from common import write_result

OUT = Path("experiments/out")
NUS = (1e-6, 0.002, 0.01, 0.02)
WINDOWS = (10, 20, 40)


def coarse(clamp="hard", width=None):
    case = jaxsph.waterwheel(dim=2, dx=0.05, dtype="float64")
    if clamp != "hard":
        case = dataclasses.replace(case, config=dataclasses.replace(
            case.config, pressure_clamp=clamp, pressure_clamp_width=width))
    return case


def with_nu(case, nu):
    return dataclasses.replace(case.params, viscosity=jnp.asarray(nu, jnp.float64))


def impact_step(case, params, n=400):
    _, obs = jaxsph.rollout(case, params, n_steps=n, checkpoint=False)
    omega = np.asarray(obs.wheel_angular_velocity)
    return int(np.flatnonzero(omega != 0)[0]), omega


def window_loss(start, w):
    return lambda obs: obs.wheel_angular_velocity[start:start + w].mean()


def part_diagnostic(rows):
    case = coarse()
    for nu in NUS:
        p = with_nu(case, nu)
        hit, _ = impact_step(case, p)
        for w in WINDOWS:
            t0 = time.perf_counter()
            s = jaxsph.sensitivity(case, p, n_steps=hit + w, wrt=("viscosity",),
                                   loss=window_loss(hit, w))
            ad = s.loss_gradient["viscosity"] / nu
            fd = [float(v) / nu for v in s.loss_secants["viscosity"]]
            rows.append(dict(part="diagnostic", nu=nu, impact=hit, window=w, loss=s.loss_value,
                             ad=ad, fd=fd, fd_error=[float(e) for e in
                                                     s.loss_secant_error["viscosity"]],
                             loss_trusted=s.loss_trusted, trusted_steps=s.trusted_steps,
                             rough_step=s.rough_step["viscosity"],
                             horizon=s.horizon["viscosity"],
                             seconds=time.perf_counter() - t0))
            print(rows[-1], flush=True)


def part_ensemble(rows, members, spread=0.02, nus=(0.002, 0.01, 0.02)):
    case = coarse()
    for nu in nus:
        p = with_nu(case, nu)
        hit, _ = impact_step(case, p)
        loss = window_loss(hit, 20)
        t0 = time.perf_counter()
        _, one = jaxsph.rollout(case, p, n_steps=hit + 20, checkpoint=False)
        jax.block_until_ready(one.time)
        t1 = time.perf_counter()
        _, one = jaxsph.rollout(case, p, n_steps=hit + 20, checkpoint=False)
        jax.block_until_ready(one.time)
        forward = time.perf_counter() - t1
        s = jaxsph.sensitivity(case, p, n_steps=hit + 20, wrt=("viscosity",), loss=loss)
        kinds = [(f"smoothed {spread:.0%}", spread)] + (
            [("jitter only", 1e-7)] if nu == 0.01 and spread == 0.02 else [])
        for label, spread in kinds:
            g = jaxsph.ensemble_gradient(case, loss, p, n_steps=hit + 20, wrt="viscosity",
                                         members=members, spread=spread, check=True)
            n = "viscosity"
            rows.append(dict(part="ensemble", nu=nu, impact=hit, kind=label, members=members,
                             single_ad=s.loss_gradient[n] / nu, value=g.value,
                             value_se=g.value_std_error,
                             first=g.first_order[n], first_se=g.first_order_std_error[n],
                             zeroth=g.zeroth_order[n], zeroth_se=g.zeroth_order_std_error[n],
                             combined=g.gradient[n], combined_se=g.std_error[n],
                             weight=g.weight[n], agree=g.agree[n], secant=g.secant[n],
                             secant_se=g.secant_std_error[n], seconds=g.seconds,
                             check_seconds=g.check_seconds, forward_seconds=forward,
                             first_compile_seconds=t1 - t0))
            print(rows[-1], flush=True)


def part_clamp(rows):
    nu = 0.01
    steps = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6)
    spread_case = coarse()
    p = with_nu(spread_case, nu)
    hit_hard, _ = impact_step(spread_case, p)
    # the seed spread: the hard clamp's loss over 16 start jitters of 1e-6 dx
    g = jaxsph.ensemble_gradient(spread_case, window_loss(hit_hard, 20), p,
                                 n_steps=hit_hard + 20, members=16, spread=1e-7)
    seed_spread = float(np.std(g.member_values, ddof=1))
    for clamp, width in (("hard", None), ("smooth", 1e-4), ("smooth", 1e-3), ("smooth", 1e-2)):
        case = coarse(clamp, width)
        p = with_nu(case, nu)
        hit, omega = impact_step(case, p)
        s = jaxsph.sensitivity(case, p, n_steps=hit_hard + 20, wrt=("viscosity",),
                               loss=window_loss(hit_hard, 20), secant_steps=steps)
        rows.append(dict(part="clamp", clamp=clamp, width=width, nu=nu, impact=hit,
                         loss=s.loss_value, ad=s.loss_gradient["viscosity"] / nu,
                         fd=[float(v) / nu for v in s.loss_secants["viscosity"]],
                         fd_error=[float(e) for e in s.loss_secant_error["viscosity"]],
                         steps=list(steps), peak_omega=float(np.max(omega)),
                         mean_omega_400=float(np.mean(omega)),
                         seed_spread=seed_spread, hard_impact=hit_hard))
        print(rows[-1], flush=True)


def part_horizon(rows):
    case = coarse()
    for nu in (0.0, 1e-6, 0.002, 0.02):
        p = with_nu(case, nu)
        hit, _ = impact_step(case, p)
        wrt = ("stiffness", "wheel_inertia") if nu == 0 else (
            "viscosity", "stiffness", "wheel_inertia")
        s = jaxsph.sensitivity(case, p, n_steps=hit + 160, wrt=wrt)
        rows.append(dict(part="horizon", nu=nu, impact=hit,
                         horizon={n: s.horizon[n] for n in wrt},
                         rough_step={n: s.rough_step[n] for n in wrt},
                         rate={n: s.median_growth_rate(n) for n in wrt},
                         trusted_steps=s.trusted_steps, by=s.trusted_by()))
        print(rows[-1], flush=True)


def fmt(x, d=3):
    return "–" if x is None else f"{x:.{d}g}"


def markdown(rows):
    out = []
    diag = [r for r in rows if r["part"] == "diagnostic"]
    if diag:
        out += ["| ν (m²/s) | impact | window | AD dL/dν | FD 1e-2 / 1e-3 / 1e-4 | error at 1e-4 "
                "| loss_trusted | rough step | horizon |",
                "| ---: | ---: | ---: | ---: | --- | ---: | --- | ---: | ---: |"]
        for r in diag:
            out.append(f"| {r['nu']:g} | {r['impact']} | {r['window']} | {fmt(r['ad'])} | "
                       + " / ".join(fmt(v) for v in r["fd"]) + f" | {fmt(r['fd_error'][-1], 2)} | "
                       f"{r['loss_trusted']} | {fmt(r['rough_step'])} | {fmt(r['horizon'])} |")
        out.append("")
    ens = [r for r in rows if r["part"] == "ensemble"]
    if ens:
        out += ["| ν | ensemble | one run's AD | first order | zeroth order | combined (α) | "
                "secant of the mean over ±2 % | combined vs secant | wall (fwd run) |",
                "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for r in ens:
            rel = abs(r["combined"] - r["secant"]) / abs(r["secant"])
            out.append(f"| {r['nu']:g} | {r['kind']}, {r['members']} | {fmt(r['single_ad'])} | "
                       f"{fmt(r['first'])} ± {fmt(r['first_se'], 2)} | {fmt(r['zeroth'])} ± "
                       f"{fmt(r['zeroth_se'], 2)} | {fmt(r['combined'])} ± "
                       f"{fmt(r['combined_se'], 2)} ({r['weight']:.2f}) | {fmt(r['secant'])} ± "
                       f"{fmt(r['secant_se'], 2)} | {rel:.0%} | {r['seconds']:.0f} s + "
                       f"{r['check_seconds']:.0f} s ({r['forward_seconds']:.2f} s) |")
        out.append("")
    cl = [r for r in rows if r["part"] == "clamp"]
    if cl:
        out += ["| clamp | impact | loss | AD dL/dν | FD 1e-2 / … / 1e-6 | error 1e-4 / 1e-6 | "
                "peak ω | mean ω (400 steps) |",
                "| --- | ---: | ---: | ---: | --- | --- | ---: | ---: |"]
        for r in cl:
            name = "hard" if r["clamp"] == "hard" else f"smooth ε = {r['width']:g}"
            out.append(f"| {name} | {r['impact']} | {r['loss']:.4f} | {fmt(r['ad'])} | "
                       + " / ".join(fmt(v) for v in r["fd"]) + f" | {fmt(r['fd_error'][2], 2)} / "
                       f"{fmt(r['fd_error'][4], 2)} | {r['peak_omega']:.3f} | "
                       f"{r['mean_omega_400']:.4f} |")
        out.append(f"\nseed spread (hard, 16 jitters of 1e-6 dx): std of the loss "
                   f"{cl[0]['seed_spread']:.4f}\n")
    hz = [r for r in rows if r["part"] == "horizon"]
    if hz:
        out += ["| ν | impact | horizon ν / k / I (steps after impact) | rough step ν / k / I | "
                "trusted_steps (by) |", "| ---: | ---: | --- | --- | --- |"]
        for r in hz:
            names = ("viscosity", "stiffness", "wheel_inertia")
            out.append(f"| {r['nu']:g} | {r['impact']} | "
                       + " / ".join(fmt(r["horizon"].get(n, "n/a")) if n in r["horizon"]
                                    else "n/a" for n in names) + " | "
                       + " / ".join(fmt(r["rough_step"].get(n)) if n in r["rough_step"]
                                    else "n/a" for n in names)
                       + f" | {fmt(r['trusted_steps'])} ({r['by']}) |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=("all", "diagnostic", "ensemble", "clamp", "horizon"),
                    default="all")
    ap.add_argument("--members", type=int, default=32)
    ap.add_argument("--spread", type=float, default=0.02,
                    help="the ensemble's relative spread σ (the check is always ±2 %%)")
    ap.add_argument("--nu", type=float, nargs="*", default=[0.002, 0.01, 0.02],
                    help="viscosities of the ensemble part")
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    rows = []
    parts = ("diagnostic", "clamp", "horizon", "ensemble") if args.part == "all" else (args.part,)
    for part in parts:
        if part == "ensemble":
            part_ensemble(rows, args.members, args.spread, tuple(args.nu))
        else:
            globals()[f"part_{part}"](rows)
        tag = "" if args.part == "all" else f"_{args.part}"
        if part == "ensemble" and (args.spread != 0.02 or args.members != 32):
            tag += f"_m{args.members}_s{args.spread:g}"
        (OUT / f"gradient_roughness{tag}.json").write_text(json.dumps(rows, indent=1))
        write_result(f"gradient_roughness{tag}", markdown(rows))  # docs/results/, for the docs
    print(markdown(rows))


if __name__ == "__main__":
    main()
