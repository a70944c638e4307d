"""Rendered pictures of exported frames: write a standalone Blender (Cycles) script.

:func:`blender_script` looks at per-frame files (surface meshes ``surface_*.obj|ply`` or particle
files ``fluid_*.ply``, with a static ``boundary.ply`` and per-frame ``wheel_*.ply`` found next to
them), reads their vertices once to frame the camera and size the particles, and writes a Python
script that needs nothing but Blender::

    blender -b --python-exit-code 1 -P render.py -- --samples 64 --frames 0:10
    python render.py --samples 4 --resolution 96 54      # where ``bpy`` is a pip module

The script builds a fresh scene (water: Principled BSDF with transmission and IOR 1.33; boundary
grey; wheel brown), an orthographic camera looking along −z for planar (z = 0) data or a
perspective one for 3D data (y up, as gravity points along −y), a sun and a plain world, and for
each frame imports the files, renders ``frame_{step:08d}.png`` and deletes the frame's objects
again, so memory stays that of one frame. Geometry-nodes modifiers draw particle files (vertices
only) as ico spheres instanced on the vertices, and fill 2D contours (closed loops of OBJ ``l`` lines
or PLY ``edge`` elements, as :mod:`jaxsph.surface` writes for 2D runs) as flat sheets.
"""
from __future__ import annotations

import glob as _glob
import math
import os
import pprint
import re
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

__all__ = ["blender_script", "KINDS", "ENGINES"]

KINDS = ("auto", "mesh", "particles")
#: Render engines the script knows; EEVEE is ``BLENDER_EEVEE_NEXT`` in Blender 4.2–4.4.
ENGINES = ("CYCLES", "BLENDER_EEVEE", "BLENDER_EEVEE_NEXT", "BLENDER_WORKBENCH")
_ENGINE_ALIASES = {"EEVEE": "BLENDER_EEVEE", "WORKBENCH": "BLENDER_WORKBENCH"}
CAMERA_KEYS = ("type", "location", "target", "up", "ortho_scale", "lens", "clip_start",
               "clip_end")
_MESH_PATTERNS = ("surface_*.ply", "surface_*.obj")
_PARTICLE_PATTERNS = ("fluid_*.ply",)
_SUFFIXES = (".obj", ".ply")
_GLOB_CHARS = re.compile(r"[*?\[]")


# --------------------------------------------------------------------------- file discovery
def _step(path: Path) -> int | None:
    """The frame's step: the last run of digits in the file name (``surface_00000100`` → 100)."""
    digits = re.findall(r"\d+", path.stem)
    return int(digits[-1]) if digits else None


def _role(path: Path) -> str:
    name = path.stem.lower()
    if name.startswith("boundary"):
        return "boundary"
    if name.startswith("wheel"):
        return "wheel"
    return "fluid"


def _in_directory(directory: Path, kind: str) -> tuple[list[Path], str]:
    """Frame files of a directory for ``kind``, and a description of what was looked for."""
    def matching(pattern):
        return [f for f in sorted(directory.glob(pattern)) if f.is_file()]

    mesh = matching(_MESH_PATTERNS[0]) or matching(_MESH_PATTERNS[1])  # PLY before OBJ
    fluid = matching(_PARTICLE_PATTERNS[0])
    if kind == "mesh":
        return mesh, f"{' or '.join(_MESH_PATTERNS)} in {directory}"
    if kind == "particles":
        return fluid, f"{' or '.join(_PARTICLE_PATTERNS)} in {directory}"
    generic = [f for f in sorted(directory.iterdir())
               if f.is_file() and f.suffix.lower() in _SUFFIXES and _role(f) == "fluid"]
    return (mesh or fluid or generic), (f"{', '.join(_MESH_PATTERNS + _PARTICLE_PATTERNS)} "
                                         f"or other *.obj/*.ply in {directory}")


