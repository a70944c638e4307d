"""How far ahead can the wheel's gradients be trusted? AD vs central differences.

    python experiments/gradient_horizon.py                 # hard clamp, ~5 min on 2 cores
    python experiments/gradient_horizon.py --clamp both    # hard and smooth in one table
    python experiments/gradient_horizon.py --clamp both --dtypes float64   # ~half the time
    python experiments/gradient_horizon.py --default-case --clamp both --width 1e-3 1e-2
        # the dx 0.02 check, ~4 min per clamp

``--clamp`` picks the state equation's p ≥ 0 rule (``Config.pressure_clamp``: hard, smooth
of each width ``--width``, or both, each a row of the table).
``--default-case``: instead, the default 2D waterwheel (dx = 0.02 m, 5000 fluid particles,
float64); loss = mean ω over the last 10 steps of a run ending 20 steps after the surge
first turns the wheel; dω/dk by forward-mode AD vs central FD at relative steps 1e-3,
1e-4, 1e-6, 1e-8 (~4 min per clamp), and the flow change of the smooth clamp on it.

Case: the coarse 2D waterwheel (dx = 0.05 m, 800 fluid particles, ν = 1e-4 m²/s,
iterative SESPH). The rollout ends 10, 20, 40, 80 or 160 steps after the surge first
touches the wheel ("hit"). Two losses of ω: the mean over the last min(40, n − hit) steps
(window) and the last sample alone (late). For viscosity, stiffness and wheel inertia the
reverse-mode gradient is compared with central differences at relative steps
1e-3 … 1e-7 (float64) or 1e-2 … 1e-4 (float32); the table gives the best agreement
|AD − FD|/|AD| over those steps (FD that converges to AD as h shrinks shows AD is right;
FD that never settles means the loss is too rough for any finite difference). float32
AD is also compared with float64 AD (float32 FD is mostly round-off).
Writes experiments/out/gradient_horizon[_CLAMPS].{json,png} and the tables the docs include,
docs/results/gradient_horizon[_CLAMPS].md and (``--default-case``)
docs/results/gradient_horizon_default_CLAMPS.md, CLAMPS naming the clamps (e.g.
``hard_smooth``; a width other than 1e-3 is part of the name: ``smooth0.01``).
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # process-wide: scripts only, never the library
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxsph  # noqa: E402
from common import write_result  # noqa: E402

OUT = Path("experiments/out")
AFTER_HIT = (10, 20, 40, 80, 160)
#: The two losses of ω, as the tables name them.
LOSSES = {"window": "window mean ω", "late": "last ω only"}
NAMES = ("viscosity", "stiffness", "wheel_inertia")
STEPS = {"float64": (1e-3, 1e-4, 1e-5, 1e-6, 1e-7), "float32": (1e-2, 3e-3, 1e-3, 3e-4, 1e-4)}


def with_clamp(case, clamp, width):
    """``case`` with the state equation's clamp ``clamp`` (and width, for 'smooth')."""
    if clamp == "hard":
        return case
    return dataclasses.replace(case, config=dataclasses.replace(
        case.config, pressure_clamp=clamp, pressure_clamp_width=width))


def clamp_variants(clamps, widths):
    """[(label, clamp, width)]: 'hard', and 'smooth' once per width."""
    return [(c, c, None) if c == "hard" else (f"smooth ε = {w:g}", c, w)
            for c in clamps for w in ((None,) if c == "hard" else widths)]


def clamp_tag(variants) -> str:
    """The file-name part of these clamps: hard_smooth (width 1e-3), smooth0.01 otherwise."""
    return "_".join(c if c == "hard" or w == 1e-3 else f"{c}{w:g}" for _, c, w in variants)


def default_case(clamps, widths):
    """The issue's check: default 2D waterwheel, dx 0.02, float64, dω/dk at hit + 20."""
    variants = clamp_variants(clamps, widths)
    base = jaxsph.waterwheel(dim=2, dx=0.02, dtype=jnp.float64)
    _, obs, base.neighbours = jaxsph.rollout(base, n_steps=600, checkpoint=False,
                                             return_neighbours=True)
    hit = int(np.argmax(np.asarray(obs.wheel_angular_velocity) != 0))
    n = hit + 20
    rels = (1e-3, 1e-4, 1e-6, 1e-8)
    lines = [f"Default 2D waterwheel, dx = 0.02 m, float64, {base.n_fluid} fluid particles, "
             f"the surge first turns the wheel at step {hit}; loss ω̄ = mean ω over steps "
             f"{n - 10}–{n - 1}; AD = forward mode, FD = central differences at relative steps "
             "of k (in brackets: |FD − AD| / |AD|).", "",
             "| clamp | loss ω̄, rad/s | AD dω̄/dk | " + " | ".join(f"FD {r:g}" for r in rels)
             + " | density error (mean over run) |",
             "| --- |" + " ---: |" * (3 + len(rels))]
    for label, clamp, width in variants:
        case = with_clamp(base, clamp, width)

        def loss(k, case=case):
            _, o = jaxsph.rollout(case, dataclasses.replace(case.params, stiffness=k), n,
                                  checkpoint=False)
            return jnp.mean(o.wheel_angular_velocity[-10:]), jnp.mean(o.density_error_mean)

        k0 = case.params.stiffness
        f = jax.jit(lambda k: loss(k)[0])
        (val, err), (ad, _) = jax.jit(lambda k: jax.jvp(loss, (k,), (jnp.ones_like(k),)))(k0)
        fds = [float((f(k0 + r * k0) - f(k0 - r * k0)) / (2 * r * k0)) for r in rels]
        lines.append(f"| {label} | {float(val):.4f} | {float(ad):+.3e} | "
                     + " | ".join(f"{v:+.3e} ({abs(v - float(ad)) / abs(float(ad)):.0%})"
                                  for v in fds) + f" | {float(err):.2e} |")
        print(lines[-1], flush=True)
    print("\n".join(lines))
    print(f"wrote {write_result(f'gradient_horizon_default_{clamp_tag(variants)}', chr(10).join(lines))}")


