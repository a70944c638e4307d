"""Render SPH frames with Blender; written by jaxsph.viz.blender.blender_script (standalone).

    blender -b --python-exit-code 1 -P THIS_SCRIPT.py -- [overrides]
    python THIS_SCRIPT.py [overrides]            # where bpy is installed as a Python module

Overrides: --samples N, --resolution W H, --frames A:B[:C] (frame indices, as a Python slice; or
I,J,K), --render-dir DIR, --engine NAME, --device CPU|GPU (Cycles; GPU: the first of OptiX,
CUDA, HIP, Metal, oneAPI that Blender finds, else the CPU with a message), --threads N (0: all
cores), --no-denoise, --transparent (alpha background), --skip-existing (keep PNGs already
rendered).
Each frame is imported, rendered to frame_{step:08d}.png and deleted again.

The source is the module jaxsph.viz.blender_scene, written out with its CONFIG line replaced by
the run's settings. So it imports only the standard library, and bpy only inside functions: the
module imports, and its helpers run, without Blender.
"""
import argparse
import math
import os
import sys
import time
import traceback

# The settings, a dict literal: blender_script fills them in (None in the module itself).
CONFIG = None

WATER = dict(color=(0.3, 0.6, 0.92, 1.0), roughness=0.02, transmission=1.0, ior=1.33)
MATERIALS = {
    "fluid": WATER,
    "boundary": dict(color=(0.45, 0.45, 0.45, 1.0), roughness=0.6, transmission=0.0, ior=1.5),
    "wheel": dict(color=(0.45, 0.28, 0.15, 1.0), roughness=0.5, transmission=0.0, ior=1.5),
}
WORLD_COLOR = (0.85, 0.88, 0.92, 1.0)
DEVICES = ("CPU", "GPU")
#: Cycles GPU back ends, in the order tried: OptiX before CUDA on NVIDIA cards (RT cores).
GPU_BACKENDS = ("OPTIX", "CUDA", "HIP", "METAL", "ONEAPI")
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
    p.add_argument("--device", default=CONFIG.get("device", "CPU"), type=str.upper,
                   choices=DEVICES, help="Cycles device: CPU, or GPU where Blender finds one")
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


def select_device(bpy, scene, wanted):
    """Point Cycles at ``wanted`` ('CPU' or 'GPU'); returns (device, back end or None).

    'GPU' takes the first of ``GPU_BACKENDS`` this Blender was built with (setting an
    unknown one raises TypeError, e.g. METAL off macOS) that has a device of its own type,
    and enables those devices only (not the CPU entry Cycles lists beside them). With none,
    Cycles renders on the CPU and the log says why.
    """
    if wanted == "GPU":
        prefs = bpy.context.preferences.addons["cycles"].preferences
        if hasattr(prefs, "refresh_devices"):  # Blender >= 3.0: fills prefs.devices
            prefs.refresh_devices()
        else:
            prefs.get_devices()
        for backend in GPU_BACKENDS:
            try:
                prefs.compute_device_type = backend
            except TypeError:
                continue
            listed = list(prefs.get_devices_for_type(backend))
            gpus = [d for d in listed if d.type == backend]
            if gpus:
                for d in listed:
                    d.use = d.type == backend
                scene.cycles.device = "GPU"
                log("device GPU:", backend, "|", ", ".join(d.name for d in gpus))
                return "GPU", backend
        prefs.compute_device_type = "NONE"
        log("device GPU requested, but Blender found no GPU for Cycles (tried %s): rendering on "
            "the CPU" % ", ".join(GPU_BACKENDS))
    scene.cycles.device = "CPU"
    return "CPU", None


def setup_render(bpy, scene, args):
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
        select_device(bpy, scene, args.device)
        scene.cycles.samples = args.samples
        scene.cycles.use_denoising = not args.no_denoise
    elif engine.startswith("BLENDER_EEVEE"):
        scene.eevee.taa_render_samples = args.samples
    return engine


def main(argv=None):
    if CONFIG is None:
        sys.exit("this is the template of jaxsph's Blender scripts; write a script to run with "
                 "jaxsph.viz.blender.blender_script or `jaxsph blender-script`")
    import bpy

    args = parse_args(script_argv(sys.argv if argv is None else argv))
    started = time.time()
    log("Blender", bpy.app.version_string, "|", len(args.indices), "of", len(CONFIG["frames"]),
        "frames (%s)" % CONFIG["kind"], "->", args.render_dir)
    scene = reset_scene(bpy)
    engine = setup_render(bpy, scene, args)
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
