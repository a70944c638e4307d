"""Command line: ``jaxsph run|scene|info|export|surface|render|plot|blender-script``.

    jaxsph run waterwheel --out runs/ww.h5          simulate, write H5MD + pictures
    jaxsph run my_scene.toml --dx 0.02              a scene file, with flag overrides
    jaxsph scene dambreak > my_scene.toml           a built-in scene file to start from
    jaxsph run --resume runs/ww.h5 [--frame K]      continue a (killed) run from a frame
    jaxsph info runs/ww.h5                          what a trajectory holds
    jaxsph export runs/ww.h5 --format xyz --out ovito/    particles for OVITO/splashsurf/Blender
    jaxsph surface runs/ww.h5 --out meshes/         surface meshes (pysplashsurf; 2D: contours)
    jaxsph render runs/ww.h5 --out ww.mp4           matplotlib movie (.mp4 or .gif)
    jaxsph plot runs/ww.h5 --out plots/             snapshots, diagnostics, wheel ω/torque, probes
    jaxsph blender-script meshes/ --out render.py   a script for ``blender -b -P render.py``
"""
from __future__ import annotations

import argparse
import json
import re
import signal
import sys
import threading
import warnings
from pathlib import Path

from .scenes import scenefile

#: The built-in scenes (``jaxsph/data/scenes/*.toml``).
SCENARIOS = scenefile.BUILTIN
#: Builders without a shipped scene: ``jaxsph scene NAME`` / ``run NAME`` give their defaults.
BARE_BUILDERS = tuple(b for b in scenefile.BUILDERS if b not in SCENARIOS)
#: Simulated time of each built-in scene, s (its ``[output] t_end``).
DEFAULT_T_END = {name: scenefile.load_scene(name).output().t_end for name in SCENARIOS}
#: Steps beyond which ``jaxsph run`` asks for --force (the default waterwheel takes ~1 700).
MAX_STEPS = 1_000_000