def _expand(inputs, kind: str) -> list[Path]:
    """All files named by ``inputs`` (directory, file, glob, or a list of files and globs)."""
    if isinstance(inputs, (str, Path)):
        items = [inputs]
    else:
        items = list(inputs)
        if not items:
            raise ValueError("no input files given (an empty list)")
    files: list[Path] = []
    for item in items:
        text = os.path.expanduser(str(item))
        path = Path(text)
        if _GLOB_CHARS.search(text) and not path.exists():
            found = [Path(f) for f in sorted(_glob.glob(text)) if Path(f).is_file()]
            if not found:
                raise ValueError(f"no files match the pattern {text!r}")
            files += found
        elif path.is_dir():
            found, looked_for = _in_directory(path, kind)
            if not found:
                raise ValueError(f"no input files found: no {looked_for}")
            files += found
        elif path.is_file():
            files.append(path)
        else:
            raise ValueError(f"no input files found: {text!r} does not exist")
    bad = [f for f in files if f.suffix.lower() not in _SUFFIXES]
    if bad:
        raise ValueError(f"not an OBJ or PLY file: {', '.join(map(str, bad))}")
    return list(dict.fromkeys(f.resolve() for f in files))


def _by_step(files: Iterable[Path], what: str) -> dict[int, Path]:
    steps: dict[int, Path] = {}
    for f in files:
        s = _step(f)
        if s is None:
            raise ValueError(f"no step number in the {what} file name {f.name!r} "
                             "(expected e.g. surface_00000100.obj)")
        if s in steps:
            raise ValueError(f"two {what} files for step {s}: {steps[s]} and {f}")
        steps[s] = f
    return dict(sorted(steps.items()))


# --------------------------------------------------------------------------- reading vertices
def _ply(path: Path):
    try:
        from plyfile import PlyData
    except ImportError as e:
        raise ImportError("reading PLY files needs plyfile: pip install 'jaxsph[export]'") from e
    try:
        return PlyData.read(str(path))
    except Exception as e:  # plyfile raises PlyParseError, ValueError, … for bad files
        raise ValueError(f"{path} is not a readable PLY file: {e}") from e


def _ply_vertices(path: Path) -> np.ndarray:
    ply = _ply(path)
    if "vertex" not in ply:
        raise ValueError(f"{path}: no vertex element")
    v = ply["vertex"]
    if not {"x", "y", "z"} <= set(v.data.dtype.names):
        raise ValueError(f"{path}: vertex element lacks x, y, z")
    return np.stack([np.asarray(v[c], float) for c in "xyz"], axis=1).reshape(-1, 3)


def _obj_vertices(path: Path) -> np.ndarray:
    with open(path, "r", errors="replace") as f:
        rows = [line.split()[1:4] for line in f if line.startswith("v ")]
    return np.asarray(rows, float).reshape(-1, 3)


def _vertices(path: Path) -> np.ndarray:
    return _obj_vertices(path) if path.suffix.lower() == ".obj" else _ply_vertices(path)


def _shape(path: Path) -> str:
    """'faces' (a surface mesh), 'lines' (2D contours: OBJ ``l``, PLY ``edge``) or 'points'."""
    if path.suffix.lower() == ".ply":
        counts = {e.name: e.count for e in _ply(path).elements}
        return "faces" if counts.get("face") else "lines" if counts.get("edge") else "points"
    with open(path, "r", errors="replace") as f:
        for line in f:
            if line.startswith("f "):
                return "faces"
            if line.startswith("l "):
                return "lines"
    return "points"


def _spacing_radius(points: np.ndarray, planar: bool) -> float:
    """Half the median nearest-neighbour distance: spheres that just touch their neighbours."""
    pts = np.unique(points[:, :2] if planar else points, axis=0)
    if len(pts) >= 2:
        from scipy.spatial import cKDTree
        d, _ = cKDTree(pts).query(pts, k=2)
        r = 0.5 * float(np.median(d[:, 1]))
        if r > 0:
            return r
    extent = float(np.linalg.norm(np.ptp(points, axis=0))) if len(points) else 0.0
    return 0.005 * extent if extent > 0 else 0.01


