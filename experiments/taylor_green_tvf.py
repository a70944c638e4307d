"""The Taylor–Green vortex at Re = 100 with the transport-velocity formulation (TVF, Adami, Hu
& Adams 2013; ``Config.transport_velocity``) against plain SPH and particle shifting: the
kinetic-energy decay rate against 16π²/Re (``scenes.vortex.energy_decay_rate``).

    .venv/bin/python experiments/taylor_green_tvf.py [N] [t_end]    (default 50, 0.6 s)

``scenes.vortex.taylor_green`` with its defaults (unit periodic box, U = 1 m/s, ν = 0.01 m²/s,
jittered square lattice, pressure_clamp='none', float64) apart from the settings compared:
kernel (cubic spline H = 2dx, Wendland C2 H = 3dx) and solver (iterative SESPH with its
default 10 iterations, with 3, and for the cubic spline the basic explicit solver, whose
weakly compressible setting — c = 10U, dt at the sound-speed limit — is Adami et al.'s;
the basic solver with Wendland C2 gains energy with or without TVF) × {plain (shifting 0), shifting
``DEFAULT_SHIFTING``, TVF p_b = ``DEFAULT_TRANSPORT_VELOCITY``·k (shifting 0)}. The rate is
fitted to log E over FIT_START ≤ t ≤ t_end (as in experiments/taylor_green.py); the column
"0.1–0.5" is the fit over 0.1 ≤ t ≤ 0.5 s (tests/test_taylor_green.py's window).

Prints the table and writes it to docs/results/taylor_green_tvf.md (the docs include it);
at the default size (50 × 50 to 0.6 s) also validation.md's Taylor–Green row,
docs/results/validation_row_taylor_green.md (``experiments/taylor_green.py`` draws the
figure).
"""
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxsph  # noqa: E402
from common import stamp, write_result
from jaxsph.core.transport import DEFAULT_TRANSPORT_VELOCITY  # noqa: E402
from jaxsph.scenes.vortex import DEFAULT_SHIFTING, energy_decay_rate, taylor_green  # noqa: E402

#: The fit leaves out the start-up (the jittered start settles within ~0.2 s).
FIT_START = 0.2
#: The validation issue's target: the decay rate within 5 % of 16π²/Re.
TOLERANCE = 0.05
SOLVERS = (("cubic", "sesph (10 it.)", {}),
           ("cubic", "sesph (3 it.)", {"iterations": 3}),
           ("cubic", "basic", {"solver": "basic"}),
           ("wendland", "sesph (10 it.)", {"kernel": "wendland"}),
           ("wendland", "sesph (3 it.)", {"kernel": "wendland", "iterations": 3}))
VARIANTS = (("plain", {"shifting": 0.0}),
            (f"shifting {DEFAULT_SHIFTING:g}", {"shifting": DEFAULT_SHIFTING}),
            (f"TVF {DEFAULT_TRANSPORT_VELOCITY:g}·k",
             {"shifting": 0.0, "transport_velocity": DEFAULT_TRANSPORT_VELOCITY}))


def fitted(t, ke, lo, hi):
    keep = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    return -np.polyfit(t[keep], np.log(ke[keep]), 1)[0]


def run(n, t_end, settings):
    case = taylor_green(dx=1.0 / n, **settings)
    steps = int(round(t_end / case.config.dt))
    t0 = time.perf_counter()
    _, obs = jaxsph.rollout(case, n_steps=steps)
    ke = np.asarray(obs.kinetic_energy)
    wall = time.perf_counter() - t0
    t = np.asarray(obs.time)
    theory = energy_decay_rate(float(case.params.viscosity))
    finite = bool(np.all(np.asarray(obs.finite)))
    return dict(ratio=fitted(t, ke, FIT_START, t_end) / theory,
                ratio_test=fitted(t, ke, 0.1, 0.5) / theory if t_end >= 0.5 else np.nan,
                steps=steps, dt=case.config.dt, wall=wall, finite=finite,
                k=float(case.params.stiffness),
                density_error=float(np.max(np.asarray(obs.density_error_max))))