class _ArgumentParser(argparse.ArgumentParser):
    """argparse taking every number as an option's value — ``--viscosity -1e-3``,
    ``--wheel-load -inf`` (plain argparse takes only ``-5`` and ``-.5``, anything else that
    starts with '-' as an option) — with its errors on one line (``run``'s usage is pages
    long; ``--help`` shows it)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(
            r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser():
    """The `jaxsph` argument parser (argparse): every subcommand with its flags; the docs
    site generates its command-line reference from it."""
    p = _ArgumentParser(prog="jaxsph", description="Differentiable SPH in JAX.")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser(
        "run", help="run a scene and write an H5MD trajectory + pictures",
        description="Run a built-in scene or a scene file (TOML). Every scene key is also a "
                    "flag here that overrides the scene's value (jaxsph scene NAME prints a "
                    "complete file with each key's meaning and default).")
    run.add_argument("scenario", nargs="?", metavar="SCENE",
                     help=f"a built-in scene ({', '.join(SCENARIOS)}), a builder's defaults "
                          f"({', '.join(BARE_BUILDERS)}) or a scene file (.toml)")
    run.add_argument("--resume", metavar="FILE.h5",
                     help="continue the run stored in FILE.h5 (also a killed one) from --frame, "
                          "in the same file unless --out is given; physics flags are not allowed")
    run.add_argument("--frame", type=int, default=-1,
                     help="with --resume: index of the frame to continue from (default: last)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--overwrite", action="store_true",
                     help="replace an existing --out (the new run is written to "
                          "<stem>.partial.h5 and moved onto it only when it completes); with "
                          "--resume: allow continuing in place from a frame before the last")
    run.add_argument("--force", action="store_true",
                     help="build and run even when the memory estimate exceeds this machine's "
                          f"memory or the run needs more than {MAX_STEPS:,} steps")
    # One flag per scene key, generated from the schema (defaults None: "as the scene says").
    scenefile.add_arguments(run)
    sc = sub.add_parser("scene", help="print a built-in scene file, complete and commented, to "
                                      "start your own from (jaxsph scene dambreak > my.toml)")
    sc.add_argument("name", nargs="?", help=f"one of {', '.join(SCENARIOS)}, or a builder "
                                            f"({', '.join(BARE_BUILDERS)}: its defaults); "
                                            "none: list them")
    info = sub.add_parser("info", help="summarise a trajectory file")
    info.add_argument("file")
    rp = sub.add_parser("repair", help="rewrite the file of a killed run so that any HDF5 "
                                       "reader (plain h5py) opens it")
    rp.add_argument("file")

    frames_help = "frames: 'all' (default), 'K', '-1', 'a:b[:s]' or a list '0,5,-1'"
    ex = sub.add_parser("export", help="write frames as extended XYZ / GSD (OVITO), VTP/VTU "
                                       "(ParaView; VTU also meshio), PLY, legacy VTK "
                                       "(splashsurf, Blender)")
    ex.add_argument("file")
    ex.add_argument("--format", required=True,
                    help="xyz, gsd, vtp, vtu, ply or vtk (meshio reads vtu and vtk, not vtp)")
    ex.add_argument("--out", required=True, help="output folder")
    ex.add_argument("--frames", default=None, help=frames_help)
    ex.add_argument("--particles", default=None,
                    help="comma list of particle sets: fluid, boundary, wheel (default: every "
                         "set the file has)")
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
    re.add_argument("--fps", type=float, default=15,
                    help="frames per second (default 15; at most 100 for .gif)")
    re.add_argument("--frames", default=None, help=frames_help)
    re.add_argument("--dpi", type=int, default=90,
                    help="pixels per inch of the 7-inch-wide movie (default 90)")
    re.add_argument("--overwrite", action="store_true",
                    help="replace an existing --out movie (without it, it is refused)")
    re.add_argument("--quiet", action="store_true", help="no progress bar")

    pl = sub.add_parser("plot", help="PNG pictures: snapshots, diagnostics (density error, "
                                     "energy), wheel ω and torque, dam-break surge front, "
                                     "probe and gauge series")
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
                                                       "the script, render/)")
    bl.add_argument("--samples", type=int, default=32, help="Cycles samples per pixel")
    bl.add_argument("--resolution", type=int, nargs=2, default=(960, 540), metavar=("W", "H"))
    bl.add_argument("--particle-radius", type=float, help="m (particles: default from spacing)")
    bl.add_argument("--overwrite", action="store_true",
                    help="replace an existing --out script (without it, it is refused)")
    bl.add_argument("--device", default="CPU", type=str.upper, choices=("CPU", "GPU"),
                    help="Cycles device: CPU (default) or GPU — the script uses the first of "
                         "OptiX, CUDA, HIP, Metal, oneAPI that Blender finds and otherwise "
                         "renders on the CPU, saying so")
    return p


#: ``run`` flags that go with --resume; any other flag given would be ignored, so it is an error.
RESUME_FLAGS = ("resume", "frame", "t_end", "out", "quiet", "plot", "movie", "scenario",
                "command", "overwrite", "force")


def _stored_value(traj, name):
    """The value of run flag ``name`` stored in trajectory ``traj`` (KeyError if none)."""
    solver = traj.config.get("solver")
    solver = solver if isinstance(solver, dict) else {}
    if name == "solver" and "name" in solver:
        return solver["name"]
    for where in (traj.scenario, traj.config, traj.params, solver):
        if name in where:
            return where[name]
    raise KeyError(name)


def _same_value(given, stored, name) -> bool:
    import numpy as np

    if isinstance(given, list) and len(given) == 1:
        given = given[0]
    if name == "gravity" and not isinstance(given, list) and isinstance(stored, list):
        # a magnitude along −y, as the scene schema reads it
        given = [0.0, -float(given)] + [0.0] * (len(stored) - 2)
    if isinstance(given, str) or isinstance(stored, str):
        return str(given).lower() == str(stored).lower()
    if given is None or stored is None:
        return given is stored
    try:
        a, b = np.asarray(given, float), np.asarray(stored, float)
    except (TypeError, ValueError):
        return False
    # stored values may be float32 (the run's dtype): equal to a few parts in 1e7
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=2e-6, atol=0.0))


def _check_resumed_scene(scenario, traj, path) -> None:
    """Accept the scene a user re-types with --resume added when it is the one ``path``
    was run from: a built-in scene of the stored name, or the same scene file (its values
    are checked like flags, by the caller, only when given as flags); else a ValueError."""
    stored_file = traj.extra.get("scene_file")
    stored = traj.scenario.get("name", "custom")
    given = Path(scenario)
    if stored_file:
        if given.is_file() and given.resolve() == Path(stored_file).resolve():
            return
    elif scenario == stored and not given.is_file():
        return
    ran = f"the scene file {stored_file}" if stored_file else f"the built-in scene {stored!r}"
    raise ValueError(f"{path} was run from {ran}, not {scenario}: resume it with "
                     f"jaxsph run --resume {path} (the scene is read from the file), or "
                     "run the other scene with a new --out")


def _resume(args, parser_defaults) -> int:
    from .io.h5md import read_trajectory
    from .run.simulate import resume, resume_destination

    given = {k: v for k, v in vars(args).items()
             if k not in RESUME_FLAGS and v != parser_defaults.get(k)}
    traj = read_trajectory(args.resume)
    if traj.n_frames and traj.frame(-1)["position"].dtype.itemsize == 8:
        import jax  # a process-wide setting: this is the program, not the library

        jax.config.update("jax_enable_x64", True)  # a float64 run continues in float64
    changed = []
    for k, v in sorted(given.items()):
        flag = scenefile.BY_NAME[k].flag if k in scenefile.BY_NAME else "--" + k.replace("_", "-")
        try:
            stored = _stored_value(traj, k)
        except KeyError:
            changed.append(flag)
            continue
        if not _same_value(v, stored, k):
            shown = v[0] if isinstance(v, list) and len(v) == 1 else v
            changed.append(f"{flag} (stored {stored}, given {shown})")
    if changed:
        raise ValueError(f"{', '.join(changed)} cannot be changed when resuming: the run continues "
                         f"with the settings stored in {args.resume} (flags equal to the stored "
                         "values are accepted)")
    if args.scenario is not None:
        _check_resumed_scene(args.scenario, traj, args.resume)
    out = resume_destination(args.resume, args.out)  # a staged X.partial.h5 ends as X.h5
    # Resumed in place, the run's own pictures are the file's and follow it; pictures next
    # to a new --out are new files, refused if they exist unless --overwrite.
    keep = args.overwrite or args.out is None
    pictures = None
    if args.plot is not False:
        from .viz.plotting import has_probes

        pictures = _picture_paths(out, traj.scenario.get("name"), traj.has_wheel, args.movie,
                                  has_probes(traj))
        _check_pictures(pictures, keep)
    result = resume(args.resume, frame=args.frame, t_end=args.t_end, out=args.out,
                    progress=not args.quiet, overwrite=args.overwrite)
    s = result.summary
    print(f"resumed {args.resume} from step {s['resumed_from_step']}: {s['steps_this_run']} more "
          f"steps to t = {s['simulated_time_s']:.4g} s in {s['wall_time_s']:.1f} s wall")
    print(f"trajectory: {result.path}")
    if pictures is not None:
        _pictures(result.path, pictures, args.quiet)
    return 0


def _print_bodies(t) -> None:
    """``jaxsph info``'s lines on the bodies: a free one's mass, density, samples, a fixed or
    prescribed one's motion kind and samples, and the last stored position and velocity."""
    import numpy as np

    unit = "kg/m" if t.dim == 2 else "kg"
    last = {}
    if "bodies/position" in t.observable_names:
        last = {k: t.observable(f"bodies/{k}")[2] for k in ("position", "velocity")}
    density = np.atleast_1d(t.params.get("body_density", []))
    for b, info in enumerate(t.geometry.get("bodies", [])):
        rho = float(density[b]) if b < len(density) else info["density"]
        motion = info.get("motion", "free")
        line = (f"  body #{b + 1}: {info['samples']} samples, density {rho:.4g} kg/m^{t.dim}, "
                f"mass {rho * info['volume']:.4g} {unit}" if motion == "free" else
                f"  body #{b + 1}: {motion}, {info['samples']} samples")
        if last and len(last["position"]):
            x, v = last["position"][-1][b], last["velocity"][-1][b]
            line += (f"; at the end centre ({', '.join(f'{c:.4g}' for c in x)}) m, velocity "
                     f"({', '.join(f'{c:.3g}' for c in v)}) m/s")
        print(line)


