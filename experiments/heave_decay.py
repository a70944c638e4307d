"""Heave free decay of a floating box in 2D: its natural period and damping.

A box (beam B, height H, density ρ_b: draft d = (ρ_b/ρ)·H) is released ``lift`` above its
draft in still water (a tank 10 beams wide, so that the radiated waves return late) and heaves. A damped
oscillation about a slowly drifting level (the tank's sloshing) is fitted to the centre's
height over the first 1.5 s: the natural period T_n and the damping ratio ζ. The hydrostatic spring is ρ g B, so
T_n = 2π √((m + a₃₃)/(ρ g B)); the added mass the period implies, C₃₃ = a₃₃/(ρ B d), is
printed beside T₀ = 2π √(m/(ρ g B)) (no added mass).

Not yet compared with a published reference: tabulated heave added masses of a 2D
rectangle (e.g. Vugts 1968) depend on the frequency and on the tank's confinement, and no
such table is held here (issue 26's note says what remains).

    python experiments/heave_decay.py            # dx 0.01, B 0.2 m, H 0.1 m, ρ_b 500

Writes experiments/results/heave_decay.json.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

import jaxsph

RESULTS = Path(__file__).parent / "results"


def decay(dx=0.01, beam=0.2, height=0.1, density=500.0, lift=0.01, width=2.0, fill=0.4,
          t_end=1.5, viscosity=1e-6, window=1.5):
    draft = density / 1000.0 * height
    c = [0.5 * width, fill - draft + 0.5 * height + lift]
    case = jaxsph.hydrostatic_tank(2, dx, width=width, fill=fill, viscosity=viscosity, bodies=[
        {"lower": [c[0] - beam / 2, c[1] - height / 2],
         "upper": [c[0] + beam / 2, c[1] + height / 2], "density": density}])
    n = int(round(t_end / case.config.dt))
    start = time.perf_counter()
    _, obs = jaxsph.rollout(case, n_steps=n)
    wall = time.perf_counter() - start
    t = np.asarray(obs.time)
    y = np.asarray(obs.body_position)[:, 0, 1]
    # A damped oscillation about a slowly drifting level (the tank's sloshing, much slower):
    # y = y0 + s·t + A e^(−ζ ω t) cos(ω √(1 − ζ²) t + φ), fitted over the first ``window`` s.
    from scipy.optimize import curve_fit

    sel = t <= window

    def model(t, y0, s, a, zeta, omega, phi):
        return y0 + s * t + a * np.exp(-zeta * omega * t) * np.cos(
            omega * np.sqrt(max(1 - zeta * zeta, 1e-9)) * t + phi)

    omega0 = 2 * math.pi / (2 * math.pi * math.sqrt(density * beam * height
                                                   / (1000.0 * 9.81 * beam)) * 1.5)
    p0 = (y[sel][-1], 0.0, lift, 0.1, omega0, 0.0)
    (y0, slope, amp, zeta, omega, phi), _ = curve_fit(model, t[sel], y[sel], p0=p0,
                                                      maxfev=20000)
    fitted = model(t[sel], y0, slope, amp, zeta, omega, phi)
    residual = float(np.sqrt(np.mean((fitted - y[sel]) ** 2)) / abs(amp))
    tn = 2 * math.pi / omega  # the undamped natural period
    mass = density * beam * height
    spring = 1000.0 * 9.81 * beam
    added = spring * tn**2 / (4 * math.pi**2) - mass
    return {"dx": dx, "beam": beam, "height": height, "density": density, "lift": lift,
            "n_fluid": case.n_fluid, "steps": n, "period_s": tn,
            "damped_period_s": tn / math.sqrt(max(1 - zeta * zeta, 1e-9)),
            "period_no_added_mass_s": 2 * math.pi * math.sqrt(mass / spring),
            "added_mass_coefficient": added / (1000.0 * beam * draft), "damping_ratio": zeta,
            "fit_residual": residual, "series": {"t": t[::5].tolist(), "y": y[::5].tolist()},
            "wall_s": wall}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dx", type=float, default=0.01)
    ap.add_argument("--t-end", type=float, default=1.5)
    args = ap.parse_args(argv)
    row = decay(args.dx, t_end=args.t_end, window=args.t_end)
    print(f"dx {args.dx:g}: T_n {row['period_s']:.3f} s (damped {row['damped_period_s']:.3f} "
          f"s; T0 without added mass {row['period_no_added_mass_s']:.3f} s; implied C33 "
          f"{row['added_mass_coefficient']:.2f}), damping ratio {row['damping_ratio']:.3f}, "
          f"fit residual {row['fit_residual']:.1%} of the amplitude ({row['n_fluid']} fluid, "
          f"{row['steps']} steps, {row['wall_s']:.0f} s)")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "heave_decay.json").write_text(json.dumps(row, indent=1))


if __name__ == "__main__":
    main()
