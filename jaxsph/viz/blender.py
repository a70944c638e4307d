"""Rendered pictures of exported frames: write a standalone Blender (Cycles) script.

:func:`blender_script` looks at per-frame files (surface meshes ``surface_*.obj|ply`` or particle
files ``fluid_*.ply``, with a static ``boundary.ply`` and per-frame ``wheel_*.ply`` found next to
them), reads their vertices once to frame the camera and size the particles, and writes a Python
script that needs nothing but Blender: the source of :mod:`jaxsph.viz.blender_scene` (standard
library only; ``bpy`` imported inside its functions) with the settings filled in::

    blender -b --python-exit-code 1 -P render.py -- --samples 64 --frames 0:10
    python render.py --samples 4 --resolution 96 54      # where ``bpy`` is a pip module

The script builds a fresh scene (water: Principled BSDF with transmission and IOR 1.33; boundary
grey; wheel brown), an orthographic camera looking along −z for planar (z = 0) data or a
perspective one for 3D data (y up, as gravity points along −y), a sun and a plain world, and for
each frame imports the files, renders ``frame_{step:08d}.png`` and deletes the frame's objects
again, so memory stays that of one frame. Geometry-nodes modifiers draw particle files (vertices
only) as ico spheres instanced on the vertices, and fill 2D contours (closed loops of OBJ ``l`` lines
or PLY ``edge`` elements, as :mod:`jaxsph.viz.surface` writes for 2D runs) as flat sheets.
"""
from __future__ import annotations

import glob as _glob
import math
import os
import pprint
import re
from importlib import resources
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

__all__ = ["blender_script", "KINDS", "ENGINES", "DEVICES", "blender_command"]

KINDS = ("auto", "mesh", "particles")
#: Render engines the script knows; EEVEE is ``BLENDER_EEVEE_NEXT`` in Blender 4.2–4.4.
ENGINES = ("CYCLES", "BLENDER_EEVEE", "BLENDER_EEVEE_NEXT", "BLENDER_WORKBENCH")
#: Cycles devices of the script (``GPU`` falls back to the CPU where Blender finds none).
DEVICES = ("CPU", "GPU")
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
                   engine: str = "CYCLES", device: str = "CPU",
                   overwrite: bool = False) -> Path:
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
        resolution: image size (width, height) in pixels.
        samples: Cycles samples per pixel.
        engine: render engine (``CYCLES``, ``BLENDER_EEVEE``, ``BLENDER_WORKBENCH``).
        device: Cycles device, ``'CPU'`` (default) or ``'GPU'``: the script looks, inside
            Blender, for OptiX, CUDA, HIP, Metal and oneAPI devices in that order and uses the
            first back end that has one; with none it prints so and renders on the CPU.
            Overridable when rendering (``-- --device GPU``).
        fps: frame rate of the scene (and of the ffmpeg command the script prints at the end).
        particle_radius: sphere radius for particle files, in data units (default: half the median
            nearest-neighbour distance of each set — fluid, boundary, wheel — in its first frame).
        camera: overrides of the automatic camera, keys :data:`CAMERA_KEYS`: ``type``
            (``'ORTHO'``/``'PERSP'``), ``location``, ``target``, ``up`` (3-vectors), ``ortho_scale``,
            ``lens`` (mm), ``clip_start``, ``clip_end``. By default planar data (all z equal) get an
            orthographic camera looking along −z, 3D data a perspective view from the +x, +y, +z
            side, framing the bounding box of all frames.
        overwrite: replace an existing ``out_py`` (without it an existing file is refused
            before any input is read, and a file that appears there meanwhile is not
            replaced either).

    Raises:
        ValueError: no files found (naming the pattern), an unknown ``kind`` or ``engine``, bad
            numbers, missing or repeated step numbers, or ``kind='mesh'`` for vertex-only files.
        FileExistsError: ``out_py`` exists and ``overwrite`` is False.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}; valid kinds: {', '.join(map(repr, KINDS))}")
    if str(device).upper() not in DEVICES:
        raise ValueError(f"unknown device {device!r}; valid devices: {', '.join(DEVICES)}")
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
    from ..io.exporters import check_writable

    check_writable(out_py, "script")  # before reading any input
    if not overwrite:
        _refuse_existing(out_py)
    if render_dir is not None:
        check_writable(render_dir, "render folder", folder=True)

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
        "device": str(device).upper(),
    }
    out_py.parent.mkdir(parents=True, exist_ok=True)
    text = _script_text(config)
    compile(text, str(out_py), "exec")  # an error in the script shows here, not inside Blender
    # Python source is UTF-8 (non-ASCII paths); 'x': never onto a file made meanwhile
    empty = out_py.is_file() and not out_py.stat().st_size
    try:
        with open(out_py, "w" if overwrite or empty else "x", encoding="utf-8") as f:
            f.write(text)
    except FileExistsError:
        _refuse_existing(out_py)
        raise
    return out_py


def _refuse_existing(out_py) -> None:
    """``FileExistsError`` naming ``out_py`` if it exists with something in it (a user's
    script is not replaced without asking; an empty file holds nothing to lose)."""
    path = Path(out_py).expanduser()
    if path.is_symlink() or (path.exists() and path.stat().st_size):
        size = path.stat().st_size if path.exists() else 0
        raise FileExistsError(f"{out_py} exists ({size} bytes): pass --overwrite "
                              "(overwrite=True) or choose another --out")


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


# --------------------------------------------------------------------------- running it
def blender_command(script: str | Path, args: Sequence[str] = ()) -> list[str] | None:
    """The command line that runs a written ``script`` (with its ``args``) in Blender, or None.

    Looks, in this order, for ``JAXSPH_BPY_PYTHON`` (a Python with the ``bpy`` module, e.g. the
    ``.venv-bpy`` that ``.ci/run`` makes: bpy pins NumPy < 2, so it lives apart from jaxsph) and
    for a ``blender`` executable on PATH.
    """
    import shutil

    args = [str(a) for a in args]
    python = os.environ.get("JAXSPH_BPY_PYTHON")
    if python:
        return [python, str(script), *args]
    blender = shutil.which("blender")
    if blender:
        return [blender, "-b", "--factory-startup", "--python-exit-code", "1", "-P", str(script),
                "--", *args]
    return None


# --------------------------------------------------------------------------- the script
#: The Blender-side module whose source, settings filled in, is the script.
SCENE_MODULE = "blender_scene.py"
_CONFIG_LINE = re.compile(r"^CONFIG = None$", re.M)


def _script_text(config: dict) -> str:
    """The source of :mod:`jaxsph.viz.blender_scene` with ``config`` as its ``CONFIG``."""
    source = resources.files(__package__).joinpath(SCENE_MODULE).read_text(encoding="utf-8")
    if len(_CONFIG_LINE.findall(source)) != 1:
        raise RuntimeError(f"{SCENE_MODULE} must have exactly one line 'CONFIG = None'")
    settings = "CONFIG = " + pprint.pformat(config, indent=1, width=100, sort_dicts=False)
    return _CONFIG_LINE.sub(lambda _: settings, source, count=1)