def short(v: float) -> str:
    """A relative error to one digit: 0.8, 3e-6."""
    return f"{v:.1g}" if v >= 0.1 else f"{v:.0e}".replace("e-0", "e-")


def horizon_table(rows, runs, labels, dtypes) -> str:
    """The docs' tables: per dtype the best |AD − FD|/|AD| per (loss, parameter, clamp) and
    time after the hit; with both dtypes also float32 AD against float64 AD."""
    def pick(key, clamp, dtype_name, loss, name, a):
        return next(r[key] for r in rows if r["clamp"] == clamp and r["dtype"] == dtype_name
                    and r["loss"] == loss and r["param"] == name and r["after_hit"] == a)

    lines = []
    for dtype_name in dtypes:
        run = runs[labels[0], dtype_name]
        hits = sorted({runs[v, dtype_name]["hit"] for v in labels})
        lines += [f"Coarse 2D waterwheel, dx = 0.05 m, {run['fluid']} fluid particles, ν = "
                  f"{run['viscosity']:g} m²/s, dt = {1e3 * run['dt']:.2g} ms, {dtype_name}; the "
                  f"surge first touches the wheel (hit) at step "
                  + " / ".join(str(h) for h in hits) + (f" ({' / '.join(labels)})"
                                                       if len(hits) > 1 else "")
                  + "; best |AD − FD| / |AD| over the FD relative steps "
                  + ", ".join(f"{h:g}" for h in STEPS[dtype_name]) + ":", "",
                  "| loss, parameter | clamp | " + " | ".join(f"hit+{a}" for a in AFTER_HIT)
                  + " |", "| --- | --- |" + " ---: |" * len(AFTER_HIT)]
        for loss in ("window", "late"):
            for name in NAMES:
                for k, label in enumerate(labels):
                    vals = [pick("best_rel_error", label, dtype_name, loss, name, a)
                            for a in AFTER_HIT]
                    what = f"{LOSSES[loss]}, {name.replace('_', ' ')}" if k == 0 else ""
                    lines.append(f"| {what} | {label} | "
                                 + " | ".join(short(v) for v in vals) + " |")
        lines.append("")
    if "float32" in dtypes and "float64" in dtypes:
        lines += ["float32 AD against float64 AD (|AD₃₂ − AD₆₄| / |AD₆₄|; float32 FD is "
                  "mostly round-off):", "",
                  "| loss, parameter | clamp | " + " | ".join(f"hit+{a}" for a in AFTER_HIT)
                  + " |", "| --- | --- |" + " ---: |" * len(AFTER_HIT)]
        for loss in ("window", "late"):
            for name in NAMES:
                for k, label in enumerate(labels):
                    vals = [pick("rel_to_float64_ad", label, "float32", loss, name, a)
                            for a in AFTER_HIT]
                    what = f"{LOSSES[loss]}, {name.replace('_', ' ')}" if k == 0 else ""
                    lines.append(f"| {what} | {label} | "
                                 + " | ".join(short(v) for v in vals) + " |")
    return "\n".join(lines)


