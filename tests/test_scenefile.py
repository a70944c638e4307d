"""Scene files (TOML) and the command line generated from their schema: the built-in scenes
are the Python builders, a printed scene runs as the built-in one, mesh obstacles keep the
fluid out, a scene-file run can be rebuilt, and bad files get messages naming file and key."""
import dataclasses
import inspect
import re
import subprocess
import sys
import tomllib

import h5py
import numpy as np
import pytest

import jaxsph
from jaxsph.core.config import max_stable_dt, pressure_gain
from jaxsph.cli import main
from jaxsph.scenes import registry, schema, scenefile
from jaxsph.scenes.numerics import Numerics

FAST = ["--dx", "0.1", "--chunk-length", "10", "--t-end", "0.04", "--no-plot", "--quiet"]


def datasets(path) -> dict:
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    return out


def assert_same_datasets(a, b):
    da, db = datasets(a), datasets(b)
    assert sorted(da) == sorted(db)
    for name in da:
        np.testing.assert_array_equal(da[name], db[name], err_msg=name)


def box_mesh(path, centre, extents):
    trimesh = pytest.importorskip("trimesh")
    pytest.importorskip("rtree")
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(centre)
    mesh.export(path)
    return mesh


# --------------------------------------------------------------------------- schema
def test_every_builder_argument_is_a_scene_key_and_a_flag(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    flags = set(re.findall(r"--[a-z][a-z-]*", capsys.readouterr().out))
    for name in registry.BUILDERS:
        for arg in registry.builder_arguments(name):
            assert arg in scenefile.BY_NAME, (name, arg)
            key = scenefile.BY_NAME[arg]
            assert key.kind == "entries" or key.flag in flags, (name, arg)
    for old in ("--dim", "--dx", "--t-end", "--out", "--viscosity", "--stiffness", "--iterations",
                "--tolerance", "--dt", "--solver", "--kernel", "--frame-every", "--width",
                "--height", "--no-plot", "--movie", "--quiet", "--paddles", "--hub-radius",
                "--paddle-length", "--paddle-thickness", "--axle", "--wheel-width",
                "--wheel-density", "--wheel-inertia", "--wheel-friction", "--wheel-load",
                "--fixed-wheel", "--wheel-omega", "--resume", "--frame", "--boundary-pressure",
                "--tank-length", "--tank-height", "--depth", "--probe-pressure",
                "--probe-wall-pressure", "--probe-velocity", "--probe-gauge",
                "--probe-gauge-mode", "--gauge"):  # (--gauge: --probe-gauge's old name)
        assert old in flags, old


PRINTABLE = [*scenefile.BUILTIN, "taylor_green", "poiseuille", "couette"]


@pytest.mark.parametrize("name", PRINTABLE)
def test_printed_scene_lists_every_key_of_its_builder_with_its_default(name):
    """`jaxsph scene NAME` is a complete file, generated: each argument of its builder
    appears in its table, set or commented out with the builder's own default."""
    text = scenefile.scene_text(name)
    tables, shown = {}, {}
    table = None
    for line in text.splitlines():
        m = re.match(r"#?\s*\[\[?(\w+)\]\]?", line)
        if m and m.group(1) in scenefile.TABLES:
            table = m.group(1)
        m = re.match(r"(#?)\s*(\w+)\s*=\s*([^#]*)", line)
        if m and table:
            tables.setdefault(table, set()).add(m.group(2))
            if m.group(1) and m.group(3).strip():
                shown[table, m.group(2)] = tomllib.loads(f"v = {m.group(3)}")["v"]
    scene = scenefile.load_scene(name)
    defaults = {**registry.builder_arguments(scene.builder),
                **{f.name: f.default for f in dataclasses.fields(scenefile.Output)}}
    for arg, default in defaults.items():
        key = scenefile.BY_NAME[arg]
        if key.kind == "entries":
            assert key.table in tables, (name, key.table)
            continue
        assert key.key in tables.get(key.table, ()), (name, f"[{key.table}] {key.key}")
        if arg not in scene.values and default is not None:
            assert shown[key.table, key.key] == default, (name, arg)


@pytest.mark.parametrize("name", PRINTABLE)
def test_printed_scene_is_the_shipped_one(name):
    printed = scenefile.parse_scene(scenefile.scene_text(name), name, base=scenefile.SCENE_DIR)
    shipped = scenefile.load_scene(name)
    assert (printed.builder, printed.values) == (shipped.builder, shipped.values)


@pytest.mark.parametrize("name", scenefile.BUILTIN)
def test_shipped_scene_holds_only_what_differs_from_the_defaults(name):
    scene = scenefile.load_scene(name)
    defaults = {**registry.builder_arguments(scene.builder),
                **{f.name: f.default for f in dataclasses.fields(scenefile.Output)}}
    same = [k for k, v in scene.values.items() if k in defaults and v == defaults[k]]
    assert not same, f"{name}.toml repeats the defaults of {same}"


def test_the_schema_is_made_from_the_builders_arguments(monkeypatch):
    """Each key's table, kind and check are its builders' declaration (``arguments.Arg``),
    its help their help and their defaults, read from the signatures."""
    for name in registry.BUILDERS:
        for arg, (meta, default) in registry.argument_specs(name).items():
            key = scenefile.BY_NAME[arg]
            assert (key.table, key.kind, key.check) == (meta.table, meta.kind, meta.check)
            assert meta.help in key.help, (name, arg)
            assert schema.default_words(meta, default) in key.help, (name, arg, key.help)
            assert set(meta.choices) <= set(key.choices)
    assert "lid_driven_cavity, taylor_green: 0.01" in scenefile.BY_NAME["viscosity"].help

    def bare(dim=2, dx=None, *, size: float = 1.0, numerics=None, force=False, **settings):
        raise AssertionError("not called")

    monkeypatch.setitem(registry.BUILDERS, "bare", bare)
    with pytest.raises(TypeError, match=r"bare\(dim=...\) has no arguments.Arg annotation"):
        registry.argument_specs("bare")


@pytest.mark.parametrize("name", registry.BUILDERS)
def test_each_declared_check_is_the_builders(name):
    """A number the schema declares positive (non-negative) is refused by the builder
    itself at 0 (−1), naming it: Python callers get the check a scene file gets."""
    base = scenefile.load_scene(name).builder_kwargs()
    if name == "custom":  # with a wheel: without one its physics are ignored (stored runs)
        base["axle"] = [2.4, 0.7]
    for arg, (meta, _) in registry.argument_specs(name).items():
        if meta.check not in ("positive", "nonnegative") or meta.kind not in ("int", "float"):
            continue
        bad = 0 if meta.check == "positive" else -1
        with pytest.raises(ValueError, match=arg):
            # the plan checks most; the wheel's physics are checked as the case is made
            registry.BUILDERS[name].plan(**{**base, arg: bad}).build()


def test_a_scene_extends_another(tmp_path):
    (tmp_path / "base.toml").write_text('[scene]\nextends = "buchner_dambreak"\n'
                                        '[column]\nwidth = 1.0\n')
    (tmp_path / "mine.toml").write_text('[scene]\nextends = "base.toml"\n'
                                        '[output]\nt_end = 0.5\n')
    scene = scenefile.load_scene(tmp_path / "mine.toml")
    buchner = scenefile.load_scene("buchner_dambreak")
    assert scene.builder == "dambreak"
    assert scene.values == {**buchner.values, "width": 1.0, "t_end": 0.5}
    (tmp_path / "loop.toml").write_text('[scene]\nextends = "loop.toml"\n')
    with pytest.raises(ValueError, match="makes a cycle"):
        scenefile.load_scene(tmp_path / "loop.toml")
    (tmp_path / "other.toml").write_text('[scene]\nextends = "waterwheel"\n'
                                         'builder = "lid_driven_cavity"\n')
    other = scenefile.load_scene(tmp_path / "other.toml")  # run keys go with any builder
    assert (other.builder, other.values) == ("lid_driven_cavity", {"t_end": 1.5})
    (tmp_path / "bad.toml").write_text('[scene]\nextends = "buchner_dambreak"\n'
                                       'builder = "lid_driven_cavity"\n')
    with pytest.raises(ValueError, match="a dambreak scene, whose width, height, tank_length, "
                                         "tank_height do not apply to builder "
                                         "'lid_driven_cavity'"):
        scenefile.load_scene(tmp_path / "bad.toml")
    with pytest.raises(ValueError, match="extends='nowhere' is no built-in scene"):
        scenefile.parse_scene('[scene]\nextends = "nowhere"\n', "x.toml", base=tmp_path)


@pytest.mark.parametrize("name", ["dambreak", "waterwheel", "hydrostatic_tank"])
def test_built_in_scene_is_the_python_builder(name):
    scene = scenefile.load_scene(name).with_overrides({"dx": 0.1})
    got = scene.build()
    want = getattr(jaxsph, name)(dim=2, dx=0.1)
    assert got.config == want.config and got.scenario == want.scenario
    np.testing.assert_array_equal(got.state.fluid.x, want.state.fluid.x)
    np.testing.assert_array_equal(got.state.boundary.volume, want.state.boundary.volume)
    for field in ("stiffness", "viscosity", "wheel_inertia", "gravity"):
        np.testing.assert_array_equal(getattr(got.params, field), getattr(want.params, field))


def test_numerics_as_object_or_keywords():
    a = jaxsph.dambreak(dim=2, dx=0.1, solver="basic", chunk_length=10, boundary_pressure="mirror")
    b = jaxsph.dambreak(dim=2, dx=0.1, numerics=Numerics(solver="basic", chunk_length=10,
                                                         boundary_pressure="mirror"))
    assert a.config == b.config and float(a.params.stiffness) == float(b.params.stiffness)
    with pytest.raises(TypeError, match="unexpected keyword argument.*'dtt'.*dt, solver.*stiffness"):
        jaxsph.dambreak(dim=2, dx=0.1, dtt=1e-3)
    # resolve() is the builders' defaults logic: dt and stiffness consistent with the limits
    config, k = Numerics().resolve(2, 0.1, 6.0, rest_density=1000.0)
    assert config.dt == pytest.approx(max_stable_dt(config, k, 1000.0, 6.0))
    assert pressure_gain(config, k, 1000.0) <= 1.0


# --------------------------------------------------------------------------- command line
def test_printed_scene_runs_as_the_built_in_one(tmp_path, capsys):
    assert main(["scene", "dambreak"]) == 0
    text = capsys.readouterr().out
    assert text == scenefile.scene_text("dambreak")
    (tmp_path / "s.toml").write_text(text)
    flags = FAST + ["--iterations", "4"]
    assert main(["run", "dambreak", "--out", str(tmp_path / "a.h5"), *flags]) == 0
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "b.h5"), *flags]) == 0
    assert_same_datasets(tmp_path / "a.h5", tmp_path / "b.h5")
    traj = jaxsph.read_trajectory(tmp_path / "b.h5")
    assert traj.config["solver"]["iterations"] == 4 and traj.config["chunk_length"] == 10
    assert traj.extra["scene_file"] == str((tmp_path / "s.toml").resolve())


