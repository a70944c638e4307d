"""Lid-driven cavity at Re = 100 against Ghia, Ghia & Shin (1982): centreline velocities.

    python experiments/cavity.py                      # 50 × 50, ν = 0.01, 2 and 10 iterations
    python experiments/cavity.py --cells 40 --t-end 20 --iterations 2

Unit cavity, U_lid = 1 m/s, ν = 0.01 m²/s (Re = 100), ``jaxsph.scenes.cavity.lid_driven_cavity``
with its defaults (iterative SESPH, cubic spline H = 2·dx, pressure_clamp='none', float32)
but 2 pressure iterations instead of 10 (``--iterations``; by default the run is made with
2 and then with the builder's 10, to compare): at the small viscous time step
(dt = 0.1·dx²/ν) ten iterations correct each step's whole density error, the summation
density's particle-disorder error included, and that per-step correction damps the vortex
(the table this writes compares the two; with 10 iterations, halving dt weakened the vortex
further), while 2 iterations keep the mean density error below 1 %.
Every ``--sample`` seconds the velocity along the vertical centreline (u at x = L/2) and the
horizontal one (v at y = L/2) is read by Shepard interpolation over fluid particles and wall
samples (the walls carry their own velocity: the lid's U_lid, the rest 0) with the kernel of
the run.

Steady state: the run is cut into windows of ``--window`` seconds (2 s: 2 turnover times of
the lid); it is steady once, for two windows in a row, the window means of both centreline
profiles (at Ghia's points) changed by less than ``--tol``·U_lid (0.02) at every point from
the window before, and the kinetic energy's window mean by less than 3 % (after at least
``--t-min`` = 20 s). Those bounds are the level at which the particle noise of a 2 s mean
fluctuates (at 50 × 50 it keeps ~0.01–0.02 U_lid and ~1–3 % in KE however long one runs), so
it detects the end of the spin-up, not convergence to round-off. The mean of the last two
windows (4 s) is compared with Ghia at the tabulated interior points (0 < y < 1, 0 < x < 1;
the end points are the wall values): the script prints the largest deviations of u and v,
dx, particles, steps and wall time, and writes ``experiments/figures/cavity_re100.png`` (of
the first ``--iterations``) and the table ``docs/results/cavity.md``; at the default
physics (any size) also validation.md's row, ``docs/results/validation_row_cavity.md``.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxsph.core.probes import shepard_sums
from jaxsph.run.analysis import reference_data
from jaxsph.run.rollout import rollout
from jaxsph.scenes.cavity import lid_driven_cavity

#: The validation issue's target: both centrelines within 0.05 U_lid of Ghia et al.
TOLERANCE = 0.05

DATA = reference_data()  # the package's copies of ../shared/data's tables
GHIA_U = "ghia_1982_cavity_u_vertical_centreline.csv"
GHIA_V = "ghia_1982_cavity_v_horizontal_centreline.csv"


def ghia(name: str, column: str, data=DATA) -> np.ndarray:
    """(K, 2) array of (coordinate, velocity/U_lid) from one of the Ghia tables (the
    coordinate is the table's second column, y or x; ``column`` e.g. 'u_Re100')."""
    lines = [ln for ln in (Path(data) / name).read_text().splitlines()
             if ln.strip() and not ln.startswith("#")]
    header = lines[0].split(",")
    rows = np.array([[float(c) for c in ln.split(",")] for ln in lines[1:]])
    return rows[:, [1, header.index(column)]]


def centrelines(case, state, y_u, x_v):
    """u at (L/2, y_u) and v at (x_v, L/2), m/s: Shepard interpolation over the fluid
    particles (volume m/ρ) and the wall samples (volume V_b, their prescribed velocity)."""
    L = case.geometry["cavity_size"]
    cfg = case.config
    mass = float(case.params.rest_density) * cfg.particle_volume
    x = jnp.concatenate([state.fluid.x, state.boundary.x])
    vol = jnp.concatenate([mass / state.fluid.rho, state.boundary.volume])
    v = jnp.concatenate([state.fluid.v, state.boundary.v])
    pts = jnp.concatenate([jnp.stack([jnp.full_like(y_u, 0.5 * L), y_u], 1),
                           jnp.stack([x_v, jnp.full_like(x_v, 0.5 * L)], 1)]).astype(x.dtype)
    den, num = shepard_sums(pts, x, vol, v, cfg.kernel, cfg.support_radius, cfg.dim)
    val = np.asarray(num / den[:, None])
    k = len(y_u)
    return val[:k, 0], val[k:, 1]


def run(cells: int, t_end: float, viscosity: float, lid_velocity: float, sample: float,
        window: float, tol: float, t_min: float = 20.0, **numerics):
    """Run to steady state (or ``t_end``); returns a dict of the results."""
    case = lid_driven_cavity(dim=2, dx=1.0 / cells, viscosity=viscosity,
                             lid_velocity=lid_velocity, **numerics)
    U, L = abs(lid_velocity), case.geometry["cavity_size"]
    ref_u, ref_v = ghia(GHIA_U, "u_Re100"), ghia(GHIA_V, "v_Re100")
    fine = np.linspace(0.0, L, 101)
    y_u = jnp.asarray(np.concatenate([ref_u[:, 0] * L, fine]))
    x_v = jnp.asarray(np.concatenate([ref_v[:, 0] * L, fine]))
    chunk = max(1, int(round(sample / case.config.dt)))
    per_window = max(1, int(round(window / (chunk * case.config.dt))))
    state, nbrs = case.state, case.neighbours
    samples_u, samples_v, ke, means, err_mean, err_max = [], [], [], [], [], []
    steady_at, passed, steps, t0 = None, 0, 0, time.perf_counter()
    while steps * case.config.dt < t_end - 1e-9:
        state, obs, nbrs = rollout(case, n_steps=chunk, state=state, neighbours=nbrs,
                                   checkpoint=False, return_neighbours=True)
        steps += chunk
        if not bool(np.all(obs.finite)):
            raise RuntimeError(f"the run blew up by t = {float(state.time):.3g} s")
        u, v = centrelines(case, state, y_u, x_v)
        samples_u.append(u / U)
        samples_v.append(v / U)
        ke.append(float(obs.kinetic_energy[-1]))
        err_mean.append(float(np.mean(obs.density_error_mean)))
        err_max.append(float(np.max(obs.density_error_max)))
        if len(samples_u) % per_window == 0:
            means.append((np.mean(samples_u[-per_window:], 0), np.mean(samples_v[-per_window:], 0),
                          np.mean(ke[-per_window:])))
            if len(means) >= 2:
                (u1, v1, e1), (u0, v0, e0) = means[-1], means[-2]
                k = len(ref_u)
                change = max(np.max(np.abs(u1[:k] - u0[:k])),
                             np.max(np.abs(v1[:len(ref_v)] - v0[:len(ref_v)])))
                print(f"t = {float(state.time):6.2f} s: window change {change:.4f} U_lid, "
                      f"KE {e1:.5g} ({(e1 - e0) / e0:+.2%})", flush=True)
                passed = passed + 1 if change < tol and abs(e1 - e0) < 0.03 * e0 else 0
                if passed >= 2 and float(state.time) >= t_min:
                    steady_at = float(state.time)
                    break
    wall = time.perf_counter() - t0
    last = samples_u[-2 * per_window:], samples_v[-2 * per_window:]
    u_mean, v_mean = np.mean(last[0], 0), np.mean(last[1], 0)
    k_u, k_v = len(ref_u), len(ref_v)
    inner_u = (ref_u[:, 0] > 0) & (ref_u[:, 0] < 1)
    inner_v = (ref_v[:, 0] > 0) & (ref_v[:, 0] < 1)
    dev_u = np.abs(u_mean[:k_u] - ref_u[:, 1])[inner_u]
    dev_v = np.abs(v_mean[:k_v] - ref_v[:, 1])[inner_v]
    return dict(case=case, steps=steps, wall=wall, steady_at=steady_at, t=float(state.time),
                ref_u=ref_u, ref_v=ref_v, fine=fine / L, u_fine=u_mean[k_u:], v_fine=v_mean[k_v:],
                u_at=u_mean[:k_u], v_at=v_mean[:k_v], dev_u=dev_u, dev_v=dev_v,
                density_error=(float(np.mean(err_mean)), float(np.max(err_max))),
                y_worst=ref_u[inner_u][np.argmax(dev_u), 0],
                x_worst=ref_v[inner_v][np.argmax(dev_v), 0], state=state)


def figure(r, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    case = r["case"]
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.8))
    ax[0].plot(r["u_fine"], r["fine"], "C0-", label="jaxsph")
    ax[0].plot(r["ref_u"][:, 1], r["ref_u"][:, 0], "ko", mfc="none", label="Ghia et al. 1982")
    ax[0].set(xlabel="u / U_lid at x = L/2", ylabel="y / L",
              title=f"vertical centreline: max |Δu| = {r['dev_u'].max():.3f} U_lid")
    ax[1].plot(r["fine"], r["v_fine"], "C0-", label="jaxsph")
    ax[1].plot(r["ref_v"][:, 0], r["ref_v"][:, 1], "ko", mfc="none", label="Ghia et al. 1982")
    ax[1].set(xlabel="x / L", ylabel="v / U_lid at y = L/2",
              title=f"horizontal centreline: max |Δv| = {r['dev_v'].max():.3f} U_lid")
    for a in ax[:2]:
        a.grid(alpha=0.3)
        a.legend()
    x = np.asarray(r["state"].fluid.x)
    speed = np.linalg.norm(np.asarray(r["state"].fluid.v), axis=1) / abs(case.geometry["lid_velocity"])
    sc = ax[2].scatter(x[:, 0], x[:, 1], c=speed, s=4, cmap="viridis", vmin=0, vmax=1)
    ax[2].set(aspect="equal", xlim=(0, 1), ylim=(0, 1), xlabel="x / L", ylabel="y / L",
              title=f"|v| / U_lid at t = {r['t']:.1f} s")
    fig.colorbar(sc, ax=ax[2])
    fig.suptitle(f"Lid-driven cavity, Re = {case.geometry['reynolds_number']:.0f}: "
                 f"{case.n_fluid} particles (dx = L/{round(1 / case.config.dx)}), "
                 f"{r['steps']} steps, ν = {float(case.params.viscosity):g} m²/s, "
                 f"{getattr(case.config.solver, 'iterations', 1)} pressure iterations")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def results_table(runs) -> str:
    """A row per run (pressure iterations): size, length, the largest deviations."""
    lines = ["| pressure iterations | fluid | wall samples | dx | steps | t (s) | steady at (s) "
             "| max \\|Δu\\| / U_lid (at y) | max \\|Δv\\| / U_lid (at x) "
             "| density error mean, max | wall s |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for it, r in runs.items():
        case = r["case"]
        lines.append(f"| {it} | {case.n_fluid} | {case.n_boundary} | L/{round(1 / case.config.dx)} "
                     f"| {r['steps']} | {r['t']:.1f} | "
                     + (f"{r['steady_at']:.1f}" if r["steady_at"] else "not reached")
                     + f" | {r['dev_u'].max():.3f} ({r['y_worst']:.3f}) | {r['dev_v'].max():.3f} "
                     f"({r['x_worst']:.3f}) | {r['density_error'][0]:.2%}, "
                     f"{r['density_error'][1]:.2%} | {r['wall']:.0f} |")
    return "\n".join(lines)


def validation_row(runs) -> str:
    """validation.md's row: the centrelines' deviations per iteration count, the verdict."""
    from common import stamp  # here, not at the top: tests/test_cavity.py loads this file
    first = next(iter(runs.values()))
    case = first["case"]
    cells = round(1 / case.config.dx)
    size = "; ".join(f"{it} iterations: {r['t']:.0f} s, {r['steps']} steps, {r['wall']:.0f} s"
                     for it, r in runs.items())
    measured = "; ".join(f"max \\|Δu\\| = {r['dev_u'].max():.3f}, max \\|Δv\\| = "
                         f"{r['dev_v'].max():.3f} U_lid with {it} pressure iterations"
                         + ("" if r["steady_at"] else " (not steady)") for it, r in runs.items())
    met = [str(it) for it, r in runs.items()
           if max(r["dev_u"].max(), r["dev_v"].max()) <= TOLERANCE]
    missed = [str(it) for it in runs if str(it) not in met]
    verdict = "; ".join(([f"**met** with {' and '.join(met)} iterations"] if met else [])
                        + ([f"**not met** with {' and '.join(missed)}"] if missed else []))
    return (f"| lid-driven cavity, Re = {case.geometry['reynolds_number']:.0f}, {cells} × {cells} "
            f"({case.n_fluid} fluid + {case.n_boundary} wall samples, "
            f"{case.state.fluid.x.dtype}), to steady state ({size}) | {measured} "
            f"| Ghia, Ghia & Shin 1982 centrelines (≤ {TOLERANCE:g} U_lid: {verdict}) "
            f"| {stamp()} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", type=int, default=50, help="particles across the cavity")
    ap.add_argument("--t-end", type=float, default=40.0, help="longest run, s")
    ap.add_argument("--viscosity", type=float, default=0.01, help="ν, m²/s (Re = 1/ν)")
    ap.add_argument("--lid-velocity", type=float, default=1.0)
    ap.add_argument("--sample", type=float, default=0.1, help="s between profile readings")
    ap.add_argument("--window", type=float, default=2.0, help="averaging window, s")
    ap.add_argument("--tol", type=float, default=0.02,
                    help="steady once window means change by less than this × U_lid")
    ap.add_argument("--t-min", type=float, default=20.0, help="shortest run, s")
    ap.add_argument("--iterations", type=int, nargs="+", default=[2, 10],
                    help="sesph pressure iterations, one run each (the figure: the first)")
    ap.add_argument("--kernel", default=None)
    ap.add_argument("--out", default=str(Path(__file__).parent / "figures" / "cavity_re100.png"))
    args = ap.parse_args()
    from common import write_result  # see validation_row
    runs = {}
    for iterations in args.iterations:
        numerics = {k: v for k, v in (("iterations", iterations), ("kernel", args.kernel))
                    if v is not None}
        r = runs[iterations] = run(args.cells, args.t_end, args.viscosity, args.lid_velocity,
                                   args.sample, args.window, args.tol, args.t_min, **numerics)
        report(r, args.cells, iterations)
    figure(runs[args.iterations[0]], Path(args.out))
    print(f"wrote {args.out}")
    print(f"wrote {write_result('cavity', results_table(runs))}")
    default = ap.parse_args([])  # the row states the size, length and iterations it ran
    if all(getattr(args, k) == getattr(default, k) for k in vars(args)
           if k not in ("out", "cells", "t_end", "t_min", "iterations")):
        print(f"wrote {write_result('validation_row_cavity', validation_row(runs), row=True)}")


def report(r, cells, iterations):
    """Print one run's numbers."""
    case = r["case"]
    print(f"{iterations} pressure iterations: dx = {case.config.dx:.4g} m (L/{cells}), "
          f"{case.n_fluid} fluid particles, "
          f"{case.n_boundary} wall samples ({case.geometry['n_lid_samples']} in the lid), "
          f"dt = {case.config.dt:.4g} s, {r['steps']} steps to t = {r['t']:.2f} s, wall time "
          f"{r['wall']:.0f} s, ν = {float(case.params.viscosity):g} m²/s, "
          f"{case.state.fluid.x.dtype}")
    print(f"density error (ρ*/ρ0 − 1)⁺: mean {r['density_error'][0]:.3%}, max "
          f"{r['density_error'][1]:.2%} over the run")
    print("steady state: " + (f"reached at t = {r['steady_at']:.1f} s" if r["steady_at"]
                              else f"not reached by t = {r['t']:.1f} s"))
    print(f"max |u − u_Ghia| = {r['dev_u'].max():.4f} U_lid (at y = {r['y_worst']:.4f}), "
          f"max |v − v_Ghia| = {r['dev_v'].max():.4f} U_lid (at x = {r['x_worst']:.4f}); "
          f"target ≤ {TOLERANCE:g}")
    for (y, ug), u in zip(r["ref_u"], r["u_at"]):
        print(f"  y = {y:.4f}: u = {u:+.4f}  Ghia {ug:+.4f}")
    for (x, vg), v in zip(r["ref_v"], r["v_at"]):
        print(f"  x = {x:.4f}: v = {v:+.4f}  Ghia {vg:+.4f}", flush=True)


if __name__ == "__main__":
    main()