def _picture_paths(out, scenario, has_wheel, movie, probes: bool = False) -> dict:
    """The pictures ``jaxsph run`` writes next to trajectory ``out``: kind → path (with
    ``probes``: the probe and gauge series too)."""
    stem = Path(out).with_suffix("")
    paths = {"picture": Path(f"{stem}.png")}
    if scenario == "dambreak":
        paths["surge front"] = Path(f"{stem}_front.png")
    elif has_wheel:
        paths["wheel"] = Path(f"{stem}_wheel.png")
    if probes:
        paths["probes"] = Path(f"{stem}_probes.png")
    paths["movie"] = Path(movie or f"{stem}.gif")
    return paths


def _check_pictures(paths: dict, overwrite: bool) -> None:
    """FileExistsError naming the run's pictures that exist (non-empty), unless ``overwrite``:
    checked before the run, so a refusal costs nothing."""
    there = [p for p in paths.values() if p.is_file() and p.stat().st_size > 0]
    if there and not overwrite:
        folders = {p.parent for p in there}
        names = ", ".join(p.name if len(folders) == 1 else str(p) for p in there)
        where = f" in {folders.pop()}" if len(folders) == 1 else ""
        raise FileExistsError(f"{names}{where} exist{'s' if len(there) == 1 else ''} "
                              "(pictures of an earlier run): pass --overwrite to replace "
                              "them, --no-plot, or choose another --out")