def test_hydrostatic_tank_and_flag_overrides_reach_the_run(tmp_path):
    out = tmp_path / "h.h5"
    assert main(["run", "hydrostatic_tank", "--out", str(out), *FAST, "--viscosity", "1e-3",
                 "--boundary-pressure", "mirror", "--fill", "0.5", "--gravity", "5.0"]) == 0
    traj = jaxsph.read_trajectory(out)
    assert traj.scenario["name"] == "hydrostatic_tank" and traj.scenario["fill"] == 0.5
    assert traj.params["viscosity"] == 1e-3 and traj.config["boundary_pressure"] == "mirror"
    np.testing.assert_allclose(traj.params["gravity"], [0.0, -5.0])
    default = jaxsph.hydrostatic_tank(dim=2, dx=0.1)
    assert traj.params["viscosity"] != float(default.params.viscosity)
    assert traj.n_fluid == default.n_fluid // 2


def test_tank_size_and_depth_flags():
    scene = scenefile.load_scene("dambreak").with_overrides(
        {"dim": 3, "dx": 0.125, "depth": 0.5, "tank_length": 3.0, "tank_height": 2.5})
    case = scene.build()
    assert case.geometry["tank_upper"] == [3.0, 2.5, 0.5]


def test_mesh_obstacle_keeps_the_fluid_out_and_the_run_rebuilds(tmp_path, monkeypatch):
    trimesh = pytest.importorskip("trimesh")
    folder = tmp_path / "scene"
    folder.mkdir()
    # A block in the lower right corner of the column: the water there is removed, the rest
    # collapses against and around it. 2D uses the mesh's section z = 0.
    box_mesh(folder / "rock.stl", [0.85, 0.35, 0.0], [0.5, 0.5, 0.4])
    text = re.sub(r"(?m)^# out =.*$", 'out = "run.h5"', scenefile.scene_text("dambreak"))
    (folder / "s.toml").write_text(
        text + '\n[[obstacle]]\nmesh = "rock.stl"\n'
               '\n[[obstacle]]\nlower = [2.0, 0.0]\nupper = [2.3, 0.3]\n')
    monkeypatch.chdir(tmp_path)  # paths in the scene are relative to the scene, not here
    assert main(["run", "scene/s.toml", *FAST, "--t-end", "0.2"]) == 0
    traj = jaxsph.read_trajectory(folder / "run.h5")
    plain = jaxsph.dambreak(dim=2, dx=0.1)
    assert traj.n_fluid < plain.n_fluid
    assert len(traj.boundary_position) > plain.n_boundary
    mesh = trimesh.load(folder / "rock.stl")
    for i in range(traj.n_frames):
        x = traj.frame(i)["position"]
        inside = mesh.contains(np.column_stack([x, np.zeros(len(x))]))
        in_box = np.all((x > [2.0, 0.0]) & (x < [2.3, 0.3]), axis=1)
        assert not inside.any() and not in_box.any(), i
    assert traj.scenario["obstacles"][0]["mesh"] == str((folder / "rock.stl").resolve())
    # rebuild_case (no builder special case) repeats the scene-file run bit for bit
    again = jaxsph.rebuild_case(traj.scenario, traj.config, traj.params)
    assert again.config == jaxsph.Config.from_dict(traj.config)
    res = jaxsph.simulate(again, t_end=traj.extra["t_end"], progress=False)
    np.testing.assert_array_equal(np.asarray(res.state.fluid.x), traj.frame(-1)["position"])


