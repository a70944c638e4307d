"""Command line: ``jaxsph run|info|export|surface|render|plot|blender-script``.

    jaxsph run waterwheel --out runs/ww.h5          simulate, write H5MD + pictures
    jaxsph run --resume runs/ww.h5 [--frame K]      continue a (killed) run from a frame
    jaxsph info runs/ww.h5                          what a trajectory holds
    jaxsph export runs/ww.h5 --format xyz --out ovito/    particles for OVITO/splashsurf/Blender
    jaxsph surface runs/ww.h5 --out meshes/         surface meshes (pysplashsurf; 2D: contours)
    jaxsph render runs/ww.h5 --out ww.mp4           matplotlib movie (.mp4 or .gif)
    jaxsph plot runs/ww.h5 --out plots/             snapshots, diagnostics, wheel ω and torque
    jaxsph blender-script meshes/ --out render.py   a script for ``blender -b -P render.py``
"""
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
    run.add_argument("scenario", nargs="?", help=f"one of {', '.join(SCENARIOS)}")
    run.add_argument("--resume", metavar="FILE.h5",
                     help="continue the run stored in FILE.h5 (also a killed one) from --frame, "
                          "in the same file unless --out is given; physics flags are not allowed")
    run.add_argument("--frame", type=int, default=-1,
                     help="with --resume: index of the frame to continue from (default: last)")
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

    frames_help = "frames: 'all' (default), 'K', '-1', 'a:b[:s]' or a list '0,5,-1'"
    ex = sub.add_parser("export", help="write frames as extended XYZ / GSD (OVITO), VTP, PLY, "
                                       "legacy VTK (splashsurf, Blender)")
    ex.add_argument("file")
    ex.add_argument("--format", required=True, help="xyz, gsd, vtp, ply or vtk")
    ex.add_argument("--out", required=True, help="output folder")
    ex.add_argument("--frames", default=None, help=frames_help)
    ex.add_argument("--particles", default="fluid,boundary,wheel",
                    help="comma list of particle sets (default fluid,boundary,wheel)")
    ex.add_argument("--quiet", action="store_true", help="no progress bar")

    su = sub.add_parser("surface", help="reconstruct the fluid surface per frame (pysplashsurf; "
                                        "2D: marching-squares contours)")
    su.add_argument("file")
    su.add_argument("--out", required=True, help="output folder")
    su.add_argument("--frames", default=None, help=frames_help)
    su.add_argument("--format", default="obj", help="obj (default), ply (int32 faces) or vtk")
    su.add_argument("--particle-radius", type=float, help="m (default dx/2)")
    su.add_argument("--smoothing-length", type=float,
                    help="3D: in multiples of the particle radius (pysplashsurf convention)")
    su.add_argument("--cube-size", type=float,
                    help="3D: marching-cubes cell, in multiples of the particle radius")
    su.add_argument("--iso", type=float, help="iso-surface threshold of the colour field")
    su.add_argument("--quiet", action="store_true", help="no progress bar")

    re = sub.add_parser("render", help="a matplotlib movie of the particles (.mp4 or .gif)")
    re.add_argument("file")
    re.add_argument("--out", required=True, help="movie.mp4 or movie.gif")
    re.add_argument("--color-by", default="speed", help="speed (default), pressure or density")
    re.add_argument("--fps", type=int, default=15)
    re.add_argument("--frames", default=None, help=frames_help)
    re.add_argument("--quiet", action="store_true", help="no progress bar")

    pl = sub.add_parser("plot", help="PNG pictures: snapshots, diagnostics (density error, "
                                     "energy), wheel ω and torque, dam-break surge front")
    pl.add_argument("file")
    pl.add_argument("--out", required=True, help="output folder")
    pl.add_argument("--color-by", default="speed", help="speed (default), pressure or density")

    bl = sub.add_parser("blender-script", help="write a Python script that renders meshes or "
                                               "particle files with Blender's Cycles "
                                               "(run: blender -b -P SCRIPT)")
    bl.add_argument("inputs", nargs="+", help="a folder, a glob or files (OBJ/PLY)")
    bl.add_argument("--out", required=True, help="the script to write (.py)")
    bl.add_argument("--kind", default="auto", help="auto (default), mesh or particles")
    bl.add_argument("--render-dir", default=None, help="where the PNGs go (default: next to "
                                                       "the script, renders/)")
    bl.add_argument("--samples", type=int, default=32, help="Cycles samples per pixel")
    bl.add_argument("--resolution", type=int, nargs=2, default=(960, 540), metavar=("W", "H"))
    bl.add_argument("--particle-radius", type=float, help="m (particles: default from spacing)")
    return p