# --------------------------------------------------------------------------- the API
def blender_script(inputs: str | Path | Sequence[str | Path], out_py: str | Path, *,
                   kind: str = "auto", render_dir: str | Path | None = None,
                   resolution: tuple[int, int] = (960, 540), samples: int = 32, fps: float = 25,
                   particle_radius: float | None = None, camera: dict | None = None,
                   engine: str = "CYCLES") -> Path:
    """Write a Blender script that renders one PNG per frame; returns its path.

    Args:
        inputs: a directory (its ``surface_*.ply``/``surface_*.obj`` meshes, else its
            ``fluid_*.ply`` particles), a file, a glob, or a list of files and globs. Frames are
            ordered by the step number in their names. ``boundary*.ply`` (static, imported once)
            and ``wheel_*.ply`` (per step) are taken from the list or from the frames' folder.
        out_py: the script to write (its folder is created).
        kind: ``'mesh'`` (3D surfaces with faces, or 2D contours of closed edge loops, filled),
            ``'particles'`` (a sphere on every vertex) or ``'auto'`` (mesh if the first frame has
            faces or edges, else particles).
        render_dir: where ``frame_{step:08d}.png`` go (default: ``render/`` next to ``out_py``).
        resolution, samples, engine: image size in pixels, Cycles samples (on the CPU), render
            engine (``CYCLES``, ``BLENDER_EEVEE``, ``BLENDER_WORKBENCH``).
        fps: frame rate of the scene (and of the ffmpeg command the script prints at the end).
        particle_radius: sphere radius for particle files, in data units (default: half the median
            nearest-neighbour distance of each set — fluid, boundary, wheel — in its first frame).
        camera: overrides of the automatic camera, keys :data:`CAMERA_KEYS`: ``type``
            (``'ORTHO'``/``'PERSP'``), ``location``, ``target``, ``up`` (3-vectors), ``ortho_scale``,
            ``lens`` (mm), ``clip_start``, ``clip_end``. By default planar data (all z equal) get an
            orthographic camera looking along −z, 3D data a perspective view from the +x, +y, +z
            side, framing the bounding box of all frames.

    Raises:
        ValueError: no files found (naming the pattern), an unknown ``kind`` or ``engine``, bad
            numbers, missing or repeated step numbers, or ``kind='mesh'`` for vertex-only files.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}; valid kinds: {', '.join(map(repr, KINDS))}")
    eng = _ENGINE_ALIASES.get(str(engine).upper(), str(engine).upper())
    if eng not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; valid engines: {', '.join(ENGINES)}")
    try:
        width, height = (int(v) for v in resolution)
    except (TypeError, ValueError):
        raise ValueError(f"resolution must be two integers (width, height), got {resolution!r}")
    if width < 1 or height < 1 or (width, height) != tuple(resolution):
        raise ValueError(f"resolution must be two positive integers, got {resolution!r}")
    if int(samples) != samples or samples < 1:
        raise ValueError(f"samples must be a positive integer, got {samples!r}")
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be positive, got {fps!r}")
    if particle_radius is not None and not (particle_radius > 0 and math.isfinite(particle_radius)):
        raise ValueError(f"particle_radius must be positive, got {particle_radius!r}")
    camera = _check_camera(camera)

    files = _expand(inputs, kind)
    roles = {"fluid": [], "boundary": [], "wheel": []}
    for f in files:
        roles[_role(f)].append(f)
    if not roles["fluid"]:
        raise ValueError(f"no frame files among the inputs {inputs!r} (only boundary/wheel files)")
    frames = _by_step(roles["fluid"], "frame")
    folder = next(iter(frames.values())).parent
    boundary = roles["boundary"] or [f for f in [folder / "boundary.ply"] if f.is_file()]
    wheels = _by_step(roles["wheel"] or sorted(folder.glob("wheel_*.ply")), "wheel")

    first = next(iter(frames.values()))
    shape = _shape(first)
    if kind == "auto":
        kind = "particles" if shape == "points" else "mesh"
    elif kind == "mesh" and shape == "points":
        raise ValueError(f"{first} has no faces or edges: not a surface mesh or contour "
                         "(use kind='particles')")

    wheels = {s: wheels[s] for s in frames if s in wheels}  # those of other steps: unused
    clouds = {"fluid": [_vertices(f) for f in frames.values()],
              "boundary": [_vertices(f) for f in boundary],
              "wheel": [_vertices(f) for f in wheels.values()]}
    every = np.concatenate([p for ps in clouds.values() for p in ps] + [np.zeros((0, 3))])
    if len(every) == 0:
        raise ValueError(f"the input files have no vertices: {first} ...")
    lo, hi = every.min(axis=0), every.max(axis=0)
    ext = hi - lo
    planar = bool(ext[2] <= 1e-6 * max(ext[0], ext[1], 1e-12))

    shapes = {"fluid": "points" if kind == "particles" else shape,  # boundary, wheel: as found
              "boundary": _shape(boundary[0]) if boundary else None,
              "wheel": _shape(next(iter(wheels.values()))) if wheels else None}
    if shapes["fluid"] == "lines" and not planar:
        raise ValueError(f"{first} holds lines but the data are not planar (z = const): "
                         "only 2D contours can be filled")
    radius = {}
    for role, role_shape in shapes.items():
        if role_shape == "points":
            sample = next((p for p in clouds[role] if len(p)), None)
            radius[role] = float(particle_radius) if particle_radius is not None else \
                (_spacing_radius(sample, planar) if sample is not None else 0.01)
    pad = max(radius.values(), default=0.0)
    lo, hi = lo - pad, hi + pad  # spheres reach past the centres (also out of the plane)

    out_py = Path(out_py).expanduser().resolve()
    render_dir = (out_py.parent / "render") if render_dir is None else \
        Path(render_dir).expanduser().resolve()

    def entry(path, role):
        return {"path": str(path), "role": role, "shape": shapes[role]}

    config = {
        "kind": kind,
        "frames": [{"step": s, "files": [entry(f, "fluid")]
                    + ([entry(wheels[s], "wheel")] if s in wheels else [])}
                   for s, f in frames.items()],
        "static": [entry(f, "boundary") for f in boundary],
        "radius": radius,
        "bbox": [[float(v) for v in lo], [float(v) for v in hi]],
        "planar": planar,
        "camera": camera,
        "render_dir": str(render_dir),
        "resolution": [width, height],
        "samples": int(samples),
        "fps": float(fps),
        "engine": eng,
    }
    out_py.parent.mkdir(parents=True, exist_ok=True)
    text = _TEMPLATE.replace("__CONFIG__", pprint.pformat(config, indent=1, width=100,
                                                          sort_dicts=False))
    compile(text, str(out_py), "exec")  # a template error shows here, not inside Blender
    out_py.write_text(text)
    return out_py


def _check_camera(camera):
    if camera is None:
        return None
    if not isinstance(camera, dict):
        raise ValueError(f"camera must be a dict with keys from {CAMERA_KEYS}, got {camera!r}")
    unknown = sorted(set(camera) - set(CAMERA_KEYS))
    if unknown:
        raise ValueError(f"unknown camera keys {unknown}; valid keys: {', '.join(CAMERA_KEYS)}")
    out = {}
    for key, value in camera.items():
        if key == "type":
            if str(value).upper() not in ("ORTHO", "PERSP"):
                raise ValueError(f"camera type must be 'ORTHO' or 'PERSP', got {value!r}")
            out[key] = str(value).upper()
        elif key in ("location", "target", "up"):
            vec = [float(v) for v in value]
            if len(vec) != 3 or not all(map(math.isfinite, vec)):
                raise ValueError(f"camera {key} must be three finite numbers, got {value!r}")
            out[key] = vec
        else:
            if not (float(value) > 0 and math.isfinite(float(value))):
                raise ValueError(f"camera {key} must be positive, got {value!r}")
            out[key] = float(value)
    return out


# --------------------------------------------------------------------------- the script
_TEMPLATE = r'''"""Render SPH frames with Blender; written by jaxsph.blender.blender_script (standalone).

    blender -b --python-exit-code 1 -P THIS_SCRIPT.py -- [overrides]
    python THIS_SCRIPT.py [overrides]            # where bpy is installed as a Python module