def test_custom_scene_with_a_mesh_wheel(tmp_path):
    """A custom scene: fluid box, a mesh wheel (a 0.4 × 0.2 m bar) about its centre; the
    inertia from its density is ρ_w·a·b(a² + b²)/12 per unit depth; rebuild repeats it."""
    box_mesh(tmp_path / "bar.obj", [1.5, 0.5, 0.0], [0.4, 0.2, 0.4])
    (tmp_path / "c.toml").write_text("""
[scene]
builder = "custom"
dx = 0.05
[tank]
length = 2.0
height = 1.2
[[fluid]]
lower = [0.0, 0.0]
upper = [0.5, 0.8]
[wheel]
mesh = "bar.obj"
density = 500.0
""")
    scene = scenefile.load_scene(tmp_path / "c.toml")
    case = scene.build()
    assert case.geometry["wheel"]["axle"] == pytest.approx([1.5, 0.5])
    assert float(case.params.wheel_inertia) == pytest.approx(500 * 0.08 * (0.16 + 0.04) / 12,
                                                           rel=1e-6)
    from jaxsph.io.h5md import params_to_dict

    again = jaxsph.rebuild_case(case.scenario, case.config.to_dict(), params_to_dict(case.params))
    np.testing.assert_array_equal(again.state.wheel_body.samples, case.state.wheel_body.samples)
    np.testing.assert_array_equal(again.state.fluid.x, case.state.fluid.x)


