"""jaxsph.viz.blender: the generated Blender script, against a fake ``bpy`` and (when there is one) a real one.

The script is the source of :mod:`jaxsph.viz.blender_scene` with its settings filled in; the
helpers that need no Blender are tested on that module directly.

The real render tests run where ``JAXSPH_BPY_PYTHON`` names a Python with the ``bpy`` module, or a
``blender`` executable is on PATH; they render 48×32 pictures with 2 samples.
"""
from __future__ import annotations

import ast
import json
import math
import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from jaxsph.viz import blender_scene
from jaxsph.viz.blender import blender_command, blender_script
from jaxsph.viz.blender_scene import camera_view, look_euler

# ----------------------------------------------------------------------------- input files
ICO_VERTS = [(-1, 1.618, 0), (1, 1.618, 0), (-1, -1.618, 0), (1, -1.618, 0), (0, -1, 1.618),
             (0, 1, 1.618), (0, -1, -1.618), (0, 1, -1.618), (1.618, 0, -1), (1.618, 0, 1),
             (-1.618, 0, -1), (-1.618, 0, 1)]
ICO_FACES = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
             (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
             (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]


def icosphere(subdivisions=2):
    """Unit ico sphere: vertices (n, 3), triangles (m, 3)."""
    verts = [np.asarray(v, float) / np.linalg.norm(v) for v in ICO_VERTS]
    faces = list(ICO_FACES)
    for _ in range(subdivisions):
        middle, finer = {}, []

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in middle:
                p = verts[a] + verts[b]
                verts.append(p / np.linalg.norm(p))
                middle[key] = len(verts) - 1
            return middle[key]

        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            finer += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = finer
    return np.array(verts), np.array(faces)


def write_obj(path, verts, faces):
    lines = ["# test mesh"] + ["v %.6f %.6f %.6f" % tuple(v) for v in verts]
    lines += ["f %d %d %d" % tuple(f + 1) for f in faces]
    Path(path).write_text("\n".join(lines) + "\n")


def write_particles(path, xyz, extra=True):
    """Binary PLY vertex element: x, y, z (+ vx, vy, vz, density, pressure), float32."""
    plyfile = pytest.importorskip("plyfile")
    names = ["x", "y", "z"] + (["vx", "vy", "vz", "density", "pressure"] if extra else [])
    data = np.zeros(len(xyz), [(n, "f4") for n in names])
    for i, n in enumerate("xyz"):
        data[n] = xyz[:, i]
    if extra:
        data["density"] = 1000.0
    plyfile.PlyData([plyfile.PlyElement.describe(data, "vertex")]).write(str(path))


def write_ply_mesh(path, verts, faces):
    """Binary PLY surface: float32 vertices, int32 triangle indices."""
    plyfile = pytest.importorskip("plyfile")
    v = np.zeros(len(verts), [("x", "f4"), ("y", "f4"), ("z", "f4")])
    v["x"], v["y"], v["z"] = verts.T
    f = np.zeros(len(faces), [("vertex_indices", "i4", (3,))])
    f["vertex_indices"] = faces
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex"),
                     plyfile.PlyElement.describe(f, "face", len_types={"vertex_indices": "u1"},
                                                 val_types={"vertex_indices": "i4"})]
                    ).write(str(path))


DX = 0.05


def fluid_block(shift=0.0, nx=10, ny=8):
    x, y = np.meshgrid((np.arange(nx) + 0.5) * DX + shift, (np.arange(ny) + 0.5) * DX)
    return np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)


def boundary_rows():
    x = (np.arange(-3, 16) + 0.5) * DX
    rows = [np.stack([x, np.full_like(x, -(k + 0.5) * DX), np.zeros_like(x)], 1) for k in range(3)]
    return np.concatenate(rows)


def wheel_ring(angle=0.0, n=12, centre=(0.6, 0.3), r=0.08):
    t = angle + 2 * np.pi * np.arange(n) / n
    return np.stack([centre[0] + r * np.cos(t), centre[1] + r * np.sin(t), np.zeros(n)], 1)


def mesh_frames(folder, steps=(10, 9)):
    """OBJ ico spheres ``surface_{step}.obj`` (no zero padding: 10 sorts before 9 as text)."""
    folder.mkdir(parents=True, exist_ok=True)
    verts, faces = icosphere(2)
    paths = {}
    for k, step in enumerate(steps):
        paths[step] = folder / f"surface_{step}.obj"
        write_obj(paths[step], 0.5 * verts + [0.3 * k, 1.0, 0.0], faces)
    return dict(sorted(paths.items()))


def particle_frames(folder, steps=(0, 20, 40), wheel_steps=(20, 40)):
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for k, step in enumerate(steps):
        paths[step] = folder / f"fluid_{step:08d}.ply"
        write_particles(paths[step], fluid_block(shift=0.01 * k))
    for k, step in enumerate(wheel_steps):
        write_particles(folder / f"wheel_{step:08d}.ply", wheel_ring(0.3 * k), extra=False)
    write_particles(folder / "boundary.ply", boundary_rows(), extra=False)
    return paths