Overrides: --samples N, --resolution W H, --frames A:B[:C] (frame indices, as a Python slice; or
I,J,K), --render-dir DIR, --engine NAME, --threads N (0: all cores), --no-denoise,
--transparent (alpha background), --skip-existing (keep PNGs already rendered).
Each frame is imported, rendered to frame_{step:08d}.png and deleted again.
"""
import argparse
import math
import os
import sys
import time
import traceback

CONFIG = __CONFIG__

WATER = dict(color=(0.3, 0.6, 0.92, 1.0), roughness=0.02, transmission=1.0, ior=1.33)
MATERIALS = {
    "fluid": WATER,
    "boundary": dict(color=(0.45, 0.45, 0.45, 1.0), roughness=0.6, transmission=0.0, ior=1.5),
    "wheel": dict(color=(0.45, 0.28, 0.15, 1.0), roughness=0.5, transmission=0.0, ior=1.5),
}
WORLD_COLOR = (0.85, 0.88, 0.92, 1.0)
TAG = "[jaxsph-blender]"


def log(*parts):
    print(TAG, *parts, flush=True)


# ------------------------------------------------------------------ command line
def script_argv(argv):
    """The override arguments: after '--' (blender -P), or after the script (python)."""
    if "--" in argv:
        return argv[argv.index("--") + 1:]
    if argv and os.path.abspath(argv[0]) == os.path.abspath(__file__):
        return argv[1:]
    return []


def parse_args(argv):
    p = argparse.ArgumentParser(prog=os.path.basename(__file__),
                                description="Render SPH frames (written by jaxsph).")
    p.add_argument("--samples", type=int, default=CONFIG["samples"])
    p.add_argument("--resolution", type=int, nargs=2, metavar=("W", "H"),
                   default=CONFIG["resolution"])
    p.add_argument("--frames", default=None,
                   help="frame indices: A:B[:C] (a Python slice) or I,J,K (default: all)")
    p.add_argument("--render-dir", default=CONFIG["render_dir"])
    p.add_argument("--engine", default=CONFIG["engine"])
    p.add_argument("--threads", type=int, default=0, help="render threads (0: all cores)")
    p.add_argument("--no-denoise", action="store_true", help="no denoiser (Cycles)")
    p.add_argument("--transparent", action="store_true", help="transparent background (RGBA)")
    p.add_argument("--skip-existing", action="store_true", help="keep PNGs already there")
    args = p.parse_args(argv)
    if args.samples < 1:
        p.error("--samples must be positive")
    if min(args.resolution) < 1:
        p.error("--resolution must be positive")
    try:
        args.indices = select(args.frames, len(CONFIG["frames"]))
    except (ValueError, IndexError) as e:
        p.error("--frames %r: %s (there are %d frames)" % (args.frames, e, len(CONFIG["frames"])))
    return args


def select(spec, n):
    """Frame indices of a --frames spec: 'A:B[:C]' (a slice) or 'I,J,K'; None means all."""
    if spec is None:
        return list(range(n))
    chosen = []
    for part in spec.split(","):
        part = part.strip()
        if ":" in part:
            bounds = [int(b) if b.strip() else None for b in part.split(":")]
            if len(bounds) > 3:
                raise ValueError("too many ':'")
            chosen += list(range(n)[slice(*bounds)])
        else:
            chosen.append(range(n)[int(part)])
    return chosen


# ------------------------------------------------------------------ geometry (no mathutils)
def sub(a, b):
    return [x - y for x, y in zip(a, b)]


def norm(a):
    return math.sqrt(sum(x * x for x in a))


def unit(a):
    n = norm(a)
    return [x / n for x in a]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def look_euler(forward, up):
    """XYZ Euler angles turning an object's -Z onto ``forward`` and its +Y towards ``up``."""
    f = unit(forward)
    r = cross(f, up)
    if norm(r) < 1e-9 * norm(up):  # looking along up: any perpendicular will do
        r = cross(f, [1.0, 0.0, 0.0] if abs(f[0]) < 0.9 else [0.0, 1.0, 0.0])
    r = unit(r)
    u = cross(r, f)
    m = [[r[0], u[0], -f[0]], [r[1], u[1], -f[1]], [r[2], u[2], -f[2]]]  # columns x, y, z
    beta = math.asin(max(-1.0, min(1.0, -m[2][0])))
    if abs(math.cos(beta)) > 1e-9:
        return [math.atan2(m[2][1], m[2][2]), beta, math.atan2(m[1][0], m[0][0])]
    return [math.atan2(-m[1][2], m[1][1]), beta, 0.0]