BAD = [
    ("[scene]\nbuilder = 'dambreak'\ndxx = 0.1\n", ["[scene]", "dxx", "allowed keys", "dx"]),
    ("[scene]\nbuilder = 'dambreak'\ndx = '0.1'\n", ["[scene]", "dx='0.1'", "must be a number"]),
    ("[scene]\nbuilder = 'dambreak'\ndx = -1\n", ["[scene]", "dx=-1", "positive"]),
    ("[scene]\nbuilder = 'dambreak'\n[numerics]\nsolver = 'pcisph'\n",
     ["[numerics]", "solver='pcisph'", "sesph, iisph, basic"]),
    ("[scene]\nbuilder = 'dambreak'\n[[obstacle]]\nmesh = 'nope.stl'\n",
     ["[[obstacle]] #1", "mesh", "nope.stl does not exist"]),
    ("[scene]\nbuilder = 'dambreak'\n[wheel]\npaddles = 4\n",
     ["[wheel]", "paddles", "builder 'dambreak'", "waterwheel"]),
    ("[scene]\nbuilder = 'dambreak'\n[tank]\nfriction = 1.0\n",
     ["[tank]", "friction", "belongs in [wheel]"]),
    ("[scene]\nbuilder = 'dambreak'\n[physics]\nviscosity = 1.0\n",
     ["unknown table [physics]", "[params]"]),
    ("[scene]\nbuilder = 'dam'\n", ["[scene]", "builder='dam'", "dambreak, hydrostatic_tank"]),
    ("[scene]\ndim = 2\n", ["[scene] needs builder"]),
    ("[scene]\nbuilder = 'dambreak'\n[column]\nwidth = 1.0\nwidth = 2.0\n", ["not valid TOML"]),
    ("[scene]\nbuilder = 'dambreak'\n[[obstacle]]\nlower = [0.5, 0.5]\n",
     ["obstacle #1", "lower and upper"]),
    ("[scene]\nbuilder = 'waterwheel'\ndx = 0.1\n[wheel]\naxle = [7.0, 0.6]\n",
     ["axle", "outside the tank"]),
]


