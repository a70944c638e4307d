"""The README gallery, regenerated from scratch through jaxsph's own command line and API.

    python experiments/gallery.py                 # every picture into experiments/figures/
    python experiments/gallery.py --tiny --out D  # the same pipeline at toy sizes (the test)

Parts (each prints its wall time; the total comes last):

1. 2D waterwheel, dx = 0.02 m (5 000 fluid particles) to t = 1.5 s:
   ``jaxsph run waterwheel --dim 2`` → ``waterwheel_2d.gif`` (particles coloured by speed,
   the wheel red; ``jaxsph render --dpi 70``) and ``waterwheel_2d_wheel.png`` (ω(t) and the fluid's torque, ``jaxsph plot``).
2. 3D waterwheel at the default dx = a/12 (3 456 fluid particles) to t = 0.6 s, its last
   frame (the surge at the wheel):
   ``jaxsph export --format xyz`` + ``jaxsph.viz.ovito.ovito_render``
   → ``waterwheel_3d_ovito.png``;
   ``jaxsph surface`` (splashsurf) + ``jaxsph export --format ply --particles wheel`` +
   ``jaxsph blender-script`` run in Blender's Python → ``waterwheel_3d_blender.png``.
   OVITO (needs Vulkan) and Blender (needs ``JAXSPH_BPY_PYTHON``, ``.venv-bpy/`` or
   ``blender`` on PATH) are skipped with the reason printed when they are missing.
3. The viscosity study at the course project's values ν = 0, 0.002, 0.02 m²/s (2D
   waterwheel, dx = 0.04 m, to 1.5 s; ``experiments/viscosity_study.py``'s ``runs`` and
   ``study_figure``) → ``viscosity_study.png``.
4. The waterwheel in a river, 2D, dx = 0.02 m, to t = 4 s (two flow-through times of the
   2 m channel): ``jaxsph run river_wheel`` → ``river_wheel.gif`` (``jaxsph render``).
5. The dam break hitting a floating box (free rigid bodies), 2D at dx = 0.025 m to 2.5 s:
   ``jaxsph run floating_box`` → ``floating_box.gif`` (``jaxsph render``); and 3D at
   dx = 0.1 m to 1.2 s: ``jaxsph run floating_box_3d`` → ``floating_box_3d.png`` (four
   frames as mid-depth slabs: the picture ``jaxsph run`` writes).

Intermediate files (trajectories, exports, meshes, the Blender script) go to ``--work``
(default ``experiments/out/gallery/``).
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

import viscosity_study  # beside this file (a script's folder is on the path)
from jaxsph.cli import main as jaxsph_cli
from jaxsph.viz.blender import blender_command

HERE = Path(__file__).resolve().parent

#: Sizes of the real gallery and of the test's toy run.
SIZES = {
    "full": dict(dx2=0.02, t2=1.5, every2=(), dx3=None, t3=0.6, dx_nu=0.04, t_nu=1.5,
                 nu_times=(0.3, 0.6, 1.0), samples=32, resolution=(720, 405), gif_dpi=70,
                 river=("--t-end", 4.0), box=("--t-end", 2.5), box3=("--t-end", 1.2)),
    "tiny": dict(dx2=0.1, t2=0.4, every2=("--chunk-length", 10, "--frame-every", 10),
                 dx3=0.125, t3=0.3, dx_nu=0.1, t_nu=0.3, nu_times=(0.1, 0.3), samples=2,
                 resolution=(96, 54), gif_dpi=40,
                 river=("--dx", 0.04, "--length", 1.2, "--t-end", 0.4, "--chunk-length", 10,
                        "--frame-every", 10),
                 box=("--dx", 0.1, "--t-end", 0.3, "--chunk-length", 10, "--frame-every", 10),
                 box3=("--dx", 0.2, "--t-end", 0.2, "--chunk-length", 10)),
}
VISCOSITIES = (0.0, 0.002, 0.02)  # m²/s, the course project's
FILES = {
    "gif": "waterwheel_2d.gif",
    "wheel": "waterwheel_2d_wheel.png",
    "ovito": "waterwheel_3d_ovito.png",
    "blender": "waterwheel_3d_blender.png",
    "viscosity": "viscosity_study.png",
    "river": "river_wheel.gif",
    "box": "floating_box.gif",
    "box3": "floating_box_3d.png",
}


def cli(*argv) -> None:
    """Run one ``jaxsph`` command in this process; stop the gallery if it fails."""
    args = [str(a) for a in argv]
    print("$ jaxsph " + " ".join(args), flush=True)
    code = jaxsph_cli(args)
    if code != 0:
        raise SystemExit(f"jaxsph {' '.join(args)} failed with exit code {code}")


def part_2d(size, out: Path, work: Path) -> None:
    h5 = work / "waterwheel_2d.h5"
    cli("run", "waterwheel", "--dim", 2, "--dx", size["dx2"], "--t-end", size["t2"], "--out", h5,
        *size["every2"], "--no-plot", "--quiet", "--overwrite")
    cli("render", h5, "--out", out / FILES["gif"], "--fps", 12, "--dpi", size["gif_dpi"],
        "--quiet", "--overwrite")
    cli("plot", h5, "--out", work / "plots")
    shutil.copyfile(work / "plots" / "waterwheel_2d_wheel.png", out / FILES["wheel"])


def part_3d(size, out: Path, work: Path) -> dict:
    """3D run, OVITO and Blender pictures of its last frame; returns {part: reason} skipped."""
    h5 = work / "waterwheel_3d.h5"
    dx = [] if size["dx3"] is None else ["--dx", size["dx3"]]
    cli("run", "waterwheel", "--dim", 3, *dx, "--t-end", size["t3"], "--out", h5, "--no-plot",
        "--quiet", "--overwrite")
    skipped = {}
    try:
        ovito_part(h5, size, out, work)
    except (ImportError, RuntimeError) as e:  # no ovito module, or no Vulkan for it
        skipped["ovito"] = str(e).splitlines()[0]
    try:
        blender_part(h5, size, out, work)
    except RuntimeError as e:
        skipped["blender"] = str(e)
    for what, why in skipped.items():
        print(f"skipped {FILES[what]}: {why}")
    return skipped


def ovito_part(h5, size, out, work) -> None:
    from jaxsph.viz.ovito import ovito_render

    xyz = work / "xyz"
    shutil.rmtree(xyz, ignore_errors=True)
    cli("export", h5, "--format", "xyz", "--frames", -1, "--out", xyz, "--quiet")
    (frame,) = sorted(xyz.glob("frame_*.xyz"))
    print(f"picture: {ovito_render(frame, out / FILES['ovito'], size=size['resolution'])}")


def bpy_command(script, args):
    """``blender_command``, or the ``.venv-bpy`` that ``.ci/run`` makes in the repository."""
    found = blender_command(script, args)
    venv = HERE.parent / ".venv-bpy" / "bin" / "python"
    if found is None and venv.exists():
        found = [str(venv), str(script), *map(str, args)]
    return found


def blender_part(h5, size, out, work) -> None:
    import subprocess

    scene = work / "blender"
    shutil.rmtree(scene, ignore_errors=True)
    script = work / "render_3d.py"
    command = bpy_command(script, ["--threads", os.cpu_count() or 1])
    if command is None:
        raise RuntimeError("no Blender: set JAXSPH_BPY_PYTHON to a Python with bpy "
                           "(pip install bpy), or put blender on PATH")
    cli("surface", h5, "--frames", -1, "--format", "ply", "--out", scene, "--quiet")
    cli("export", h5, "--format", "ply", "--frames", -1, "--particles", "wheel", "--out", scene,
        "--quiet")
    w, h = size["resolution"]
    cli("blender-script", scene, "--out", script, "--render-dir", scene / "png",
        "--samples", size["samples"], "--resolution", w, h)
    print("$ " + " ".join(command), flush=True)
    proc = subprocess.run(command, capture_output=True, text=True, timeout=1200)
    print("\n".join(line for line in proc.stdout.splitlines() if "[jaxsph-blender]" in line))
    if proc.returncode != 0:
        raise SystemExit(f"the Blender render failed ({proc.returncode}):\n"
                         f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    (png,) = sorted((scene / "png").glob("frame_*.png"))
    shutil.copyfile(png, out / FILES["blender"])


def part_viscosity(size, out: Path, work: Path) -> None:
    trajs = viscosity_study.runs(VISCOSITIES, scenarios=("waterwheel",), dx=size["dx_nu"],
                                 t_end=size["t_nu"], out=work / "viscosity")
    path = viscosity_study.study_figure(trajs, VISCOSITIES, size["nu_times"],
                                        out / FILES["viscosity"])
    print(f"picture: {path}")


def part_river(size, out: Path, work: Path) -> None:
    h5 = work / "river_wheel.h5"
    cli("run", "river_wheel", *size["river"], "--out", h5, "--no-plot", "--quiet", "--overwrite")
    cli("render", h5, "--out", out / FILES["river"], "--fps", 12, "--dpi", size["gif_dpi"],
        "--quiet", "--overwrite")


def part_box(size, out: Path, work: Path) -> None:
    h5 = work / "floating_box.h5"
    cli("run", "floating_box", *size["box"], "--out", h5, "--no-plot", "--quiet", "--overwrite")
    cli("render", h5, "--out", out / FILES["box"], "--fps", 12, "--dpi", size["gif_dpi"],
        "--quiet", "--overwrite")
    h5 = work / "floating_box_3d.h5"
    cli("run", "floating_box_3d", *size["box3"], "--out", h5, "--quiet", "--overwrite")
    shutil.copy(h5.with_suffix(".png"), out / FILES["box3"])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tiny", action="store_true", help="toy sizes (seconds; what the test runs)")
    p.add_argument("--out", type=Path, default=HERE / "figures", help="picture folder")
    p.add_argument("--work", type=Path, default=None,
                   help="intermediate files (default experiments/out/gallery, or OUT/work "
                        "with --tiny)")
    args = p.parse_args(argv)
    size = SIZES["tiny" if args.tiny else "full"]
    work = args.work or (args.out / "work" if args.tiny else HERE / "out" / "gallery")
    args.out.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    times, skipped = {}, {}
    start = time.perf_counter()
    for name, part in (("2D waterwheel: GIF, ω/torque", part_2d),
                       ("3D waterwheel: OVITO, splashsurf + Blender", part_3d),
                       ("viscosity study", part_viscosity),
                       ("the wheel in a river: GIF", part_river),
                       ("the dam break hits a floating box: GIF, 3D picture", part_box)):
        print(f"\n== {name}", flush=True)
        t0 = time.perf_counter()
        skipped.update(part(size, args.out, work) or {})
        times[name] = time.perf_counter() - t0
    total = time.perf_counter() - start
    print("\nwall time per part:")
    for name, seconds in times.items():
        print(f"  {name:45s} {seconds:7.1f} s")
    print(f"  {'total':45s} {total:7.1f} s")
    for key, name in FILES.items():
        path = args.out / name
        print(f"  {name:30s} " + (f"{path.stat().st_size / 1024:6.0f} kB" if path.exists()
                                  else f"skipped: {skipped.get(key, 'not written')}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