def camera_view(resolution, bbox=None, planar=None, user=None):
    """Camera type, location, rotation, ortho scale, lens and clipping framing ``bbox``."""
    lo, hi = bbox or CONFIG["bbox"]
    planar = CONFIG["planar"] if planar is None else planar
    user = dict(CONFIG["camera"] or {}) if user is None else dict(user)
    w, h = resolution
    aspect = float(w) / float(h)
    centre = [(a + b) / 2 for a, b in zip(lo, hi)]
    ext = [max(b - a, 0.0) for a, b in zip(lo, hi)]
    size = max(norm(ext), 1e-6)
    radius = size / 2
    kind = user.get("type", "ORTHO" if planar else "PERSP")
    target = user.get("target", centre)
    up = user.get("up", [0.0, 1.0, 0.0])
    lens = user.get("lens", 50.0)
    sensor = 36.0
    # sensor_fit AUTO: the sensor width and ortho_scale span the larger image side
    wide, tall = (ext[0], ext[1]) if planar else (size, size)
    if w >= h:
        ortho_scale = max(wide, tall * aspect)
    else:
        ortho_scale = max(tall, wide / aspect)
    ortho_scale = 1.06 * max(ortho_scale, 1e-6)
    if planar:
        direction = [0.0, 0.0, -1.0]
        distance = hi[2] - centre[2] + size
    else:
        direction = unit([-0.5, -0.35, -1.0])
        half = math.atan(sensor / 2 / lens * min(w, h) / max(w, h))
        distance = 1.04 * radius / math.sin(half)
    location = user.get("location", [c - d * distance for c, d in zip(target, direction)])
    if "location" in user or "target" in user:
        direction = sub(target, location)
    far = norm(sub(location, centre)) + radius
    near = far - 2 * radius
    return {
        "type": kind,
        "location": [float(x) for x in location],
        "rotation": look_euler(direction, up),
        "ortho_scale": user.get("ortho_scale", ortho_scale),
        "lens": lens,
        "clip_start": user.get("clip_start", max(0.95 * near, 1e-4 * far)),
        "clip_end": user.get("clip_end", 1.05 * far),
    }