def _pictures(path, paths: dict, quiet) -> None:
    """Draw the run's pictures ``paths`` (``_picture_paths``, already checked)."""
    from .viz.plotting import animate, probes_plot, snapshots, surge_front_plot, wheel_plot
    from .io.h5md import read_trajectory

    traj = read_trajectory(path)
    draw = {"picture": snapshots, "surge front": surge_front_plot, "wheel": wheel_plot,
            "probes": probes_plot}
    for kind, where in paths.items():
        if kind == "movie":
            print(f"movie: {animate(traj, where, progress=not quiet, overwrite=True)}")
        else:
            print(f"{kind}: {draw[kind](traj, where)}")


def _run(args, parser_defaults) -> int:
    from .run.simulate import simulate

    if args.resume is not None:
        # (an existing --out is judged by resume itself: it may be the file resumed in place)
        _check_outputs(args.out, args.movie if args.plot is not False else None, True,
                       source=args.resume)
        return _resume(args, parser_defaults)
    if args.frame != -1:
        raise ValueError("--frame goes with --resume FILE.h5")
    if args.scenario is None:
        raise ValueError(f"give a scene ({', '.join(SCENARIOS)} or a .toml file) or "
                         "--resume FILE.h5")
    given = scenefile.overrides(args)
    scene = scenefile.load_scene(args.scenario).with_overrides(given)
    if (str(scene.values.get("solver", "sesph")).lower() == "basic"
            and ("iterations" in given or "tolerance" in given)):
        raise ValueError("--iterations and --tolerance apply to --solver sesph or iisph only; "
                         "the basic solver has no pressure iterations")
    if scene.values.get("dtype") == "float64":
        import jax  # a process-wide setting: this is the program, not the library

        jax.config.update("jax_enable_x64", True)
    output = scene.output()
    # Every output is checked before anything is built or run (a bad --movie used to fail
    # only after the whole run).
    _check_outputs(output.out, output.movie if output.plot else None, args.overwrite)
    # Particle count and memory first: a big case takes minutes to build, a too big one is
    # refused (unless --force) before any of it is built.
    est = scene.estimate()
    sets = f"{est['n_fluid']} fluid + {est['n_boundary']} boundary" + (
        f" + {est['n_wheel']} wheel/body" if est.get("n_wheel") else "")
    fits = args.force or est["bytes"] <= est.get("available_bytes", float("inf"))
    print(f"{scene.name}: {sets} particles, about {_size(est['bytes'])} of memory"
          + ("; building …" if fits else ""), flush=True)
    case = scene.build(force=args.force)
    c = case.config
    pictures = None
    if output.plot:  # which pictures depends on the case (a wheel); checked before the run
        from .core.rigid import has_body

        pictures = _picture_paths(output.out, case.scenario.get("name"), has_body(case.state),
                                  output.movie, c.probes is not None)
        _check_pictures(pictures, args.overwrite)
    n_steps = round(output.t_end / c.dt)
    if n_steps > MAX_STEPS and not args.force:  # a run of days is a mistake until said otherwise
        named = ", ".join(scenefile.BY_NAME[k].flag for k in given
                          if k in scenefile.BY_NAME and k not in scenefile.OUTPUT_NAMES)
        raise ValueError(
            f"t_end={output.t_end:g} s at dt={c.dt:.3g} s is {n_steps:,} steps (more than "
            f"{MAX_STEPS:,}); dt follows from the stability limits of the settings"
            + (f" ({named} given)" if named else "")
            + ": lower the viscosity or stiffness, raise --dt/--dx, shorten --t-end, "
              "or pass --force")
    print(f"{scene.name} {c.dim}D: {case.n_fluid} fluid + {case.n_boundary} boundary "
          f"particles, dx={c.dx:g} m, dt={c.dt:.3g} s, stiffness={float(case.params.stiffness):.4g} Pa"
          + ("" if c.solver.uses_stiffness else f" (not used by {c.solver.name}'s pressure solve)")
          + f", solver={c.solver.to_dict()}")
    if c.probes is not None:
        n_p, n_v, n_g = c.probes.counts
        print(f"probes: {n_p} pressure, {n_v} velocity, {n_g} gauges "
              "(per step under /observables/probes)")
    # A user's scene file is named in the trajectory (the built-ins are named by their builder).
    extra = {} if scene.file is None else {"scene_file": scene.file}
    result = simulate(case, t_end=output.t_end, out=output.out, frame_every=output.frame_every,
                      progress=not args.quiet, extra_metadata=extra, overwrite=args.overwrite)
    s = result.summary
    print(f"done: {s['fluid_particles']} fluid particles, {s['steps']} steps "
          f"({s['simulated_time_s']:.3f} s simulated) in {s['wall_time_s']:.1f} s wall "
          f"({s['first_chunk_incl_compile_s']:.1f} s first chunk incl. compile), "
          f"{s['particle_steps_per_s']:.3g} particle-steps/s; "
          f"{density_error_text(s, c.solver.name)}; "
          f"{s['neighbour_rebuilds']} neighbour rebuilds, {s['neighbour_reallocations']} re-allocations")
    if "wheel_omega_peak_rad_s" in s:
        print(f"wheel: peak ω {s['wheel_omega_peak_rad_s']:.3g} rad/s at t = "
              f"{s['wheel_omega_peak_time_s']:.3f} s, final ω {s['wheel_omega_final_rad_s']:.3g} "
              f"rad/s, turned {s['wheel_angle_final_rad']:.3g} rad")
    print(f"trajectory: {output.out}")
    if pictures is not None:
        _pictures(output.out, pictures, args.quiet)
    return 0