#: ``run`` flags that go with --resume; any other flag given would be ignored, so it is an error.
RESUME_FLAGS = ("resume", "frame", "t_end", "out", "quiet", "no_plot", "movie", "scenario",
                "command")


def _resume(args, parser_defaults) -> int:
    from .run.simulate import resume

    given = sorted("--" + k.replace("_", "-") for k, v in vars(args).items()
                   if k not in RESUME_FLAGS and v != parser_defaults.get(k))
    if given:
        raise ValueError(f"{', '.join(given)} cannot be changed when resuming: the run continues "
                         f"with the settings stored in {args.resume}")
    if args.scenario is not None:
        raise ValueError("give a scenario or --resume FILE, not both")
    result = resume(args.resume, frame=args.frame, t_end=args.t_end, out=args.out,
                    progress=not args.quiet)
    s = result.summary
    out = args.out or args.resume
    print(f"resumed {args.resume} from step {s['resumed_from_step']}: {s['steps_this_run']} more "
          f"steps to t = {s['simulated_time_s']:.4g} s in {s['wall_time_s']:.1f} s wall")
    print(f"trajectory: {out}")
    if not args.no_plot:
        _pictures(out, s["scenario"], args.movie, args.quiet)
    return 0


def _pictures(path, scenario, movie, quiet) -> None:
    from .viz.plotting import animate, snapshots, surge_front_plot, wheel_plot
    from .io.h5md import read_trajectory

    traj = read_trajectory(path)
    stem = Path(path).with_suffix("")
    print(f"picture: {snapshots(traj, f'{stem}.png')}")
    if scenario == "dambreak":
        print(f"surge front: {surge_front_plot(traj, f'{stem}_front.png')}")
    elif traj.has_wheel:
        print(f"wheel: {wheel_plot(traj, f'{stem}_wheel.png')}")
    print(f"movie: {animate(traj, movie or f'{stem}.gif', progress=not quiet)}")


def _run(args, parser_defaults) -> int:
    from .run.simulate import simulate
    from .scenes.builders import dambreak, waterwheel

    if args.resume is not None:
        return _resume(args, parser_defaults)
    if args.frame != -1:
        raise ValueError("--frame goes with --resume FILE.h5")
    if args.scenario is None:
        raise ValueError(f"give a scenario ({', '.join(SCENARIOS)}) or --resume FILE.h5")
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
        _pictures(args.out, args.scenario, args.movie, args.quiet)
    return 0


def _info(args) -> int:
    import os

    from .io.h5md import read_trajectory

    t = read_trajectory(args.file)
    size = os.path.getsize(t.path) / 2**20
    c, p = t.config, t.params
    state = "complete" if t.summary else "no summary: the run was interrupted or is still going"
    print(f"{t.path}: H5MD trajectory ({size:.1f} MiB), {t.dim}D, scenario "
          f"{t.scenario.get('name', 'custom')}, {state}")
    if t.n_frames:
        print(f"  frames: {t.n_frames}, t = {t.times[0]:.4g} … {t.times[-1]:.4g} s, "
              f"steps {t.steps[0]} … {t.steps[-1]}")
    else:
        print("  frames: none")
    print(f"  particles: {t.n_fluid} fluid, {len(t.boundary_position)} boundary"
          + (f", {t.n_wheel} wheel samples" if t.has_wheel else ""))
    print(f"  time step {c['dt']:.4g} s, dx {c['dx']:g} m, solver {c['solver']}, kernel "
          f"{c['kernel']}, boundary pressure {c['boundary_pressure']}")
    print(f"  params: viscosity {p['viscosity']:.4g} m²/s, stiffness {p['stiffness']:.4g} Pa, "
          f"rest density {p['rest_density']:g}, gravity {p['gravity']}"
          + (f", wheel inertia {p['wheel_inertia']:.4g}, friction {p['wheel_friction']:.4g}, "
             f"load {p['wheel_load']:.4g}" if t.has_wheel else ""))
    steps = t.restart_steps
    print(f"  resumable from {steps.size} frames" + (f" (steps {steps[0]} … {steps[-1]})"
                                                     if steps.size else ""))
    print(f"  observables: {', '.join(t.observable_names())}")
    if t.summary:
        print(f"  summary: {json.dumps(t.summary, default=float)}")
    return 0