SQUARE = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)


def contour_loops(shift=0.0):
    """A water square with a square hole, and a droplet: closed loops (z = 0), as 2D surfaces."""
    return [0.4 * SQUARE + [shift, 0], 0.4 * (0.5 * SQUARE[::-1] + 0.25) + [shift, 0],
            0.08 * SQUARE + [0.5 + shift, 0.1]]


def write_contour(path, loops):
    """2D surface files as jaxsph.surface writes them: OBJ ``l`` loops or PLY ``edge`` pairs."""
    verts = np.column_stack([np.concatenate(loops), np.zeros(sum(map(len, loops)))])
    starts = np.cumsum([0] + [len(loop) for loop in loops])
    if Path(path).suffix == ".obj":
        lines = ["v %.6f %.6f %.6f" % tuple(v) for v in verts]
        lines += ["l " + " ".join(str(i + 1) for i in [*range(a, b), a])
                  for a, b in zip(starts[:-1], starts[1:])]
        Path(path).write_text("\n".join(lines) + "\n")
        return
    plyfile = pytest.importorskip("plyfile")
    edges = np.concatenate([np.column_stack([np.arange(a, b), np.roll(np.arange(a, b), -1)])
                            for a, b in zip(starts[:-1], starts[1:])])
    v = np.zeros(len(verts), [("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    v["x"], v["y"], v["z"] = verts.T
    e = np.zeros(len(edges), [("vertex1", "<i4"), ("vertex2", "<i4")])
    e["vertex1"], e["vertex2"] = edges.T
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex"),
                     plyfile.PlyElement.describe(e, "edge")], text=False, byte_order="<"
                    ).write(str(path))


# ----------------------------------------------------------------------------- a fake bpy
FAKE_BPY = textwrap.dedent('''
    """A stand-in for Blender's bpy: accepts any attribute use, records operators to a JSON log."""
    import json
    import os

    _LOG = os.environ["FAKE_BPY_LOG"]


    def _log(**record):
        with open(_LOG, "a") as f:
            f.write(json.dumps(record, default=repr) + "\\n")


    class Stub:
        def __init__(self, name="stub"):
            object.__setattr__(self, "_name", name)
            object.__setattr__(self, "_attrs", {})
            object.__setattr__(self, "_items", {})

        def __getattr__(self, key):
            if key.startswith("__"):
                raise AttributeError(key)
            attrs = object.__getattribute__(self, "_attrs")
            if key not in attrs:
                attrs[key] = Stub(self._name + "." + key)
            return attrs[key]

        def __setattr__(self, key, value):
            self._attrs[key] = value

        def __call__(self, *args, **kwargs):
            return Stub(self._name + "()")

        def __getitem__(self, key):
            return self._items.setdefault(key, Stub("%s[%r]" % (self._name, key)))

        def __setitem__(self, key, value):
            self._items[key] = value

        def __iter__(self):
            return iter(())

        def __len__(self):
            return 0

        def __repr__(self):
            return "<%s>" % self._name


    class Object(Stub):
        source = None  # the file an import operator made it from


    class Objects:
        def __init__(self):
            self.items = []

        def __iter__(self):
            return iter(list(self.items))

        def __len__(self):
            return len(self.items)

        def new(self, name, data=None):
            obj = Object("objects[%r]" % name)
            obj.name, obj.data = name, data
            self.items.append(obj)
            return obj

        def remove(self, obj, do_unlink=True):
            self.items.remove(obj)
            _log(op="objects.remove", name=obj.name, source=obj.source)


    data = Stub("bpy.data")
    data.objects = Objects()
    context = Stub("bpy.context")
    context.scene = Stub("scene")
    app = Stub("bpy.app")
    app.version = (5, 0, 1)
    app.version_string = "5.0.1 (fake)"
    app.background = True
    types = Stub("bpy.types")
    props = Stub("bpy.props")
    utils = Stub("bpy.utils")


    class _Device:
        def __init__(self, name, kind):
            self.name, self.type, self.use = name, kind, False


    class _CyclesPreferences:
        """Cycles' add-on preferences as on Linux (no METAL); a GPU if FAKE_BPY_GPU names one."""
        BUILT = ("NONE", "CUDA", "OPTIX", "HIP", "ONEAPI")

        def __init__(self):
            self._type = "NONE"
            gpu = os.environ.get("FAKE_BPY_GPU")
            self.devices = [_Device("fake CPU", "CPU")]
            if gpu:
                self.devices.append(_Device("fake GPU", gpu))

        @property
        def compute_device_type(self):
            return self._type

        @compute_device_type.setter
        def compute_device_type(self, value):
            if value not in self.BUILT:
                raise TypeError('enum "%s" not found in %r' % (value, self.BUILT))
            self._type = value

        def refresh_devices(self):
            pass

        def get_devices_for_type(self, kind):
            return [d for d in self.devices if d.type in (kind, "CPU")]


    cycles_preferences = _CyclesPreferences()
    context.preferences = Stub("preferences")
    context.preferences.addons["cycles"] = Stub("addon")
    context.preferences.addons["cycles"].preferences = cycles_preferences


    class _Operators:
        def __init__(self, module):
            self._module = module

        def __getattr__(self, name):
            op = self._module + "." + name

            def call(*args, **kwargs):
                record = dict(op=op, kwargs=kwargs)
                if os.environ.get("FAKE_BPY_FAIL") == op:
                    raise RuntimeError("fake failure in " + op)
                if op in ("wm.obj_import", "wm.ply_import"):
                    path = kwargs["filepath"]
                    obj = data.objects.new(os.path.basename(path), Stub("mesh"))
                    object.__setattr__(obj, "source", path)  # the instance, not Stub attrs
                elif op == "render.render":
                    scene = context.scene
                    r = scene.render
                    record.update(filepath=r.filepath, resolution=[r.resolution_x, r.resolution_y],
                                  engine=r.engine, samples=scene.cycles.samples,
                                  device=scene.cycles.device,
                                  compute=cycles_preferences.compute_device_type,
                                  used=[d.name for d in cycles_preferences.devices if d.use],
                                  alive=[o.source for o in data.objects if o.source])
                    if kwargs.get("write_still"):
                        open(r.filepath, "wb").close()
                _log(**record)
                return {"FINISHED"}
            return call


    class _Ops:
        def __getattr__(self, module):
            return _Operators(module)


    ops = _Ops()
''')


def run_fake(script, args, tmp_path, sep=False):
    """Run ``script`` with the fake bpy in a subprocess; return (log records, stdout)."""
    fake = tmp_path / "fake_bpy"
    (fake / "bpy").mkdir(parents=True, exist_ok=True)
    (fake / "bpy" / "__init__.py").write_text(FAKE_BPY)
    log = tmp_path / f"bpy_log_{time.monotonic_ns()}.jsonl"
    env = dict(os.environ, FAKE_BPY_LOG=str(log), PYTHONPATH=str(fake))
    argv = [sys.executable, str(script)] + (["--"] if sep else []) + [str(a) for a in args]
    proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    records = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    return records, proc.stdout


def ops(records, *names):
    return [r for r in records if r["op"] in names]


def config_node(text):
    """The script's ``CONFIG = {...}`` assignment (module level)."""
    nodes = [node for node in ast.parse(text).body if isinstance(node, ast.Assign)
             and [getattr(target, "id", None) for target in node.targets] == ["CONFIG"]]
    assert len(nodes) == 1, f"{len(nodes)} CONFIG assignments"
    return nodes[0]


def read_config(script):
    """The settings of a generated script, read as a literal (the script does not run)."""
    return ast.literal_eval(config_node(Path(script).read_text()).value)


# ----------------------------------------------------------------------------- the scene module
SCENE_FILE = Path(blender_scene.__file__)


def test_scene_module_imports_only_the_standard_library():
    """At import time only the standard library; ``bpy`` only inside functions; no jaxsph."""
    tree = ast.parse(SCENE_FILE.read_text())
    inside = {id(node) for fn in ast.walk(tree) if isinstance(fn, ast.FunctionDef)
              for node in ast.walk(fn)}
    seen = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"line {node.lineno}: a relative import"
            names = [node.module]
        else:
            continue
        for name in names:
            top = name.split(".")[0]
            seen.append(top)
            where = f"{SCENE_FILE.name}:{node.lineno}: import {name}"
            if id(node) in inside:
                assert top in sys.stdlib_module_names or top == "bpy", where
            else:
                assert top in sys.stdlib_module_names and top != "__future__", where
    assert "bpy" in seen and "jaxsph" not in seen


def test_scene_module_imports_and_refuses_to_run_without_settings(tmp_path):
    code = textwrap.dedent(f"""
        import importlib.util, sys
        spec = importlib.util.spec_from_file_location("scene", {str(SCENE_FILE)!r})
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        assert module.CONFIG is None
        print(sorted(m for m in ("bpy", "numpy", "jaxsph") if m in sys.modules))
    """)
    proc = subprocess.run([sys.executable, "-I", "-c", code], capture_output=True, text=True,
                          timeout=60, cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout.strip() == "[]", proc.stdout + proc.stderr
    proc = subprocess.run([sys.executable, "-I", str(SCENE_FILE)], capture_output=True,
                          text=True, timeout=60, cwd=tmp_path)
    assert proc.returncode == 1 and "blender_script" in proc.stderr, proc.stdout + proc.stderr


def test_script_is_the_module_source_with_settings(tmp_path):
    mesh_frames(tmp_path / "m")
    text = blender_script(tmp_path / "m", tmp_path / "r.py").read_text()
    node = config_node(text)
    lines = text.splitlines(keepends=True)
    restored = lines[:node.lineno - 1] + ["CONFIG = None\n"] + lines[node.end_lineno:]
    assert "".join(restored) == SCENE_FILE.read_text()


def test_frame_selection_and_script_arguments():
    select, script_argv = blender_scene.select, blender_scene.script_argv
    assert select(None, 4) == [0, 1, 2, 3] and select("1:3", 4) == [1, 2]
    assert select("::2", 5) == [0, 2, 4] and select("0, -1,2", 4) == [0, 3, 2]
    assert select("-2:", 4) == [2, 3]
    for bad in ("4", "1:2:3:4", "x"):
        with pytest.raises((ValueError, IndexError)):
            select(bad, 4)
    assert script_argv(["blender", "-b", "-P", "r.py", "--", "--samples", "3"]) == ["--samples",
                                                                                    "3"]
    assert script_argv([blender_scene.__file__, "--frames", "0"]) == ["--frames", "0"]
    assert script_argv(["blender", "-b"]) == []


# ----------------------------------------------------------------------------- validation
def test_validation_errors(tmp_path):
    frames = mesh_frames(tmp_path / "meshes")
    with pytest.raises(ValueError, match=r"unknown kind 'volume'.*'auto', 'mesh', 'particles'"):
        blender_script(tmp_path / "meshes", tmp_path / "r.py", kind="volume")
    pattern = str(tmp_path / "nothing" / "surface_*.obj")
    with pytest.raises(ValueError, match=re.escape(repr(pattern))):
        blender_script(pattern, tmp_path / "r.py")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"surface_\*\.ply.*fluid_\*\.ply.*empty"):
        blender_script(tmp_path / "empty", tmp_path / "r.py")
    with pytest.raises(ValueError, match="fluid_"):  # a folder of meshes has no particle files
        blender_script(tmp_path / "meshes", tmp_path / "r.py", kind="particles")
    with pytest.raises(ValueError, match="does not exist"):
        blender_script(tmp_path / "missing.obj", tmp_path / "r.py")
    with pytest.raises(ValueError, match="unknown engine"):
        blender_script(list(frames.values()), tmp_path / "r.py", engine="POVRAY")
    with pytest.raises(ValueError, match="unknown camera keys"):
        blender_script(list(frames.values()), tmp_path / "r.py", camera={"fov": 30})
    with pytest.raises(ValueError, match="resolution"):
        blender_script(list(frames.values()), tmp_path / "r.py", resolution=(0, 10))
    ascii_ply = tmp_path / "fluid_00000001.ply"  # ASCII, by hand: no plyfile needed here
    block = fluid_block()
    ascii_ply.write_text(f"ply\nformat ascii 1.0\ncomment by hand\nelement vertex {len(block)}\n"
                         "property float x\nproperty float y\nproperty float z\n"
                         "property float density\nend_header\n"
                         + "".join("%g %g %g 1000\n" % tuple(p) for p in block))
    with pytest.raises(ValueError, match="no faces"):
        blender_script(ascii_ply, tmp_path / "r.py", kind="mesh")
    assert not (tmp_path / "r.py").exists()
    ok = blender_script(ascii_ply, tmp_path / "ok.py")  # auto: vertices only, so particles
    config = read_config(ok)
    assert config["kind"] == "particles" and config["radius"] == {"fluid": pytest.approx(DX / 2)}
    (tmp_path / "noname.obj").write_text((tmp_path / "meshes" / "surface_9.obj").read_text())
    with pytest.raises(ValueError, match="no step number"):
        blender_script([tmp_path / "noname.obj", frames[9]], tmp_path / "r.py")
    twin = mesh_frames(tmp_path / "m2", steps=(9,))[9]
    with pytest.raises(ValueError, match="two frame files for step 9"):
        blender_script([frames[9], twin], tmp_path / "r.py")
    assert not (tmp_path / "r.py").exists()


# ----------------------------------------------------------------------------- the script's text
def test_script_compiles_with_absolute_paths_in_step_order(tmp_path, monkeypatch):
    mesh_frames(tmp_path / "meshes", steps=(10, 9, 100))
    monkeypatch.chdir(tmp_path)
    script = blender_script("meshes/surface_*.obj", "out/render.py")  # relative on purpose
    assert script == (tmp_path / "out" / "render.py") and script.is_file()
    text = script.read_text()
    compile(text, str(script), "exec")
    assert "import jaxsph" not in text and "from jaxsph" not in text
    where = [text.find(repr(str(tmp_path / "meshes" / f"surface_{s}.obj"))) for s in (9, 10, 100)]
    assert all(i > 0 for i in where) and where == sorted(where), where
    assert repr(str(tmp_path / "out" / "render")) in text  # default render folder, absolute
    config = read_config(script)
    assert [f["step"] for f in config["frames"]] == [9, 10, 100]
    assert config["kind"] == "mesh" and not config["planar"] and config["radius"] == {}


def test_particle_config_radius_and_companions(tmp_path):
    paths = particle_frames(tmp_path / "out")
    script = blender_script(tmp_path / "out", tmp_path / "render.py", render_dir=tmp_path / "png")
    config = read_config(script)
    assert config["kind"] == "particles" and config["planar"]
    assert [f["step"] for f in config["frames"]] == [0, 20, 40]
    assert [[(f["role"], f["path"]) for f in fr["files"]] for fr in config["frames"]] == [
        [("fluid", str(paths[0]))],
        [("fluid", str(paths[20])), ("wheel", str(tmp_path / "out" / "wheel_00000020.ply"))],
        [("fluid", str(paths[40])), ("wheel", str(tmp_path / "out" / "wheel_00000040.ply"))]]
    assert config["static"] == [{"path": str(tmp_path / "out" / "boundary.ply"),
                                 "role": "boundary", "shape": "points"}]
    assert config["radius"]["fluid"] == pytest.approx(DX / 2, rel=1e-5)
    assert config["radius"]["boundary"] == pytest.approx(DX / 2, rel=1e-5)
    lo, hi = np.array(config["bbox"])
    assert lo[:2] == pytest.approx([-3 * DX, -3 * DX], rel=1e-5)  # the lowest centres - radius
    assert hi[0] == pytest.approx(16 * DX, rel=1e-5)
    assert config["render_dir"] == str(tmp_path / "png")
    fixed = blender_script(tmp_path / "out", tmp_path / "r2.py", particle_radius=0.01)
    assert set(read_config(fixed)["radius"].values()) == {0.01}


def test_ply_surface_config(tmp_path):
    verts, faces = icosphere(1)
    write_ply_mesh(tmp_path / "surface_00000003.ply", 0.25 * verts + [1.0, 2.0, 3.0], faces)
    write_ply_mesh(tmp_path / "surface_00000001.ply", 0.25 * verts, faces)
    (tmp_path / "surface_00000002.obj").write_text("v 0 0 0\n")  # PLY wins in a folder
    script = blender_script(tmp_path, tmp_path / "r.py", kind="auto")
    config = read_config(script)
    assert config["kind"] == "mesh" and [f["step"] for f in config["frames"]] == [1, 3]
    assert config["frames"][0]["files"][0]["shape"] == "faces" and not config["planar"]
    np.testing.assert_allclose(config["bbox"], [[-0.25, -0.25, -0.25], [1.25, 2.25, 3.25]],
                               atol=1e-6)


def test_contour_config(tmp_path):
    write_contour(tmp_path / "surface_00000002.obj", contour_loops())
    write_contour(tmp_path / "surface_00000004.obj", contour_loops(0.1))
    write_particles(tmp_path / "boundary.ply", boundary_rows(), extra=False)
    script = blender_script(tmp_path, tmp_path / "r.py")
    config = read_config(script)
    assert config["kind"] == "mesh" and config["planar"]
    assert [fr["files"][0]["shape"] for fr in config["frames"]] == ["lines", "lines"]
    assert config["static"][0]["shape"] == "points" and set(config["radius"]) == {"boundary"}
    records, _ = run_fake(script, ["--frames", "-1"], tmp_path)
    assert [r["kwargs"]["filepath"] for r in ops(records, "wm.obj_import", "wm.ply_import")] == [
        str(tmp_path / "boundary.ply"), str(tmp_path / "surface_00000004.obj")]
    with pytest.raises(ValueError, match="not planar"):
        lifted = [np.column_stack([loop, np.full(len(loop), z)]) for z, loop in
                  enumerate(contour_loops())]
        path = tmp_path / "lifted" / "surface_00000001.obj"
        path.parent.mkdir()
        path.write_text("".join("v %g %g %g\n" % tuple(p) for p in np.concatenate(lifted))
                        + "l 1 2 3 4 1\n")
        blender_script(path, tmp_path / "r2.py")


def test_camera_math(tmp_path, monkeypatch):
    mesh_frames(tmp_path / "m")
    def matrix(euler):  # Blender's XYZ Euler: R = Rz Ry Rx
        a, b, c = euler
        rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
        ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
        rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
        return rz @ ry @ rx

    for forward in ([0, 0, -1], [1, -2, -3], [0.3, -1, -0.5], [-1, 0, 0], [0, -1, 0]):
        m = matrix(look_euler(forward, [0, 1, 0]))
        f = np.asarray(forward, float) / np.linalg.norm(forward)
        assert m @ [0, 0, -1] == pytest.approx(f, abs=1e-9)  # the camera looks along -Z
        if abs(f[1]) < 0.99:
            up = m @ [0, 1, 0]
            assert up[1] > 0 and abs(up @ np.cross(f, [0, 1, 0])) < 1e-9  # upright, no roll
    assert look_euler([0, 0, -1], [0, 1, 0]) == pytest.approx([0, 0, 0])

    box = [[0.0, 0.0, 0.0], [2.0, 1.0, 0.0]]
    for res in ((960, 540), (300, 600), (400, 100)):
        view = camera_view(res, bbox=box, planar=True, user={})
        assert view["type"] == "ORTHO" and view["rotation"] == pytest.approx([0, 0, 0])
        w, h = res
        across = view["ortho_scale"] * (1 if w >= h else w / h)  # visible width and height
        down = view["ortho_scale"] * (h / w if w >= h else 1)
        assert 2.0 <= across and 1.0 <= down and min(across / 2.0, down / 1.0) < 1.1
        assert view["location"][:2] == pytest.approx([1.0, 0.5])
        assert view["clip_start"] < view["location"][2] < view["clip_end"]
    view = camera_view((960, 540), bbox=[[-1, -1, -1], [1, 1, 1]], planar=False, user={})
    loc = np.array(view["location"])
    assert view["type"] == "PERSP" and np.linalg.norm(loc) > math.sqrt(3)
    forward = matrix(view["rotation"]) @ [0, 0, -1]
    assert forward == pytest.approx(-loc / np.linalg.norm(loc), abs=1e-9)  # aimed at the centre
    assert view["clip_start"] < np.linalg.norm(loc) - math.sqrt(3)
    assert view["clip_end"] > np.linalg.norm(loc) + math.sqrt(3)
    user = {"location": [0, 5, 0.5], "target": [0, 0, 0.5], "type": "ORTHO", "ortho_scale": 3.0}
    view = camera_view((960, 540), bbox=[[-1, -1, -1], [1, 1, 1]], planar=False, user=user)
    assert view["location"] == [0, 5, 0.5] and (view["type"], view["ortho_scale"]) == ("ORTHO", 3)
    assert matrix(view["rotation"]) @ [0, 0, -1] == pytest.approx([0, -1, 0], abs=1e-9)
    script = blender_script(tmp_path / "m", tmp_path / "c.py", camera=dict(user, lens=35))
    config = read_config(script)
    monkeypatch.setattr(blender_scene, "CONFIG", config)  # as in the script: CONFIG's camera
    assert config["camera"]["lens"] == 35 and camera_view((64, 48))["lens"] == 35


# ----------------------------------------------------------------------------- fake bpy runs
def test_fake_bpy_mesh_frames(tmp_path):
    frames = mesh_frames(tmp_path / "m", steps=(10, 9, 100))
    render = tmp_path / "png"
    script = blender_script(tmp_path / "m", tmp_path / "r.py", render_dir=render, samples=7)
    records, stdout = run_fake(script, [], tmp_path)
    assert records[0]["op"] == "wm.read_factory_settings"
    imports = ops(records, "wm.obj_import", "wm.ply_import")
    assert [r["kwargs"]["filepath"] for r in imports] == [str(p) for p in frames.values()]
    assert all(r["op"] == "wm.obj_import" for r in imports)
    assert {(r["kwargs"]["forward_axis"], r["kwargs"]["up_axis"]) for r in imports} == {("Y", "Z")}
    renders = ops(records, "render.render")
    assert [r["filepath"] for r in renders] == [str(render / f"frame_{s:08d}.png")
                                                for s in (9, 10, 100)]
    assert all(r["kwargs"] == {"write_still": True} for r in renders)
    assert [r["alive"] for r in renders] == [[str(p)] for p in frames.values()]  # one at a time
    assert {(r["engine"], r["device"], r["samples"]) for r in renders} == {("CYCLES", "CPU", 7)}
    assert {tuple(r["resolution"]) for r in renders} == {(960, 540)}
    assert len(ops(records, "objects.remove")) == 3
    assert stdout.count("[jaxsph-blender] frame ") == 3


def test_fake_bpy_particles_with_overrides(tmp_path):
    paths = particle_frames(tmp_path / "out", steps=(0, 20, 40, 60), wheel_steps=(20, 40))
    script = blender_script(tmp_path / "out", tmp_path / "r.py")
    other = tmp_path / "elsewhere"
    args = ["--samples", 4, "--resolution", 64, 48, "--frames", "1:3", "--render-dir", other]
    records, _ = run_fake(script, args, tmp_path, sep=True)
    imports = [r["kwargs"]["filepath"] for r in ops(records, "wm.obj_import", "wm.ply_import")]
    out = tmp_path / "out"
    assert imports == [str(out / "boundary.ply"), str(paths[20]), str(out / "wheel_00000020.ply"),
                       str(paths[40]), str(out / "wheel_00000040.ply")]
    renders = ops(records, "render.render")
    assert [r["filepath"] for r in renders] == [str(other / "frame_00000020.png"),
                                                str(other / "frame_00000040.png")]
    assert {(tuple(r["resolution"]), r["samples"]) for r in renders} == {((64, 48), 4)}
    assert renders[1]["alive"] == [str(out / "boundary.ply"), str(paths[40]),
                                   str(out / "wheel_00000040.ply")]
    assert sorted(p.name for p in other.iterdir()) == ["frame_00000020.png", "frame_00000040.png"]

    # --skip-existing renders only what is missing; I,J lists and negative indices work
    records, stdout = run_fake(script, ["--render-dir", other, "--frames", "0,-1,2",
                                        "--skip-existing"], tmp_path)
    assert [r["filepath"] for r in ops(records, "render.render")] == [
        str(other / "frame_00000000.png"), str(other / "frame_00000060.png")]
    assert "exists, skipped" in stdout


def test_fake_bpy_errors_exit_nonzero(tmp_path):
    particle_frames(tmp_path / "out", steps=(0, 1), wheel_steps=())
    script = blender_script(tmp_path / "out", tmp_path / "r.py")
    fake = tmp_path / "fake_bpy"
    (fake / "bpy").mkdir(parents=True)
    (fake / "bpy" / "__init__.py").write_text(FAKE_BPY)
    env = dict(os.environ, FAKE_BPY_LOG=str(tmp_path / "log"), PYTHONPATH=str(fake))
    proc = subprocess.run([sys.executable, str(script), "--frames", "5"], env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "there are 2 frames" in proc.stderr
    env["FAKE_BPY_FAIL"] = "render.render"
    proc = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 1 and "RuntimeError: fake failure in render.render" in proc.stderr


def test_gpu_device_selection_and_fallback(tmp_path, capsys, monkeypatch):
    """--device GPU: the script picks the first back end with a device, else says so and
    renders on the CPU; the default stays the CPU."""
    from jaxsph.cli import main

    particle_frames(tmp_path / "out", steps=(0,), wheel_steps=())
    assert read_config(blender_script(tmp_path / "out", tmp_path / "cpu.py"))["device"] == "CPU"
    assert main(["blender-script", str(tmp_path / "out"), "--out", str(tmp_path / "gpu.py"),
                 "--device", "gpu"]) == 0
    script = tmp_path / "gpu.py"
    assert read_config(script)["device"] == "GPU"
    text = script.read_text()
    assert "get_devices_for_type" in text and "compute_device_type" in text
    with pytest.raises(ValueError, match="valid devices: CPU, GPU"):
        blender_script(tmp_path / "out", tmp_path / "x.py", device="TPU")
    with pytest.raises(SystemExit):
        main(["blender-script", str(tmp_path / "out"), "--out", str(tmp_path / "x.py"),
              "--device", "TPU"])
    assert "invalid choice" in capsys.readouterr().err

    records, stdout = run_fake(script, [], tmp_path)  # no GPU: fall back, say so, render
    (r,) = ops(records, "render.render")
    assert (r["device"], r["compute"], r["used"]) == ("CPU", "NONE", [])
    assert "no GPU for Cycles (tried OPTIX, CUDA, HIP, METAL, ONEAPI): rendering on the CPU" in stdout
    for gpu in ("CUDA", "HIP"):  # a GPU of that back end: used, without the CPU beside it
        monkeypatch.setenv("FAKE_BPY_GPU", gpu)
        records, stdout = run_fake(script, [], tmp_path)
        (r,) = ops(records, "render.render")
        assert (r["device"], r["compute"], r["used"]) == ("GPU", gpu, ["fake GPU"])
        assert f"device GPU: {gpu} | fake GPU" in stdout
    monkeypatch.setenv("FAKE_BPY_GPU", "OPTIX")
    # a CPU-device script keeps the CPU even where a GPU exists; --device overrides
    records, _ = run_fake(tmp_path / "cpu.py", [], tmp_path)
    assert ops(records, "render.render")[0]["device"] == "CPU"
    records, _ = run_fake(tmp_path / "cpu.py", ["--device", "gpu"], tmp_path)
    assert ops(records, "render.render")[0]["compute"] == "OPTIX"


# ----------------------------------------------------------------------------- real renders
def bpy_command():
    """How to run a script in Blender's Python (``blender_command``), or None."""
    if blender_command("script.py") is None:
        return None
    return blender_command


needs_bpy = pytest.mark.skipif(bpy_command() is None,
                               reason="no Blender: set JAXSPH_BPY_PYTHON or put blender on PATH")
TINY = ["--samples", "2", "--resolution", "48", "32", "--threads", "2"]


def render(script, tmp_path, extra=()):
    start = time.perf_counter()
    proc = subprocess.run(bpy_command()(script, TINY + list(extra)), capture_output=True,
                          text=True, timeout=600, cwd=tmp_path)
    seconds = time.perf_counter() - start
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    assert "Traceback" not in proc.stdout + proc.stderr, proc.stdout + proc.stderr
    print(f"real Blender render: {seconds:.1f} s")
    return proc.stdout


def load_png(path):
    from matplotlib.image import imread
    image = imread(str(path))
    assert image.shape[:2] == (32, 48), image.shape
    return image[..., :3].astype(float)


def foreground(image):
    """Pixels that differ from the background (the top-left corner's colour)."""
    assert np.ptp(image) > 0.05 and len(np.unique(image.reshape(-1, 3), axis=0)) > 10  # not flat
    mask = np.abs(image - image[0, 0]).max(axis=-1) > 0.04
    assert 0.02 < mask.mean() < 0.98, mask.mean()
    return mask


@needs_bpy
def test_real_render_meshes(tmp_path):
    frames = mesh_frames(tmp_path / "m", steps=(10, 9))
    png = tmp_path / "png"
    script = blender_script(tmp_path / "m", tmp_path / "render.py", render_dir=png)
    stdout = render(script, tmp_path)
    assert stdout.count("[jaxsph-blender] frame ") == 2
    assert sorted(p.name for p in png.iterdir()) == ["frame_00000009.png", "frame_00000010.png"]
    masks = [foreground(load_png(png / f"frame_{s:08d}.png")) for s in frames]
    union = masks[0] | masks[1]
    rows, cols = np.nonzero(union)
    # both spheres together are framed: centred, and inside the picture
    assert abs((rows.min() + rows.max()) / 2 - 15.5) < 4 and abs((cols.min() + cols.max()) / 2 - 23.5) < 5
    assert rows.min() > 0 and rows.max() < 31 and cols.min() > 0 and cols.max() < 47
    assert np.nonzero(masks[0])[1].mean() > np.nonzero(masks[1])[1].mean() + 1  # step 9: right


@needs_bpy
def test_real_render_particles(tmp_path):
    particle_frames(tmp_path / "out", steps=(0, 20), wheel_steps=(20,))
    verts, faces = icosphere(1)
    write_ply_mesh(tmp_path / "surface_00000000.ply", 0.1 * verts + [0.2, 0.2, 0], faces)
    png = tmp_path / "png"
    script = blender_script(tmp_path / "out", tmp_path / "render.py", render_dir=png)
    render(script, tmp_path)
    assert sorted(p.name for p in png.iterdir()) == ["frame_00000000.png", "frame_00000020.png"]
    first, second = (load_png(png / f"frame_{s:08d}.png") for s in (0, 20))
    mask = foreground(first)
    cols = np.nonzero(mask.any(axis=0))[0]
    assert cols.min() <= 0.1 * 48 and cols.max() >= 0.9 * 48  # the boundary spans the width
    rows = np.nonzero(mask.any(axis=1))[0]
    assert rows.min() <= 0.15 * 32 and rows.max() >= 0.85 * 32  # ... and fluid + boundary the height
    grey, water = first[-2, 24], first[8, 20]  # a boundary sphere, a fluid sphere (y up: row 0 top)
    assert abs(grey[0] - grey[2]) < 0.05 and water[2] > water[0] + 0.02, (grey, water)
    foreground(second)
    assert np.abs(second - first).max() > 0.1  # the wheel (and the moved fluid) show

    # a PLY surface mesh renders too (int32 faces)
    stdout = render(blender_script(tmp_path / "surface_00000000.ply", tmp_path / "s.py",
                                   render_dir=png / "surface"), tmp_path)
    assert "(mesh)" in stdout
    foreground(load_png(png / "surface" / "frame_00000000.png"))


@needs_bpy
def test_real_render_contours(tmp_path):
    """2D surfaces (closed loops, OBJ lines and PLY edges) render as filled sheets with holes."""
    write_contour(tmp_path / "surface_00000000.obj", contour_loops())
    write_contour(tmp_path / "surface_00000001.ply", contour_loops())
    png = tmp_path / "png"
    script = blender_script(tmp_path, tmp_path / "render.py", kind="mesh", render_dir=png)
    render(script, tmp_path)
    # the folder has a PLY surface, so PLY is taken; render the OBJ one as well
    script = blender_script(tmp_path / "surface_00000000.obj", tmp_path / "obj.py",
                            render_dir=png)
    render(script, tmp_path)
    for step in (0, 1):
        image = load_png(png / f"frame_{step:08d}.png")
        mask = foreground(image)
        # bbox x: 0..0.58, y: 0..0.4 → 48×32 ortho, scale 1.06·0.6 across; the hole's centre
        # (0.2, 0.2) and the water between hole and edge (0.05, 0.2)
        col = lambda x: int((x - 0.29) / (1.06 * 0.6) * 48 + 24)  # noqa: E731
        row = lambda y: int(16 - (y - 0.2) / (1.06 * 0.6) * 48)  # noqa: E731
        assert not mask[row(0.2), col(0.2)], "the hole is filled"
        assert mask[row(0.2), col(0.05)] and mask[row(0.05), col(0.2)], "the water is missing"
        assert mask[row(0.14), col(0.54)], "the droplet is missing"


@needs_bpy
def test_real_render_gpu_request(tmp_path):
    """--device GPU in real Blender: a GPU where it finds one, else the CPU; a picture anyway."""
    write_obj(tmp_path / "surface_00000000.obj", *icosphere(1))
    png = tmp_path / "png"
    script = blender_script(tmp_path, tmp_path / "render.py", render_dir=png, device="GPU")
    stdout = render(script, tmp_path)
    assert ("rendering on the CPU" in stdout) != ("[jaxsph-blender] device GPU:" in stdout), stdout
    foreground(load_png(png / "frame_00000000.png"))