#: The mean density error (ρ/ρ0 − 1)⁺ an incompressible-flow SPH run aims to stay under.
DENSITY_ERROR_TARGET = 0.01


def density_error_text(summary: dict, solver: str) -> str:
    """The run's density errors with what they mean: the max is one particle at one step
    (a splash, the impact) and says little; the mean is the compressibility, judged against
    the usual 1 % target, with what to change when it is above."""
    mean, peak = summary["density_error_mean"], summary["density_error_max"]
    text = (f"density error mean {mean:.3%} (max {peak:.3%}: the worst particle at the worst "
            "step)")
    if mean <= DENSITY_ERROR_TARGET:
        return text + f", within the {DENSITY_ERROR_TARGET:.0%} target"
    advice = ("the basic solver makes one pressure pass per step: use --solver sesph (the "
              "default), or raise --stiffness" if solver == "basic" else
              "raise --iterations or lower --dt")
    return text + f", above the {DENSITY_ERROR_TARGET:.0%} target: {advice}"


def _size(n_bytes) -> str:
    """'12 MiB', '1.6 GiB': a memory size for people."""
    n = float(n_bytes)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024:
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} TiB"


def _check_outputs(out, movie, overwrite=False, source=None) -> None:
    """OSError/ValueError now if the trajectory ``out`` (and the pictures next to it) or
    the ``movie`` could not be written after the run: a folder where a file is meant, a
    folder that cannot be written, a movie that is not .gif/.mp4 or .mp4 without ffmpeg."""
    from .io.exporters import check_writable
    from .run.simulate import check_out

    if out is not None:
        check_writable(out, "--out")
        # exists without --overwrite, written by another run, or its partial file holds a
        # run to resume (``source``: the file resumed, which may be that partial file)
        check_out(out, overwrite, source=source)
    if movie is not None:
        from .viz.plotting import check_movie

        try:
            check_movie(movie, overwrite=overwrite, flag="--movie")
        except (ValueError, OSError) as e:
            raise ValueError(f"--movie: {e}") from None