# ------------------------------------------------------------------ scene
def reset_scene(bpy):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def set_input(node, names, value):
    for name in names:
        socket = node.inputs.get(name)
        if socket is not None:
            socket.default_value = value
            return name
    return None


def make_material(bpy, name, spec):
    mat = bpy.data.materials.new(name)
    if getattr(mat, "node_tree", None) is None:  # Blender < 5
        mat.use_nodes = True
    mat.diffuse_color = spec["color"]  # viewport / Workbench
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    bsdf = nodes.new("ShaderNodeBsdfPrincipled")
    links.new(bsdf.outputs[0], out.inputs[0])
    set_input(bsdf, ["Base Color"], spec["color"])
    set_input(bsdf, ["Roughness"], spec["roughness"])
    set_input(bsdf, ["IOR"], spec["ior"])
    set_input(bsdf, ["Transmission Weight", "Transmission"], spec["transmission"])
    return mat


def make_world(bpy, scene):
    world = bpy.data.worlds.new("jaxsph_world")
    scene.world = world
    if getattr(world, "node_tree", None) is None:
        world.use_nodes = True
    world.color = WORLD_COLOR[:3]
    nodes = world.node_tree.nodes
    nodes.clear()
    background = nodes.new("ShaderNodeBackground")
    out = nodes.new("ShaderNodeOutputWorld")
    world.node_tree.links.new(background.outputs[0], out.inputs[0])
    set_input(background, ["Color"], WORLD_COLOR)
    set_input(background, ["Strength"], 1.0)
    return world


def add_object(bpy, scene, name, data):
    obj = bpy.data.objects.new(name, data)
    scene.collection.objects.link(obj)
    return obj


def make_camera(bpy, scene, resolution):
    view = camera_view(resolution)
    data = bpy.data.cameras.new("jaxsph_camera")
    data.type = view["type"]
    data.sensor_fit = "AUTO"
    data.ortho_scale = view["ortho_scale"]
    data.lens = view["lens"]
    data.clip_start = view["clip_start"]
    data.clip_end = view["clip_end"]
    cam = add_object(bpy, scene, "jaxsph_camera", data)
    cam.location = view["location"]
    cam.rotation_mode = "XYZ"
    cam.rotation_euler = view["rotation"]
    scene.camera = cam
    log("camera", view["type"], "at", ["%.4g" % x for x in view["location"]],
        "scale %.4g" % view["ortho_scale"] if view["type"] == "ORTHO" else "lens %g" % view["lens"])
    return cam


