"""Bad inputs as typed in Python and on the command line: each test types what the user
typed (the Python call as the issue writes it, or ``jaxsph run …`` in a scratch folder) and
expects a one-line message that names the bad value and what to do."""
from __future__ import annotations

import warnings

import jax
import numpy as np
import pytest

import jaxsph
from jaxsph.cli import main
from jaxsph.scenes import scenefile
from jaxsph.scenes.geometry import fluid_block, tank_walls
from test_scenefile import box_mesh


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a run that got through would write runs/ here


def one_line(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    assert "Traceback" not in text, text
    assert len(lines) == 1, f"not one line:\n{text}"
    return lines[0]


def run_cli(capsys, *argv) -> tuple[int, str]:
    rc = main(list(argv))
    return rc, capsys.readouterr().err


class Built(Exception):
    """Raised instead of building a scene: the CLI got past loading and checking it."""


def stop_at_build(monkeypatch):
    def build(self, force=False):
        raise Built(self)

    monkeypatch.setattr(scenefile.Scene, "build", build)


# --------------------------------------------------------------------------- overrides
def test_unknown_override_names_the_key_its_close_matches_and_the_allowed_keys():
    scene = scenefile.load_scene("dambreak")
    with pytest.raises(KeyError) as info:
        scene.with_overrides({"column_width": 1})
    assert isinstance(info.value, ValueError)  # the CLI prints it as one line
    message = one_line(str(info.value))
    assert message.startswith("column_width"), message  # no KeyError quotes around it
    assert "'width'" in message and "[column] width" in message, message
    assert "allowed" in message and "tank_length" in message, message
    # a key no builder takes at all: still named, no bare KeyError
    with pytest.raises(ValueError, match=r"^viscositty.*did you mean 'viscosity'"):
        scene.with_overrides({"viscositty": 1e-3})


# --------------------------------------------------------------------------- W1
def test_make_case_refuses_coincident_fluid_particles():
    F = fluid_block([0, 0], [0.5, 0.5], 0.1)
    cfg = jaxsph.Config(dim=2, dx=0.1, dt=1e-3, neighbour_backend="kdtree")
    params = jaxsph.Params.create(2, stiffness=1e4)
    with pytest.raises(ValueError) as info:
        jaxsph.make_case(np.r_[F, F[:3]], tank_walls([0, 0], [1, 1], 0.1), cfg, params,
                         tank_lower=[0, 0], tank_upper=[1, 1], v_ref=1.0)
    message = one_line(str(info.value))
    n = len(F)
    assert "3 pairs of fluid particles coincide" in message, message
    assert f"#0 and #{n}" in message and f"#2 and #{n + 2}" in message, message
    assert "remove_overlap" in message and "np.unique" in message, message
    # near-coincident (round-off of a computed copy) counts too; a jittered lattice does not
    near = np.r_[F, F[:1] + 1e-12]
    with pytest.raises(ValueError, match="1 pair of fluid particles coincide"):
        jaxsph.make_case(near, tank_walls([0, 0], [1, 1], 0.1), cfg, params,
                         tank_lower=[0, 0], tank_upper=[1, 1], v_ref=1.0)
    rng = np.random.default_rng(0)
    inner = fluid_block([0.2, 0.2], [0.7, 0.7], 0.1)
    ok = inner + rng.uniform(-0.03, 0.03, inner.shape)  # a jittered lattice: distinct
    case = jaxsph.make_case(ok, tank_walls([0, 0], [1, 1], 0.1), cfg, params,
                            tank_lower=[0, 0], tank_upper=[1, 1], v_ref=1.0)
    assert case.n_fluid == len(inner)


# --------------------------------------------------------------------------- M5
@pytest.mark.parametrize("argv, named", [
    (["--rest-density", "1e38"], "rest_density=1e+38"),
    (["--stiffness", "1e39"], "stiffness=1e+39"),
])
def test_values_beyond_float32_are_named_with_the_range(capsys, argv, named):
    """The CLI's default float is float32 (the tests run with x64 on: switch it off)."""
    with warnings.catch_warnings(record=True) as caught, jax.enable_x64(False):
        warnings.simplefilter("always")
        rc, err = run_cli(capsys, "run", "dambreak", *argv)
    message = one_line(err)
    assert rc == 2, message
    assert named in message and "float32" in message and "3.4e+38" in message, message
    assert "float64" in message, message
    assert "stiffness=inf" not in message and "must be > 0" not in message, message
    leaked = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not leaked, [str(w.message) for w in leaked]


def test_a_derived_stiffness_that_overflows_names_its_inputs():
    """A dt so small that the stiffness matched to it overflows float32: named by dt."""
    with jax.enable_x64(False):
        with pytest.raises(ValueError) as info:
            jaxsph.dambreak(dx=0.2, dt=1e-21, check_dt=False)
    message = one_line(str(info.value))
    assert "dt=1e-21" in message and "float32" in message, message
    assert not message.startswith("stiffness="), message


# --------------------------------------------------------------------------- M7
def test_wheel_design_negative_paddle_length_is_not_advised_back():
    case = jaxsph.waterwheel(dx=0.1)
    with pytest.raises(ValueError) as info:
        jaxsph.wheel_design(case, paddle_length=-0.3)
    message = one_line(str(info.value))
    assert "paddle_length=-0.3" in message and "positive" in message, message
    assert "near -0.3" not in message, message
    assert "[0.2, 0.6] m" in message, message


# --------------------------------------------------------------------------- M9
def test_scene_file_with_a_byte_order_mark_loads(tmp_path, capsys, monkeypatch):
    text = "[scene]\nbuilder = \"dambreak\"\ndx = 0.2\n[output]\nt_end = 0.01\n"
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf" + text.encode())
    scene = scenefile.load_scene("bom.toml")
    assert scene.values["dx"] == 0.2 and scene.estimate()["n_fluid"] > 0
    stop_at_build(monkeypatch)
    with pytest.raises(Built):
        main(["run", "bom.toml", "--no-plot", "--quiet"])
    capsys.readouterr()
    # a UTF-16 file (Windows editors) is read too; bytes that are not text are named
    (tmp_path / "u16.toml").write_bytes(text.encode("utf-16"))
    assert scenefile.load_scene("u16.toml").values["dx"] == 0.2
    (tmp_path / "latin.toml").write_bytes(text.encode() + b"# caf\xe9\n")
    rc, err = run_cli(capsys, "run", "latin.toml")
    message = one_line(err)
    assert rc == 2 and "latin.toml" in message and "UTF-8" in message, message


# --------------------------------------------------------------------------- M11
def test_taylor_green_seed_is_named():
    with pytest.raises(ValueError) as info:
        jaxsph.taylor_green(dx=0.1, seed='a')
    message = one_line(str(info.value))
    assert message.startswith("seed='a'") and "whole number" in message, message
    with pytest.raises(ValueError, match="seed=-1 must be a whole number >= 0"):
        jaxsph.taylor_green(dx=0.1, seed=-1)


# --------------------------------------------------------------------------- M12
def test_key_above_the_first_table_says_so_and_names_its_table(tmp_path, capsys):
    box_mesh(tmp_path / "wheel.stl", [1.5, 0.6, 0.0], [0.4, 0.3, 0.4])
    (tmp_path / "s.toml").write_text('mesh = "wheel.stl"\n[scene]\nbuilder = "custom"\n'
                                     "dx = 0.1\n[tank]\nlength = 2.0\nheight = 1.5\n"
                                     "[[fluid]]\nlower = [0.0, 0.0]\nupper = [0.5, 1.0]\n")
    rc, err = run_cli(capsys, "run", "s.toml")
    message = one_line(err)
    assert rc == 2, message
    assert "unknown table" not in message, message
    assert "mesh" in message and "outside any table" in message, message
    assert "[wheel]" in message, message
    # a schema name above the tables (dx, tank_length) is pointed to its table and key
    (tmp_path / "t.toml").write_text('tank_length = 2.0\n[scene]\nbuilder = "dambreak"\n')
    rc, err = run_cli(capsys, "run", "t.toml")
    message = one_line(err)
    assert rc == 2 and "tank_length" in message and "length = … in [tank]" in message, message


# --------------------------------------------------------------------------- M14
def test_mesh_wheel_outside_the_tank_names_the_mesh(tmp_path, capsys):
    box_mesh(tmp_path / "wheel.stl", [0.0, 0.0, 0.0], [0.4, 0.4, 0.4])
    kwargs = dict(dx=0.1, tank_length=2.0, tank_height=1.5,
                  fluid=[{"lower": [0.0, 0.0], "upper": [0.5, 1.0]}])
    with pytest.raises(ValueError) as info:
        jaxsph.custom(**kwargs, wheel_mesh=str(tmp_path / "wheel.stl"),
                      wheel_mesh_translate=[20.0, 1.0, 0.0])
    message = one_line(str(info.value))
    assert "wheel mesh" in message and "wheel.stl" in message, message
    assert "lies outside the tank" in message and "axle [20.0, 1.0]" in message, message
    assert "wheel_mesh_translate" in message, message
    # the same from a scene file on the command line
    (tmp_path / "m.toml").write_text(
        '[scene]\nbuilder = "custom"\ndx = 0.1\n[tank]\nlength = 2.0\nheight = 1.5\n'
        "[[fluid]]\nlower = [0.0, 0.0]\nupper = [0.5, 1.0]\n"
        '[wheel]\nmesh = "wheel.stl"\nmesh_translate = [20.0, 1.0, 0.0]\n')
    rc, err = run_cli(capsys, "run", "m.toml")
    message = one_line(err)
    assert rc == 2 and "wheel mesh" in message and "outside the tank" in message, message