def _scene(args) -> int:
    if args.name is None:
        for name in SCENARIOS:
            lines = scenefile.scene_text(name).splitlines()
            head = " ".join(ln.lstrip("# ") for ln in lines[:lines.index("#")])
            print(f"{name:18s} {head.removeprefix('jaxsph scene: ').split('. ')[0].rstrip('.')}")
        print(f"{'':18s} and the builders {', '.join(BARE_BUILDERS)} (jaxsph scene NAME: "
              "their defaults)")
        return 0
    sys.stdout.write(scenefile.scene_text(args.name))
    return 0


def _info(args) -> int:
    import os

    from .io.h5md import read_trajectory

    from . import filesafety as safety

    t = read_trajectory(args.file)
    size = os.path.getsize(t.path) / 2**20
    c, p = t.config, t.params
    status = t.status
    if status == "running":
        pid, _ = safety.lock_holder(t.path) or (0, "")
        state = f"running (being written by jaxsph pid {pid or 'unknown'})"
    elif status == "killed":
        state = "killed: the writing run ended without a summary (killed, or its disk was full)"
        if safety.is_flagged(t.path):
            state += f"; readable by jaxsph; for plain h5py run `jaxsph repair {t.path}`"
    else:
        state = f"{status}: {t.reason}" if t.reason else status
    if status not in ("completed", "running") and t.n_frames and "--resume" not in state:
        staged = t.extra.get("staged_for")
        onto = (f", which moves it onto {Path(t.path).with_name(staged['name'])} when it "
                "completes" if isinstance(staged, dict) and "name" in staged else "")
        state += (f" (frames 0…{t.n_frames - 1} intact; continue with "
                  f"jaxsph run --resume {t.path}{onto})")
    print(f"{t.path}: H5MD trajectory ({size:.1f} MiB), {t.dim}D, scenario "
          f"{t.scenario.get('name', 'custom')}, {state}")
    if t.n_frames:
        print(f"  frames: {t.n_frames}, t = {t.times[0]:.4g} … {t.times[-1]:.4g} s, "
              f"steps {t.steps[0]} … {t.steps[-1]}")
    else:
        print("  frames: none")
    print(f"  particles: {t.n_fluid} fluid, {len(t.boundary_position)} boundary"
          + (f", {t.n_wheel} wheel samples" if t.has_wheel else "")
          + (f", {t.n_bodies} free bodies" if t.n_bodies else ""))
    if t.n_bodies:  # each body: what it is and where it ended
        _print_bodies(t)
    if "open_boundary" in c:  # an open run: its planes, and what went through them
        import numpy as np

        ob, unit = c["open_boundary"], "kg/m" if t.dim == 2 else "kg"
        speed = float(t.params.get("inflow_speed", 0.0))
        print(f"  open boundaries: inlet at x = {ob['x_in']:g} m at "
              f"{speed:g} m/s, outlet at x = {ob['x_out']:g} m "
              f"(outflow {ob.get('outflow', 'inflow')}); {t.n_fluid} is the capacity")
        if "open/mass_in" in t.observable_names:
            total = {k: float(np.sum(t.observable(f"open/{k}")[2]))
                     for k in ("mass_in", "mass_out", "mass_back")}
            print(f"  flows: {total['mass_in']:.4g} {unit} in, {total['mass_out']:.4g} {unit} "
                  f"out, {total['mass_back']:.4g} {unit} lost upstream")
    print(f"  time step {c['dt']:.4g} s, dx {c['dx']:g} m, solver {c['solver']}, kernel "
          f"{c['kernel']}, boundary pressure {c['boundary_pressure']}")
    print(f"  params: viscosity {p['viscosity']:.4g} m²/s, stiffness {p['stiffness']:.4g} Pa, "
          f"rest density {p['rest_density']:g}, gravity {p['gravity']}"
          + (f", wheel inertia {p['wheel_inertia']:.4g}, friction {p['wheel_friction']:.4g}, "
             f"load {p['wheel_load']:.4g}" if t.has_wheel else ""))
    steps = t.restart_steps
    print(f"  resumable from {steps.size} frames" + (f" (steps {steps[0]} … {steps[-1]})"
                                                     if steps.size else ""))
    print(f"  observables: {', '.join(t.observable_names)}")
    if t.summary:
        print(f"  summary: {json.dumps(t.summary, default=float)}")
    return 0