def make_sun(bpy, scene):
    data = bpy.data.lights.new("jaxsph_sun", type="SUN")
    data.energy = 3.0
    data.angle = math.radians(3.0)
    sun = add_object(bpy, scene, "jaxsph_sun", data)
    # 2D: light from the camera's side, a little from the upper left; 3D: from above (+y)
    direction = [0.35, -0.45, -1.0] if CONFIG["planar"] else [0.3, -1.0, -0.5]
    sun.rotation_mode = "XYZ"
    sun.rotation_euler = look_euler(direction, [0.0, 1.0, 0.0])
    return sun


def node_group(bpy, name):
    group = bpy.data.node_groups.new(name, "GeometryNodeTree")
    if hasattr(group, "interface"):  # Blender >= 4
        group.interface.new_socket(name="Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
        group.interface.new_socket(name="Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    else:
        group.inputs.new("NodeSocketGeometry", "Geometry")
        group.outputs.new("NodeSocketGeometry", "Geometry")
    return group, group.nodes.new("NodeGroupInput"), group.nodes.new("NodeGroupOutput")


def fill_nodes(bpy, name, material):
    """Geometry nodes: closed 2D contour loops (edges) filled as a flat sheet (holes stay open)."""
    group, group_in, group_out = node_group(bpy, name)
    nodes, links = group.nodes, group.links
    curve = nodes.new("GeometryNodeMeshToCurve")
    fill = nodes.new("GeometryNodeFillCurve")
    paint = nodes.new("GeometryNodeSetMaterial")
    set_input(paint, ["Material"], material)
    links.new(group_in.outputs[0], curve.inputs[0])
    links.new(curve.outputs[0], fill.inputs[0])
    links.new(fill.outputs[0], paint.inputs[0])
    links.new(paint.outputs[0], group_out.inputs[0])
    return group


def sphere_nodes(bpy, name, radius, material):
    """Geometry nodes: an ico sphere of ``radius`` instanced on every vertex of the input."""
    group, group_in, group_out = node_group(bpy, name)
    nodes, links = group.nodes, group.links
    sphere = nodes.new("GeometryNodeMeshIcoSphere")
    set_input(sphere, ["Radius"], radius)
    set_input(sphere, ["Subdivisions"], 2)
    smooth = nodes.new("GeometryNodeSetShadeSmooth")
    paint = nodes.new("GeometryNodeSetMaterial")
    set_input(paint, ["Material"], material)
    instance = nodes.new("GeometryNodeInstanceOnPoints")
    links.new(sphere.outputs[0], smooth.inputs[0])
    links.new(smooth.outputs[0], paint.inputs[0])
    links.new(paint.outputs[0], instance.inputs["Instance"])
    links.new(group_in.outputs[0], instance.inputs["Points"])
    links.new(instance.outputs[0], group_out.inputs[0])
    return group


def import_file(bpy, item, materials, spheres, fills, label):
    """Import one OBJ/PLY file (coordinates as they are: x, y, z); return the new objects."""
    path = item["path"]
    before = set(o.name for o in bpy.data.objects)
    if path.lower().endswith(".obj"):
        bpy.ops.wm.obj_import(filepath=path, forward_axis="Y", up_axis="Z")
    else:
        bpy.ops.wm.ply_import(filepath=path, forward_axis="Y", up_axis="Z")
    new = [o for o in bpy.data.objects if o.name not in before]
    if not new:
        log("warning: importing %s made no object (an empty file?)" % path)
    for obj in new:
        obj.name = label
        if item["shape"] == "points":
            modifier = obj.modifiers.new(name="jaxsph_spheres", type="NODES")
            modifier.node_group = spheres[item["role"]]
        elif item["shape"] == "lines":
            modifier = obj.modifiers.new(name="jaxsph_fill", type="NODES")
            modifier.node_group = fills[item["role"]]
        elif getattr(obj, "type", "MESH") == "MESH":
            obj.data.materials.clear()
            obj.data.materials.append(materials[item["role"]])
            if hasattr(obj.data, "shade_smooth"):  # Blender >= 4.1
                obj.data.shade_smooth()
            else:
                obj.data.polygons.foreach_set("use_smooth", [True] * len(obj.data.polygons))
    return new


def remove_objects(bpy, objects):
    for obj in objects:
        data = obj.data
        bpy.data.objects.remove(obj, do_unlink=True)
        if data is not None and getattr(data, "users", 0) == 0:
            bpy.data.meshes.remove(data)


def set_engine(scene, engine):
    names = [engine]
    if engine.startswith("BLENDER_EEVEE"):
        names += [n for n in ("BLENDER_EEVEE", "BLENDER_EEVEE_NEXT") if n != engine]
    for name in names:
        try:
            scene.render.engine = name
            return name
        except TypeError:
            continue
    raise RuntimeError("render engine %s is not available" % engine)


def setup_render(scene, args):
    engine = set_engine(scene, args.engine.upper())
    r = scene.render
    r.resolution_x, r.resolution_y = args.resolution
    r.resolution_percentage = 100
    r.fps = max(1, int(round(CONFIG["fps"])))
    r.fps_base = r.fps / CONFIG["fps"]
    r.film_transparent = bool(args.transparent)
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGBA" if args.transparent else "RGB"
    if args.threads > 0:
        r.threads_mode = "FIXED"
        r.threads = args.threads
    if engine == "CYCLES":
        scene.cycles.device = "CPU"
        scene.cycles.samples = args.samples
        scene.cycles.use_denoising = not args.no_denoise
    elif engine.startswith("BLENDER_EEVEE"):
        scene.eevee.taa_render_samples = args.samples
    return engine


def main(argv=None):
    import bpy

    args = parse_args(script_argv(sys.argv if argv is None else argv))
    started = time.time()
    log("Blender", bpy.app.version_string, "|", len(args.indices), "of", len(CONFIG["frames"]),
        "frames (%s)" % CONFIG["kind"], "->", args.render_dir)
    scene = reset_scene(bpy)
    engine = setup_render(scene, args)
    log("engine", engine, "| samples", args.samples, "| resolution %dx%d" % tuple(args.resolution))
    materials = {role: make_material(bpy, "jaxsph_" + role, spec)
                 for role, spec in MATERIALS.items()}
    spheres = {role: sphere_nodes(bpy, "jaxsph_%s_spheres" % role, r, materials[role])
               for role, r in CONFIG["radius"].items()}
    items = CONFIG["static"] + [item for frame in CONFIG["frames"] for item in frame["files"]]
    fills = {role: fill_nodes(bpy, "jaxsph_%s_fill" % role, materials[role])
             for role in sorted({item["role"] for item in items if item["shape"] == "lines"})}
    make_world(bpy, scene)
    make_camera(bpy, scene, args.resolution)
    make_sun(bpy, scene)
    for item in CONFIG["static"]:
        import_file(bpy, item, materials, spheres, fills, "jaxsph_" + item["role"])
        log("static", item["role"], item["path"])
    os.makedirs(args.render_dir, exist_ok=True)
    done = 0
    for k, index in enumerate(args.indices):
        frame = CONFIG["frames"][index]
        out = os.path.join(args.render_dir, "frame_%08d.png" % frame["step"])
        if args.skip_existing and os.path.exists(out):
            log("frame %d/%d step %d: %s exists, skipped" % (k + 1, len(args.indices),
                                                             frame["step"], out))
            continue
        t0 = time.time()
        objects = []
        for item in frame["files"]:
            objects += import_file(bpy, item, materials, spheres, fills,
                                   "jaxsph_%s_%08d" % (item["role"], frame["step"]))
        scene.render.filepath = out
        bpy.ops.render.render(write_still=True)
        remove_objects(bpy, objects)
        done += 1
        log("frame %d/%d step %d -> %s (%.1f s)" % (k + 1, len(args.indices), frame["step"], out,
                                                     time.time() - t0))
    log("rendered %d frames in %.1f s; a movie: ffmpeg -framerate %g -pattern_type glob -i '%s' "
        "-pix_fmt yuv420p movie.mp4" % (done, time.time() - started, CONFIG["fps"],
                                        os.path.join(args.render_dir, "frame_*.png")))


if __name__ == "__main__":
    try:
        main()
    except SystemExit:
        raise
    except BaseException:
        traceback.print_exc()
        sys.stdout.flush()
        sys.exit(1)
'''
