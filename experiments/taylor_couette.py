"""Circular Couette flow: the torque on a rotating inner cylinder and the velocity across the
gap against the exact steady flow u(r) = Ar + B/r, torque 4πμωR1²R2²/(R2² − R1²).

    python experiments/taylor_couette.py                      # the matrix below (~20 min)
    python experiments/taylor_couette.py --kernels cubic --lattices rings --reynolds 0.5
    python experiments/taylor_couette.py --stiffness sesph    # the iterative solver's stiff default

The case is ``jaxsph.scenes.taylor_couette`` with its defaults (R1 = 1 mm, R2 = 2 mm,
ω = 5 rad/s, 16 fluid rings across the gap, layered samples on both cylinders, no gravity,
pressure_clamp 'none', a sound speed 10× ωR1, float64); the Reynolds number ωR1(R2 − R1)/ν
is set by ν. Each run goes ``--viscous-times`` viscous times (R2 − R1)²/ν (1: the slowest
start-up mode has decayed to e^(−π²) = 5e-5) and reports, over the last tenth:

- the torque on the inner cylinder (the wheel's ``wheel_torque``: pressure + viscous) as a
  ratio to the analytic one, and its pressure/viscous split;
- the torque on the outer cylinder (``jaxsph.run.loads.boundary_loads``, the mean over the
  states at the last five chunk ends), which a steady flow makes equal and opposite;
- the tangential velocity of every particle against u(r): the largest and the rms deviation
  as a fraction of ωR1, and the largest deviation of the ring means (the profile without
  the particles' own noise).

Writes ``experiments/figures/taylor_couette.png`` (profile and torque history of the first
run), ``experiments/out/taylor_couette.json`` and the table ``docs/results/taylor_couette.md``
(the docs include it); the default matrix also writes validation.md's row,
``docs/results/validation_row_taylor_couette.md``.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from jaxsph.run.loads import boundary_loads  # noqa: E402
from jaxsph.run.rollout import rollout  # noqa: E402
from jaxsph.scenes.numerics import Numerics  # noqa: E402
from jaxsph.scenes.taylor_couette import taylor_couette, taylor_couette_profile  # noqa: E402
from common import stamp, write_result

HERE = Path(__file__).resolve().parent
#: ν of each Reynolds number at the default ω R1 (R2 − R1) = 5e-6 m²/s.
VISCOSITY = {0.5: 1e-5, 10.0: 5e-7}
CHUNKS = 20
#: The validation issue's targets: torque within 5 %, u_θ(r) within 3 % of ωR1.
TORQUE_TOLERANCE, PROFILE_TOLERANCE = 0.05, 0.03
#: States (chunk ends) over which the outer cylinder's torque is averaged: the last five.
OUTER_STATES = 5


def measure(case, state) -> dict:
    """Tangential velocity against u(r) and the per-ring means, from one state."""
    g = case.geometry
    r1, r2, w = g["inner_radius"], g["outer_radius"], g["wheel_omega"]
    x, v = np.asarray(state.fluid.x), np.asarray(state.fluid.v)
    r = np.linalg.norm(x, axis=1)
    ut = (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0]) / r
    ua = taylor_couette_profile(r, r1, r2, w)
    scale = abs(w) * r1
    edges = np.linspace(r1, r2, g["rings"] + 1)
    ring = np.clip(np.digitize(r, edges) - 1, 0, g["rings"] - 1)
    rings = [[float(r[ring == k].mean()), float(ut[ring == k].mean() / scale),
              float(ua[ring == k].mean() / scale)] for k in range(g["rings"]) if
             np.any(ring == k)]
    return {"profile_max": float(np.max(np.abs(ut - ua)) / scale),
            "ring_max": max(abs(u - a) for _, u, a in rings),
            "profile_rms": float(np.sqrt(np.mean((ut - ua) ** 2)) / scale), "rings": rings,
            "r": r.tolist(), "u": (ut / scale).tolist()}


def run(kernel: str, lattice: str, reynolds: float, viscous_times: float = 1.0,
        stiffness: str = "soft", **settings) -> dict:
    """One run of the matrix: the numbers of the module note."""
    nu = VISCOSITY[reynolds]
    numerics = {}
    if stiffness == "sesph":  # the iterative solver's own default (gain 0.5 per iteration)
        probe = taylor_couette(kernel=kernel, viscosity=nu, dtype="float64", **settings)
        _, k = Numerics(kernel=kernel).resolve(2, probe.config.dx, probe.geometry["steady_speed"],
                                               1000.0, viscosity=nu, wheel_motion="prescribed")
        numerics["stiffness"] = k
    case = taylor_couette(kernel=kernel, viscosity=nu, lattice=lattice, dtype="float64",
                          **numerics, **settings)
    g = case.geometry
    n_total = int(round(viscous_times * g["viscous_time"] / case.config.dt))
    chunk = max(n_total // CHUNKS, 1)
    state, nbrs, torque, times = case.state, None, [], []
    t0 = time.perf_counter()
    finite = True
    outer = []
    for c in range(CHUNKS):
        state, obs, nbrs = rollout(case, case.params, chunk, state=state, neighbours=nbrs,
                                   checkpoint=False, return_neighbours=True)
        if c >= CHUNKS - OUTER_STATES:  # the outer wall's loads: a few states, averaged
            outer.append(boundary_loads(case, state)["walls"]["torque"])
        finite = finite and bool(np.all(np.asarray(obs.finite)))
        torque.append(np.stack([np.asarray(obs.wheel_torque),
                                np.asarray(obs.wheel_torque_pressure),
                                np.asarray(obs.wheel_torque_viscous)], -1))
        times.append(np.asarray(obs.time))
    wall = time.perf_counter() - t0
    torque, times = np.concatenate(torque), np.concatenate(times)
    tail = torque[-max(len(torque) // 10, 1):].mean(0) / g["torque_analytic"]
    out = {"kernel": kernel, "lattice": lattice, "reynolds": g["reynolds_number"],
           "inner_radius": g["inner_radius"], "outer_radius": g["outer_radius"],
           "viscosity": nu, "stiffness": float(case.params.stiffness),
           "stiffness_rule": stiffness, "correction": case.config.viscosity_correction,
           "n_fluid": case.n_fluid, "rings": g["rings"],
           "dx": case.config.dx, "dt": case.config.dt, "steps": chunk * CHUNKS,
           "torque_ratio": float(tail[0]), "torque_pressure_ratio": float(tail[1]),
           "torque_viscous_ratio": float(tail[2]),
           "outer_torque_ratio": float(np.mean(outer)) / g["torque_analytic"],
           "wall_s": wall, "finite": finite,
           "history": [times[::max(len(times) // 200, 1)].tolist(),
                       (torque[::max(len(times) // 200, 1), 0] / g["torque_analytic"]).tolist()],
           **measure(case, state), **settings}
    return out


def figure(results, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a, b) = plt.subplots(1, 2, figsize=(10.5, 4.2))
    for k, res in enumerate(results[:4]):
        label = f"{res['kernel']}, {res['lattice']}, Re {res['reynolds']:.2g}"
        a.plot(res["r"], res["u"], ".", ms=1.5, alpha=0.3, color=f"C{k}")
        rr = np.asarray(res["rings"])
        a.plot(rr[:, 0], rr[:, 1], "o", ms=3, color=f"C{k}",
               label=f"{label}: max |Δu| {res['profile_max']:.3f} ωR1")
        b.plot(res["history"][0], res["history"][1], color=f"C{k}",
               label=f"{label}: {res['torque_ratio']:.3f}")
    res = results[0]
    r1, r2 = res["inner_radius"], res["outer_radius"]
    ra = np.linspace(r1, r2, 200)
    a.plot(ra, taylor_couette_profile(ra, r1, r2, 1.0) / r1, "k-", lw=1,
           label="Ar + B/r (exact)")
    a.set_xlabel("r, m")
    a.set_ylabel("u_θ / ωR1")
    a.legend(fontsize=6)
    a.set_title("steady tangential velocity across the gap", fontsize=9)
    b.axhline(1.0, color="k", lw=0.8)
    b.set_xlabel("t, s")
    b.set_ylabel("torque on the inner cylinder / analytic")
    b.set_ylim(0, 2)
    b.legend(fontsize=6)
    b.set_title("torque history (pressure + viscous)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)


def table(results) -> str:
    rows = ["| kernel | start | Re | stiffness | viscosity correction | torque / analytic "
            "(pressure + viscous) | outer wall / analytic | profile max, rms; ring means max "
            "(ωR1) | N, steps | s |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        rows.append(
            f"| {r['kernel']} | {r['lattice']} | {r['reynolds']:.2g} | {r['stiffness_rule']} "
            f"({r['stiffness']:.3g} Pa) | {r['correction']} | {r['torque_ratio']:.3f} "
            f"({r['torque_pressure_ratio']:.3f} + {r['torque_viscous_ratio']:.3f}) | "
            f"{r['outer_torque_ratio']:.3f} | {r['profile_max']:.3f}, {r['profile_rms']:.3f}; "
            f"{r['ring_max']:.3f} | "
            f"{r['n_fluid']}, {r['steps']} | {r['wall_s']:.0f} |")
    return "\n".join(rows)


def validation_row(results) -> str:
    """validation.md's row from the default matrix (kernels × starts × Re): the torque, the
    outer wall's, the profile, and the verdicts against the issue's targets."""
    def label(r):
        return f"{r['kernel']} {r['lattice']} Re {r['reynolds']:.2g}"

    def span(values, fmt="{:.3f}"):
        lo, hi = min(values), max(values)
        return fmt.format(lo) if lo == hi else f"{fmt.format(lo)}–{fmt.format(hi)}"

    res = sorted({r["reynolds"] for r in results})
    r0 = results[0]
    torque = "; ".join(
        f"{k} {lat} " + " · ".join(f"{r['torque_ratio']:.3f}" for r in results
                                   if r["kernel"] == k and r["lattice"] == lat)
        for k in dict.fromkeys(r["kernel"] for r in results)
        for lat in dict.fromkeys(r["lattice"] for r in results))
    by_re = {re: [r for r in results if r["reynolds"] == re] for re in res}
    outer = "; ".join(f"Re {re:.2g}: {span([r['outer_torque_ratio'] for r in rs])}"
                      for re, rs in by_re.items())
    profile = "; ".join(
        f"Re {re:.2g}: particles {span([r['profile_max'] for r in rs])}, ring means "
        f"{span([r['ring_max'] for r in rs])}" for re, rs in by_re.items())
    ok_torque = [r for r in results if abs(r["torque_ratio"] - 1) <= TORQUE_TOLERANCE]
    ok_rings = [r for r in results if r["ring_max"] <= PROFILE_TOLERANCE]
    ok_particles = [r for r in results if r["profile_max"] <= PROFILE_TOLERANCE]

    def count(ok, key=None):
        missed = [r for r in results if r not in ok]
        text = f"**met** in {len(ok)} of {len(results)}" if ok else "**not met**"
        if missed and ok:
            text += "; **not met** " + ", ".join(
                label(r) + (f" ({r[key]:.3f})" if key else "") for r in missed)
        return text

    steps = sorted({r["steps"] for r in results})
    return (f"| circular Couette (Taylor–Couette), 2D, R2 = {r0['outer_radius'] / r0['inner_radius']:g}R1, "
            f"{len(r0['rings'])} rings across the gap ({r0['n_fluid']} fluid), Re = ωR1(R2 − R1)/ν "
            + " and ".join(f"{re:.2g}" for re in res) + ", "
            + " and ".join(dict.fromkeys(r["lattice"] for r in results))
            + f" starts, one viscous time ({span(steps, '{}')} steps), `taylor_couette` defaults (float64, viscosity_correction "
            f"`{r0['correction']}`, stiffness {r0['stiffness']:.3g} Pa) "
            f"| torque on the inner cylinder / exact, Re " + " · ".join(f"{re:.2g}" for re in res)
            + f": {torque} (pressure part ≤ "
            f"{max(abs(r['torque_pressure_ratio']) for r in results):.3f}); outer cylinder {outer}. "
            f"u_θ(r), max \\|Δu\\| / ωR1: {profile}. Without the correction and with the "
            "iterative solver's stiff default: the Taylor–Couette tables below "
            f"| 4πμωR1²R2²/(R2² − R1²), Ar + B/r (torque ±{TORQUE_TOLERANCE * 100:g} %: "
            f"{count(ok_torque, 'torque_ratio')}; profile ±{PROFILE_TOLERANCE * 100:g} % ωR1, ring "
            f"means: {count(ok_rings, 'ring_max')}; single particles: "
            f"{count(ok_particles, 'profile_max')}) "
            f"| {stamp()} (`--viscosity-correction none`, `--stiffness sesph`: the tables below) |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kernels", default="cubic,wendland")
    ap.add_argument("--lattices", default="rings,jittered")
    ap.add_argument("--reynolds", default="0.5,10", help="comma list of 0.5 and 10")
    ap.add_argument("--stiffness", default="soft", choices=("soft", "sesph"),
                    help="soft: the builder's (sound speed 10× ωR1); sesph: the iterative "
                         "solver's default (gain 0.5 per iteration)")
    ap.add_argument("--viscous-times", type=float, default=1.0)
    ap.add_argument("--wall-viscosity", default=None, choices=("adami", "sample"))
    ap.add_argument("--viscosity-correction", default=None, choices=("isotropic", "none"),
                    help="the builder's default is isotropic; none: the plain operator")
    ap.add_argument("--figure", default=str(HERE / "figures" / "taylor_couette.png"))
    ap.add_argument("--out", default=str(HERE / "out" / "taylor_couette"))
    args = ap.parse_args(argv)
    settings = {"wall_viscosity": args.wall_viscosity} if args.wall_viscosity else {}
    if args.viscosity_correction:
        settings["viscosity_correction"] = args.viscosity_correction
    results = []
    for kernel in args.kernels.split(","):
        for lattice in args.lattices.split(","):
            for re in (float(x) for x in args.reynolds.split(",")):
                r = run(kernel, lattice, re, args.viscous_times, args.stiffness, **settings)
                results.append(r)
                print(table([r]).splitlines()[-1], flush=True)
    print(table(results))
    if args.figure:  # '' for none
        figure(results, Path(args.figure))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    slim = [{k: v for k, v in r.items() if k not in ("r", "u")} for r in results]
    out.with_suffix(".json").write_text(json.dumps(slim, indent=1))
    write_result(out.stem, table(results))  # docs/results/<stem>.md, for the docs
    default = ap.parse_args([])
    if all(getattr(args, k) == getattr(default, k) for k in
           ("kernels", "lattices", "reynolds", "stiffness", "viscous_times", "wall_viscosity",
            "viscosity_correction", "out")):  # the default matrix: validation.md's row
        write_result("validation_row_taylor_couette", validation_row(results), row=True)


if __name__ == "__main__":
    main()