def _repair(args) -> int:
    from . import filesafety as safety

    path = Path(args.file)
    flagged = path.exists() and safety.is_flagged(path)
    safety.repair(path)
    print(f"{path}: " + ("rewritten; any HDF5 reader opens it now" if flagged
                         else "nothing to repair (not flagged as open for writing)"))
    return 0


def _frames(spec, path):
    from .io.exporters import parse_frames
    from .io.h5md import read_trajectory

    return parse_frames(spec, read_trajectory(path).n_frames)


def _export(args) -> int:
    from .io.exporters import export_trajectory

    # Default (None): every set the file has; naming 'wheel' on a wheel-less file is an error.
    particles = (None if args.particles is None
                 else tuple(p.strip() for p in args.particles.split(",") if p.strip()))
    files = export_trajectory(args.file, args.format, args.out, frames=_frames(args.frames, args.file),
                              particles=particles, progress=not args.quiet)
    print(f"wrote {len(files)} files to {args.out}")
    return 0


def _surface(args) -> int:
    import math

    from .viz.surface import COMMON_OPTIONS, reconstruct_surfaces

    options = {k: v for k, v in (("particle_radius", args.particle_radius),
                                 ("smoothing_length", args.smoothing_length),
                                 ("cube_size", args.cube_size),
                                 ("iso_surface_threshold", args.iso)) if v is not None}
    for name, value in options.items():  # 2D and 3D alike (see reconstruct_surfaces)
        flag, what = COMMON_OPTIONS[name]
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{flag} {value:g} is invalid: must be a positive number ({what})")
    files = reconstruct_surfaces(args.file, args.out, frames=_frames(args.frames, args.file),
                                 fmt=args.format, progress=not args.quiet, **options)
    print(f"wrote {len(files)} surface files to {args.out}")
    return 0