def _frames(spec, path):
    from .io.exporters import parse_frames
    from .io.h5md import read_trajectory

    return parse_frames(spec, read_trajectory(path).n_frames)


def _export(args) -> int:
    from .io.exporters import export_trajectory

    particles = tuple(p.strip() for p in args.particles.split(",") if p.strip())
    files = export_trajectory(args.file, args.format, args.out, frames=_frames(args.frames, args.file),
                              particles=particles, progress=not args.quiet)
    print(f"wrote {len(files)} files to {args.out}")
    return 0


def _surface(args) -> int:
    from .viz.surface import reconstruct_surfaces

    options = {k: v for k, v in (("particle_radius", args.particle_radius),
                                 ("smoothing_length", args.smoothing_length),
                                 ("cube_size", args.cube_size),
                                 ("iso_surface_threshold", args.iso)) if v is not None}
    files = reconstruct_surfaces(args.file, args.out, frames=_frames(args.frames, args.file),
                                 fmt=args.format, progress=not args.quiet, **options)
    print(f"wrote {len(files)} surface files to {args.out}")
    return 0


def _render(args) -> int:
    from .viz.plotting import animate
    from .io.h5md import read_trajectory

    traj = read_trajectory(args.file)
    frames = None if args.frames is None else _frames(args.frames, args.file)
    out = animate(traj, args.out, color_by=args.color_by, fps=args.fps, frames=frames,
                  progress=not args.quiet)
    print(f"movie: {out}")
    return 0


def _plot(args) -> int:
    from .viz.plotting import observables_plot, snapshots, surge_front_plot, wheel_plot
    from .io.h5md import read_trajectory

    traj = read_trajectory(args.file)
    out = Path(args.out)
    stem = Path(args.file).stem
    written = [snapshots(traj, out / f"{stem}_snapshots.png", color_by=args.color_by),
               observables_plot(traj, out / f"{stem}_diagnostics.png")]
    if traj.has_wheel:
        written.append(wheel_plot(traj, out / f"{stem}_wheel.png"))
    if traj.scenario.get("name") == "dambreak":
        written.append(surge_front_plot(traj, out / f"{stem}_front.png"))
    for w in written:
        print(f"picture: {w}")
    return 0


def _blender(args) -> int:
    from .viz.blender import blender_script

    inputs = args.inputs[0] if len(args.inputs) == 1 else args.inputs
    out = blender_script(inputs, args.out, kind=args.kind, render_dir=args.render_dir,
                         resolution=tuple(args.resolution), samples=args.samples,
                         particle_radius=args.particle_radius)
    print(f"script: {out}\nrender with: blender -b -P {out}")
    return 0


COMMANDS = {"info": _info, "export": _export, "surface": _surface, "render": _render,
            "plot": _plot, "blender-script": _blender}


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    from .errors import NeighbourOverflowError, SimulationError

    try:
        if args.command == "run":
            return _run(args, vars(parser.parse_args(["run"])))  # the run flags' defaults
        return COMMANDS[args.command](args)
    except ImportError as e:  # an optional extra (pysplashsurf, ovito, …) is missing
        print(f"jaxsph: error: {e}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, OSError, KeyError, IndexError) as e:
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