@pytest.mark.parametrize("text, words", BAD)
def test_bad_scene_files_name_file_and_key(tmp_path, capsys, text, words):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["run", str(path), "--no-plot", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err, err
    for w in words:
        assert w in err, (w, err)


def test_bad_flags_and_scenes_from_the_command_line(tmp_path, capsys):
    assert main(["run", "dambreak", "--fill", "0.5"]) == 2
    assert "--fill applies to the hydrostatic_tank scenario only" in capsys.readouterr().err
    assert main(["run", "nope"]) == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err
    assert main(["run", "dambreak", "--kernel", "gauss"]) == 2
    assert "--kernel: kernel='gauss' is not allowed: choose one of cubic, wendland" in \
        capsys.readouterr().err
    assert main(["run", "waterwheel", "--wheel-mesh", str(tmp_path / "w.stl")]) == 2
    assert "w.stl does not exist" in capsys.readouterr().err
    # a scene file's error is a message, not a traceback
    (tmp_path / "bad.toml").write_text("[scene]\nbuilder = 'custom'\n[tank]\nlength = 'x'\n")
    proc = subprocess.run([sys.executable, "-m", "jaxsph.cli", "run", str(tmp_path / "bad.toml")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "bad.toml [tank]: length='x' must be a number" in proc.stderr


def test_builder_signatures_have_no_hand_written_numerics():
    """The numerics arguments are collected once (Numerics), not repeated per builder."""
    for builder in registry.BUILDERS.values():
        params = inspect.signature(builder).parameters
        assert not set(params) & set(Numerics.names()), builder.__name__


def test_each_setting_is_declared_once():
    """Config and Numerics share their settings through ``SchemeSettings`` (one field, one
    ``validate``, one help text each): apart from those, no name is a field of both, and
    each shared field carries its check and help."""
    from jaxsph.core.settings import SchemeSettings

    def own(cls):
        return {f.name for f in dataclasses.fields(cls)} - set(SchemeSettings.shared_names())

    assert not own(jaxsph.Config) & own(Numerics)
    assert issubclass(jaxsph.Config, SchemeSettings) and issubclass(Numerics, SchemeSettings)
    for f in dataclasses.fields(SchemeSettings):
        assert f.metadata["help"] and callable(f.metadata["validate"]), f.name
    # the same rule on both sides: a Numerics refuses what a Config refuses
    for bad in ({"kernel": "gaussian"}, {"time_step": "sometimes"}, {"skin": -1.0},
                {"boundary_pressure": "sticky"}, {"adjoint": "fast"}, {"chunk_length": 0}):
        with pytest.raises(ValueError) as from_config:
            jaxsph.Config(dim=2, dx=0.1, dt=1e-3, **bad)
        with pytest.raises(ValueError) as from_numerics:
            Numerics(**bad)
        head = " ".join(str(from_config.value).split()[:2])  # e.g. "skin=-1.0 must"
        assert str(from_numerics.value).startswith(head), (head, str(from_numerics.value))