def _render(args) -> int:
    from .viz.plotting import animate, check_movie
    from .io.h5md import read_trajectory

    fps = int(args.fps) if float(args.fps).is_integer() else args.fps  # "fps=0", not 0.0
    check_movie(args.out, fps, overwrite=args.overwrite)  # before reading and drawing
    traj = read_trajectory(args.file)
    frames = None if args.frames is None else _frames(args.frames, args.file)
    out = animate(traj, args.out, color_by=args.color_by, fps=fps, frames=frames,
                  dpi=args.dpi, progress=not args.quiet, overwrite=args.overwrite)
    print(f"movie: {out}")
    return 0


def _plot(args) -> int:
    from .viz.plotting import (COLOR_BY, has_probes, observables_plot, probes_plot, snapshots,
                               surge_front_plot, wheel_plot)
    from .io.exporters import check_writable
    from .io.h5md import read_trajectory

    if args.color_by not in COLOR_BY:
        raise ValueError(f"--color-by: color_by={args.color_by!r}: choose one of "
                         f"{', '.join(COLOR_BY)}")
    out = check_writable(args.out, "picture folder", folder=True)
    traj = read_trajectory(args.file)
    if traj.n_frames == 0:
        raise ValueError(f"{args.file} holds no frames to plot")
    stem = Path(args.file).stem
    written = [snapshots(traj, out / f"{stem}_snapshots.png", color_by=args.color_by),
               observables_plot(traj, out / f"{stem}_diagnostics.png")]
    if traj.has_wheel:
        written.append(wheel_plot(traj, out / f"{stem}_wheel.png"))
    if traj.scenario.get("name") == "dambreak":
        written.append(surge_front_plot(traj, out / f"{stem}_front.png"))
    if has_probes(traj):
        written.append(probes_plot(traj, out / f"{stem}_probes.png"))
    for w in written:
        print(f"picture: {w}")
    return 0


def _blender(args) -> int:
    from .viz.blender import blender_script

    inputs = args.inputs[0] if len(args.inputs) == 1 else args.inputs
    out = blender_script(inputs, args.out, kind=args.kind, render_dir=args.render_dir,
                         resolution=tuple(args.resolution), samples=args.samples,
                         particle_radius=args.particle_radius, device=args.device,
                         overwrite=args.overwrite)
    print(f"script: {out}\nrender with: blender -b -P {out}")
    return 0


COMMANDS = {"scene": _scene, "info": _info, "repair": _repair, "export": _export, "surface": _surface, "render": _render,
            "plot": _plot, "blender-script": _blender}


def main(argv=None) -> int:
    # a renamed flag or scene key (--gauge, gauges) warns: Python hides DeprecationWarnings
    # outside __main__, so the command line shows jaxsph's own
    warnings.filterwarnings("default", category=DeprecationWarning, module="jaxsph")
    parser = build_parser()
    args = parser.parse_args(argv)
    from .errors import NeighbourOverflowError, SimulationError

    terminated = []

    def terminate(signum, frame):
        # SIGTERM (kill, a batch system's time limit) stops like Ctrl-C: the run's SIGINT
        # handler lets the chunk being computed finish, records 'interrupted', keeps frames
        terminated.append(signum)
        signal.getsignal(signal.SIGINT)(signal.SIGINT, frame)

    in_main = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, terminate) if in_main else None
    try:
        if args.command == "run":
            return _run(args, vars(parser.parse_args(["run"])))  # the run flags' defaults
        return COMMANDS[args.command](args)
    except BrokenPipeError:
        # the reader went away (``jaxsph info run.h5 | head -1``): nothing to say to it; stop
        # quietly as a SIGPIPE'd tool does, and keep Python's own flush at exit quiet too
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except ImportError as e:  # an optional extra (pysplashsurf, ovito, …) is missing
        print(f"jaxsph: error: {e}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, OSError, KeyError, IndexError) as e:
        print(f"jaxsph: error: {e}", file=sys.stderr)
        return 2
    except (SimulationError, NeighbourOverflowError) as e:
        print(f"jaxsph: run stopped: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        how = "terminated (SIGTERM)" if terminated else "interrupted"
        print(f"jaxsph: {how}; {e or 'frames written so far are kept'}", file=sys.stderr)
        return 143 if terminated else 130
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
