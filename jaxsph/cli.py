"""Command line: ``jaxsph run dambreak|waterwheel ...``, ``jaxsph info FILE.h5``."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

SCENARIOS = ("dambreak", "waterwheel")
DEFAULT_T_END = {"dambreak": 1.0, "waterwheel": 1.5}
#: Wheel flags (argparse dests, named as the ``waterwheel`` arguments); an error for a dam break.
WHEEL_FLAGS = ("paddles", "hub_radius", "paddle_length", "paddle_thickness", "axle",
               "wheel_width", "wheel_density", "wheel_inertia", "wheel_friction", "wheel_load",
               "wheel_omega")


def _parser():
    p = argparse.ArgumentParser(prog="jaxsph", description="Differentiable SPH in JAX.")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a scenario and write an H5MD trajectory + pictures")
    run.add_argument("scenario", help=f"one of {', '.join(SCENARIOS)}")
    run.add_argument("--dim", type=int, default=2, help="2 or 3 (default 2)")
    run.add_argument("--dx", type=float, default=None, help="particle spacing, m")
    run.add_argument("--t-end", type=float, default=None,
                     help="simulated time, s (default 1 for the dam break, 1.5 for the waterwheel)")
    run.add_argument("--out", default=None, help="trajectory file (default runs/SCENARIO.h5)")
    run.add_argument("--viscosity", type=float, default=1e-6, help="kinematic, m²/s")
    run.add_argument("--stiffness", type=float, default=None, help="Pa (default: from dt)")
    run.add_argument("--rest-density", type=float, default=1000.0, help="kg/m^dim")
    run.add_argument("--iterations", type=int, default=None,
                     help="SESPH pressure iterations (default 10)")
    run.add_argument("--tolerance", type=float, default=None,
                     help="stop iterating at this mean density error (forward-only mode)")
    run.add_argument("--dt", type=float, default=None, help="time step, s (default: stable max)")
    run.add_argument("--solver", default="sesph", help="sesph (iterative) or basic")
    run.add_argument("--kernel", default="cubic", help="cubic or wendland")
    run.add_argument("--frame-every", type=int, default=None, help="steps between frames")
    run.add_argument("--width", type=float, default=1.0, help="water column width a, m")
    run.add_argument("--height", type=float, default=2.0, help="water column height, m")
    run.add_argument("--no-plot", action="store_true", help="skip the pictures and the movie")
    run.add_argument("--movie", default=None,
                     help="animation file, .gif or .mp4 (default: next to --out, .gif)")
    w = run.add_argument_group("waterwheel")
    w.add_argument("--paddles", type=int, help="number of paddles (default 6)")
    w.add_argument("--hub-radius", type=float, help="m (default 0.1·width)")
    w.add_argument("--paddle-length", type=float, help="from the hub, m (default 0.4·width)")
    w.add_argument("--paddle-thickness", type=float, help="m (default 3·dx)")
    w.add_argument("--axle", type=float, nargs="+", metavar="X", help="axle position x y [z], m")
    w.add_argument("--wheel-width", type=float, help="3D: extent along the axle, m")
    w.add_argument("--wheel-density", type=float, help="kg/m^dim (default 0.5·rest density)")
    w.add_argument("--wheel-inertia", type=float, help="kg·m² (2D: per m), instead of a density")
    w.add_argument("--wheel-friction", type=float, help="axle friction, N·m·s (default 0)")
    w.add_argument("--wheel-load", type=float, help="load torque, N·m (default 0)")
    w.add_argument("--fixed-wheel", action="store_true",
                   help="hold the wheel at --wheel-omega (default 0) and report its torque")
    w.add_argument("--wheel-omega", type=float, help="initial (or held) ω, rad/s")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    info = sub.add_parser("info", help="summarise a trajectory file")
    info.add_argument("file")
    return p


def _run(args) -> int:
    from .driver import simulate
    from .scenarios import dambreak, waterwheel

    if args.scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {args.scenario!r}: choose one of {list(SCENARIOS)}")
    if args.solver.lower() == "basic" and (args.iterations is not None or args.tolerance is not None):
        raise ValueError("--iterations and --tolerance apply to --solver sesph only; "
                         "the basic solver has no pressure iterations")
    wheel = {flag: getattr(args, flag) for flag in WHEEL_FLAGS if getattr(args, flag) is not None}
    if args.out is None:
        args.out = f"runs/{args.scenario}.h5"
    if args.t_end is None:
        args.t_end = DEFAULT_T_END[args.scenario]
    common = dict(dim=args.dim, dx=args.dx, width=args.width, height=args.height,
                  viscosity=args.viscosity, stiffness=args.stiffness,
                  rest_density=args.rest_density,
                  iterations=10 if args.iterations is None else args.iterations,
                  tolerance=args.tolerance, dt=args.dt, solver=args.solver, kernel=args.kernel)
    if args.scenario == "waterwheel":
        if args.fixed_wheel:
            wheel["wheel_motion"] = "prescribed"
        case = waterwheel(**common, **wheel)
    else:
        if wheel or args.fixed_wheel:
            given = sorted("--" + k.replace("_", "-") for k in wheel) + (
                ["--fixed-wheel"] if args.fixed_wheel else [])
            raise ValueError(f"{', '.join(given)} apply to the waterwheel scenario only")
        case = dambreak(**common)
    c = case.config
    print(f"{args.scenario} {args.dim}D: {case.n_fluid} fluid + {case.n_boundary} boundary "
          f"particles, dx={c.dx:g} m, dt={c.dt:.3g} s, stiffness={float(case.params.stiffness):.4g} Pa, "
          f"solver={c.solver.to_dict()}")
    result = simulate(case, t_end=args.t_end, out=args.out, frame_every=args.frame_every,
                      progress=not args.quiet)
    s = result.summary
    print(f"done: {s['fluid_particles']} fluid particles, {s['steps']} steps "
          f"({s['simulated_time_s']:.3f} s simulated) in {s['wall_time_s']:.1f} s wall "
          f"({s['first_chunk_incl_compile_s']:.1f} s first chunk incl. compile), "
          f"{s['particle_steps_per_s']:.3g} particle-steps/s; density error max "
          f"{s['density_error_max']:.3%}, mean {s['density_error_mean']:.3%}; "
          f"{s['neighbour_rebuilds']} neighbour rebuilds, {s['neighbour_reallocations']} re-allocations")
    if "wheel_omega_peak_rad_s" in s:
        print(f"wheel: peak ω {s['wheel_omega_peak_rad_s']:.3g} rad/s at t = "
              f"{s['wheel_omega_peak_time_s']:.3f} s, final ω {s['wheel_omega_final_rad_s']:.3g} "
              f"rad/s, turned {s['wheel_angle_final_rad']:.3g} rad")
    print(f"trajectory: {args.out}")
    if not args.no_plot:
        from .plotting import animate, snapshots, surge_front_plot, wheel_plot
        from .trajectory import read_trajectory

        traj = read_trajectory(args.out)
        stem = Path(args.out).with_suffix("")
        print(f"picture: {snapshots(traj, f'{stem}.png')}")
        if args.scenario == "dambreak":
            print(f"surge front: {surge_front_plot(traj, f'{stem}_front.png')}")
        else:
            print(f"wheel: {wheel_plot(traj, f'{stem}_wheel.png')}")
        movie = args.movie or f"{stem}.gif"
        print(f"movie: {animate(traj, movie, progress=not args.quiet)}")
    return 0


def _info(args) -> int:
    from .trajectory import read_trajectory

    t = read_trajectory(args.file)
    print(f"{t.path}: H5MD trajectory, {t.dim}D, scenario {t.scenario.get('name', '?')}")
    print(f"  frames: {t.n_frames}" + (f", t = {t.times[0]:.4g} … {t.times[-1]:.4g} s, "
                                       f"steps {t.steps[0]} … {t.steps[-1]}" if t.n_frames else ""))
    print(f"  particles: {t.n_fluid} fluid, {len(t.boundary_position)} boundary")
    print(f"  observables: {', '.join(t.observable_names())}")
    print(f"  config: {json.dumps(t.config)}")
    print(f"  params: {json.dumps(t.params)}")
    if t.summary:
        print(f"  summary: {json.dumps(t.summary, default=float)}")
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from .errors import NeighbourOverflowError, SimulationError

    try:
        return _run(args) if args.command == "run" else _info(args)
    except (ValueError, FileNotFoundError, OSError, KeyError) as e:
        print(f"jaxsph: error: {e}", file=sys.stderr)
        return 2
    except (SimulationError, NeighbourOverflowError) as e:
        print(f"jaxsph: run stopped: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("jaxsph: interrupted; frames written so far are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