def validation_row(n, t_end, results) -> str:
    """validation.md's Taylor–Green row from {(kernel, solver name, variant name): run}."""
    shifting, tvf = VARIANTS[1][0], VARIANTS[2][0]

    def cell(variant, key):
        return ", ".join(f"{k} {s} {r[key]:.3f}" + ("" if r["finite"] else " (blew up)")
                         for (k, s, v), r in results.items() if v == variant)

    met = [f"{k} {s}" for (k, s, v), r in results.items()
           if v == tvf and r["finite"] and abs(r["ratio"] - 1) <= TOLERANCE]
    missed = [f"{k} {s} ({100 * (r['ratio'] - 1):+.0f} %)" for (k, s, v), r in results.items()
              if v == tvf and not (r["finite"] and abs(r["ratio"] - 1) <= TOLERANCE)]
    verdict = ("; ".join(([f"**met** with the transport velocity for {', '.join(met)}"] if met
                          else []) + ([f"**not met** for {', '.join(missed)}"] if missed else []))
               or "**not met**")
    return (f"| 2D Taylor–Green vortex, Re = 100, periodic 1 × 1, {n} × {n} ({n * n} particles), "
            "builder defaults (0.1 dx jittered start), float64 | kinetic-energy decay rate / "
            f"16π²ν; with particle shifting ({shifting}), fitted over 0.1–0.5 s: "
            f"{cell(shifting, 'ratio_test')}; with the transport velocity ({tvf}, no shifting), "
            f"fitted over {FIT_START:g}–{t_end:g} s: {cell(tvf, 'ratio')}; plain SPH over "
            f"{FIT_START:g}–{t_end:g} s: {cell('plain', 'ratio')} (Wendland with the basic "
            "solver gains energy: not run) | 16π²/Re "
            f"(±{TOLERANCE * 100:g} %: {verdict}) | {stamp()}; the figure: "
            "`python experiments/taylor_green.py [N] [t_end]` (default 30, 0.6) |")


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    t_end = float(sys.argv[2]) if len(sys.argv) > 2 else 0.6
    probe = taylor_green(dx=1.0 / 10).config
    correction = getattr(probe, "viscosity_correction", "(no such setting)")
    head = (f"Taylor–Green vortex, Re = 100, {n}×{n} particles, float64, t_end = {t_end} s; "
            f"rate/theory of E(t) fitted over t ≥ {FIT_START} s (error = rate/theory − 1); "
            f"builder defaults otherwise (viscosity_correction = {correction!r})")
    lines = [head, "",
             "| kernel | solver | variant | steps | dt (s) | k (Pa) | rate/theory | error "
             "| 0.1–0.5 s | max ρ err | wall (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    print(head)
    results = {}
    for kernel, solver_name, solver in SOLVERS:
        for name, variant in VARIANTS:
            r = results[kernel, solver_name, name] = run(n, t_end, {**solver, **variant})
            ok = "" if r["finite"] else " (blew up)"
            row = (f"| {kernel} | {solver_name} | {name}{ok} | {r['steps']} | {r['dt']:.3g} "
                   f"| {r['k']:.3g} | {r['ratio']:.4f} | {r['ratio'] - 1:+.1%} | {r['ratio_test']:.4f} "
                   f"| {r['density_error']:.2%} | {r['wall']:.1f} |")
            lines.append(row)
            print(row, flush=True)
    print(f"wrote {write_result('taylor_green_tvf', chr(10).join(lines))}")
    if (n, t_end) == (50, 0.6):  # the size validation.md's row describes
        row = validation_row(n, t_end, results)
        print(f"wrote {write_result('validation_row_taylor_green', row, row=True)}")


if __name__ == "__main__":
    main()