def main(clamps=("hard",), widths=(1e-3,), dtypes=("float64", "float32")):
    rows, runs = [], {}
    variants = clamp_variants(clamps, widths)
    for (label, clamp, width), dtype_name in ((v, d) for v in variants for d in dtypes):
        dtype = jnp.float64 if dtype_name == "float64" else jnp.float32
        case = with_clamp(jaxsph.waterwheel(dim=2, dx=0.05, viscosity=1e-4, dtype=dtype),
                          clamp, width)
        _, obs, case.neighbours = jaxsph.rollout(case, n_steps=400, checkpoint=False,
                                                 return_neighbours=True)  # also sizes the list
        hit = int(np.argmax(np.asarray(obs.wheel_angular_velocity) != 0))
        runs[label, dtype_name] = {"hit": hit, "fluid": case.n_fluid, "dt": case.config.dt,
                                   "viscosity": float(case.params.viscosity)}
        for after in AFTER_HIT:
            n, window = hit + after, min(40, after)

            def losses(params, n=n, window=window):
                _, o = jaxsph.rollout(case, params, n)
                w = o.wheel_angular_velocity
                return jnp.stack([jnp.mean(w[-window:]), w[-1]])

            f = jax.jit(losses)
            jac = jax.jacrev(losses)(case.params)
            p = case.params
            for name in NAMES:
                x0 = getattr(p, name)
                ad = np.asarray(getattr(jac, name), float)
                fds = []
                for rel in STEPS[dtype_name]:
                    h = jnp.asarray(rel * float(x0), dtype)
                    up = f(dataclasses.replace(p, **{name: x0 + h}))
                    down = f(dataclasses.replace(p, **{name: x0 - h}))
                    fds.append(np.asarray((up - down) / (2 * h), float))
                fds = np.array(fds)  # (steps, 2)
                for k, loss in enumerate(("window", "late")):
                    rel_err = np.abs(fds[:, k] - ad[k]) / max(abs(ad[k]), 1e-300)
                    rows.append({"clamp": label, "dtype": dtype_name, "after_hit": after, "steps": n,
                                 "loss": loss, "param": name, "ad": float(ad[k]),
                                 "fd": fds[:, k].tolist(), "best_rel_error": float(rel_err.min()),
                                 "fd_spread": float(np.ptp(fds[:, k]) / max(abs(ad[k]), 1e-300))})
                    r = rows[-1]
                    print(f"{label} {dtype_name} +{after:3d} steps {loss:6} {name:13} AD {r['ad']:+.4e}  "
                          f"best |AD−FD|/|AD| {r['best_rel_error']:.1e}", flush=True)
    # float32 FD is dominated by round-off; the float64 AD is the better yardstick for it
    for r in rows:
        if r["dtype"] == "float32" and "float64" in dtypes:
            ref = next(q["ad"] for q in rows if q["dtype"] == "float64" and q["loss"] == r["loss"]
                       and q["clamp"] == r["clamp"]
                       and q["param"] == r["param"] and q["after_hit"] == r["after_hit"])
            r["rel_to_float64_ad"] = abs(r["ad"] - ref) / max(abs(ref), 1e-300)
    OUT.mkdir(parents=True, exist_ok=True)
    tag = "" if tuple(clamps) == ("hard",) else "_" + clamp_tag(variants)
    (OUT / f"gradient_horizon{tag}.json").write_text(json.dumps(rows, indent=2))

    def pick(key, clamp, dtype_name, loss, name, a):
        return next(r[key] for r in rows if r["clamp"] == clamp and r["dtype"] == dtype_name
                    and r["loss"] == loss and r["param"] == name and r["after_hit"] == a)

    labels = [label for label, _, _ in variants]
    table = horizon_table(rows, runs, labels, dtypes)
    print(table)
    print(f"wrote {write_result(f'gradient_horizon{tag}', table)}")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(NAMES), figsize=(4 * len(NAMES), 3.5), sharey=True)
    for ax, name in zip(axes, NAMES):
        for clamp, color in zip(labels, ("C0", "C3", "C2", "C1")):
            for dtype_name, ls in (("float64", "-"), ("float32", "--")):
                if dtype_name not in dtypes:
                    continue
                for loss, marker in (("window", "o"), ("late", "x")):
                    err = [pick("best_rel_error", clamp, dtype_name, loss, name, a)
                           for a in AFTER_HIT]
                    ax.semilogy(AFTER_HIT, np.maximum(err, 1e-12), ls, marker=marker,
                                color=color, alpha=1.0 if loss == "window" else 0.6,
                                label=f"{clamp}, {dtype_name}, {loss}")
        ax.axhline(1e-4, color="0.5", lw=0.5)
        ax.set_title(name)
        ax.set_xlabel("steps after the surge hits the wheel")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("best |AD − FD| / |AD|")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / f"gradient_horizon{tag}.png", dpi=110)
    print(f"wrote {OUT / f'gradient_horizon{tag}.png'}")


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--clamp", choices=("hard", "smooth", "both"), default="hard")
    ap.add_argument("--width", type=float, nargs="+", default=[1e-3],
                    help="smooth clamp width(s) ε, one table row each")
    ap.add_argument("--dtypes", nargs="+", choices=("float64", "float32"),
                    default=["float64", "float32"],
                    help="the horizon table's precisions (float32 AD is also compared with "
                         "float64 AD when both run)")
    ap.add_argument("--default-case", action="store_true",
                    help="the dx 0.02 dω/dk check instead of the horizon table")
    a = ap.parse_args()
    chosen = ("hard", "smooth") if a.clamp == "both" else (a.clamp,)
    if a.default_case:
        default_case(chosen, a.width)
    else:
        main(chosen, a.width, tuple(a.dtypes))
