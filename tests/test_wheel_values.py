"""Wheels as values (``PaddleWheel``, ``MeshWheel``) and the builders' plan/build split:
the value and the flat keywords build the same case bit for bit, bad values are named,
and a plan (``registry.estimate``, ``builder.plan``) counts without sampling."""
import inspect

import jax
import numpy as np
import pytest

import jaxsph
from jaxsph import MeshWheel, PaddleWheel
from jaxsph.io.h5md import params_to_dict
from jaxsph.scenes import builders, registry
from jaxsph.scenes.plan import Plan
from jaxsph.scenes.wheels import WHEEL_KEYWORDS, wheel_from_keywords

FLUID = [{"lower": [0.0, 0.0], "upper": [0.5, 1.0]}]
TANK = dict(dx=0.1, tank_length=2.0, tank_height=1.5, fluid=FLUID)


def box_mesh(path, centre, extents):
    trimesh = pytest.importorskip("trimesh")
    pytest.importorskip("rtree")
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(centre)
    mesh.export(path)
    return str(path)


def assert_same_case(a, b):
    """Two cases alike bit for bit: state, params, config, scenario and geometry."""
    leaves_a, tree_a = jax.tree_util.tree_flatten((a.state, a.params))
    leaves_b, tree_b = jax.tree_util.tree_flatten((b.state, b.params))
    assert tree_a == tree_b
    for x, y in zip(leaves_a, leaves_b):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert a.config.to_dict() == b.config.to_dict()
    assert a.scenario == b.scenario
    assert a.geometry.keys() == b.geometry.keys()


# --------------------------------------------------------------------------- values
def test_paddle_wheel_value_equals_the_flat_keywords():
    flat = jaxsph.waterwheel(dim=2, dx=0.05, paddles=8, wheel_friction=0.5,
                             wheel_motion="prescribed", wheel_omega=1.5)
    value = jaxsph.waterwheel(dim=2, dx=0.05, wheel=PaddleWheel(paddles=8, friction=0.5,
                                                                motion="prescribed", omega=1.5))
    assert_same_case(flat, value)
    assert value.scenario["paddles"] == 8 and value.scenario["wheel_omega"] == 1.5
    # the default wheel is PaddleWheel()
    assert_same_case(jaxsph.waterwheel(dim=2, dx=0.1),
                     jaxsph.waterwheel(dim=2, dx=0.1, wheel=PaddleWheel()))


def test_custom_wheels_equal_the_flat_keywords(tmp_path):
    paddle = jaxsph.custom(**TANK, wheel=PaddleWheel(axle=[1.3, 0.7], inertia=2.0))
    assert_same_case(paddle, jaxsph.custom(**TANK, axle=[1.3, 0.7], wheel_inertia=2.0))
    mesh = box_mesh(tmp_path / "wheel.stl", [1.3, 0.7, 0.0], [0.4, 0.3, 0.4])
    by_value = jaxsph.custom(**TANK, wheel=MeshWheel(mesh, scale=1.0, load=0.25))
    assert_same_case(by_value, jaxsph.custom(**TANK, wheel_mesh=mesh, wheel_mesh_scale=1.0,
                                             wheel_load=0.25))
    assert by_value.scenario["wheel_mesh"] == mesh
    np.testing.assert_allclose(by_value.scenario["axle"], [1.3, 0.7], rtol=1e-6)
    # a stored run's scenario and params rebuild it (the flat keys, as trajectories hold them)
    again = jaxsph.rebuild_case(by_value.scenario, by_value.config.to_dict(),
                                params_to_dict(by_value.params))
    assert_same_case(by_value, again)


@pytest.mark.parametrize("wheel, match", [
    (PaddleWheel(paddles=0), "paddles=0"),
    (PaddleWheel(paddles=2.5), "paddles"),
    (PaddleWheel(hub_radius=-1.0), "hub_radius"),
    (PaddleWheel(paddle_length=float("nan")), "paddle_length"),
    (PaddleWheel(paddle_thickness=0.05), "fewer than 2 sample layers"),
    (PaddleWheel(width=0.5), "wheel_width is a 3D setting"),
    (PaddleWheel(density=-5.0), "wheel_density"),
    (PaddleWheel(inertia=1.0, density=500.0), "not both"),
    (PaddleWheel(inertia=0.0), "wheel_inertia"),
    (PaddleWheel(friction=-1.0), "wheel_friction"),
    (PaddleWheel(motion="spinning"), "wheel_motion"),
    (PaddleWheel(omega=float("inf")), "wheel_omega=inf"),
    (PaddleWheel(axle=[7.0, 0.6]), "outside the tank"),
    (PaddleWheel(axle=[1.0]), "axle"),
])
def test_bad_wheel_values_are_named(wheel, match):
    with pytest.raises(ValueError, match=match):
        jaxsph.waterwheel(dim=2, dx=0.05, wheel=wheel)


def test_bad_mesh_wheel_values_are_named(tmp_path):
    mesh = box_mesh(tmp_path / "wheel.stl", [1.3, 0.7, 0.0], [0.4, 0.3, 0.4])
    with pytest.raises(ValueError, match="scale"):
        jaxsph.custom(**TANK, wheel=MeshWheel(mesh, scale=-1.0))
    with pytest.raises(ValueError, match="translate"):
        jaxsph.custom(**TANK, wheel=MeshWheel(mesh, translate=[1.0, 2.0]))
    with pytest.raises(ValueError, match="wheel_mesh_translate"):
        jaxsph.custom(**TANK, wheel=MeshWheel(mesh, translate=[20.0, 1.0, 0.0]))


def test_wheel_arguments_are_one_form_or_the_other():
    with pytest.raises(TypeError, match="PaddleWheel or MeshWheel"):
        jaxsph.waterwheel(dim=2, dx=0.1, wheel={"paddles": 8})
    with pytest.raises(ValueError, match="wheel= and the wheel keyword"):
        jaxsph.waterwheel(dim=2, dx=0.1, wheel=PaddleWheel(), paddles=8)
    with pytest.raises(ValueError, match="wheel_mesh replaces the built-in paddle wheel: "
                                         "leave out paddles"):
        jaxsph.waterwheel(dim=2, dx=0.1, wheel_mesh="w.stl", paddles=8)
    with pytest.raises(ValueError, match="wheel_mesh_scale go with wheel_mesh"):
        jaxsph.waterwheel(dim=2, dx=0.1, wheel_mesh_scale=2.0)
    # the mapping itself: flat keyword → field, kinds by wheel_mesh
    assert wheel_from_keywords({"paddles": 8, "wheel_friction": 0.5}) == PaddleWheel(
        paddles=8, friction=0.5)
    assert wheel_from_keywords({"wheel_mesh": "w.stl", "axle": [1, 2]}) == MeshWheel(
        "w.stl", axle=[1, 2])
    assert set(WHEEL_KEYWORDS) <= set(registry.builder_arguments("waterwheel"))
    assert "wheel" not in registry.builder_arguments("custom")


def test_custom_without_a_wheel_rejects_wheel_settings():
    for stray in (dict(paddles=6), dict(wheel_omega=1.0), dict(wheel_mesh_scale=2.0)):
        with pytest.raises(ValueError, match="describe a wheel, but the scene has none"):
            jaxsph.custom(**TANK, **stray)
    with pytest.raises(ValueError, match="needs its axle"):
        jaxsph.custom(**TANK, wheel=PaddleWheel(paddles=4))
    # a stored wheel-less run's physics (its params) are harmless
    bare = jaxsph.custom(**TANK, wheel_inertia=1.0, wheel_friction=0.0, wheel_motion="free")
    assert bare.state.wheel_body.samples.shape[0] == 0
    assert "wheel_omega" not in bare.scenario


def test_old_builder_arguments_are_listed_in_their_order():
    """Scene files, the CLI and rebuild_case see the flat keywords where they were."""
    names = list(registry.builder_arguments("waterwheel"))
    start = names.index("obstacles") + 1
    assert names[start:start + len(WHEEL_KEYWORDS)] == list(WHEEL_KEYWORDS)
    # then the free bodies (issue 26), then the physics as before
    assert names[start + len(WHEEL_KEYWORDS):start + len(WHEEL_KEYWORDS) + 2] == [
        "bodies", "viscosity"]


# --------------------------------------------------------------------------- plans
@pytest.mark.parametrize("name, kwargs", [
    ("dambreak", dict(dim=2, dx=0.1)),
    ("dambreak", dict(dim=3, dx=0.25, obstacles=[{"lower": [2.0, 0.0, 0.0],
                                                   "upper": [2.5, 0.5, 0.5]}])),
    ("waterwheel", dict(dim=2, dx=0.05, wheel=PaddleWheel(paddles=8))),
    ("waterwheel", dict(dim=2, dx=0.1, paddles=4)),
    ("hydrostatic_tank", dict(dim=2, dx=0.1)),
    ("custom", dict(TANK, wheel=PaddleWheel(axle=[1.3, 0.7]))),
    ("lid_driven_cavity", dict(dx=0.1)),
    ("taylor_green", dict(dx=0.1)),
    ("taylor_green", dict(dx=0.1, lattice="hexagonal")),
    ("poiseuille", dict()),
    ("couette", dict()),
    ("taylor_couette", dict()),
])
def test_plan_counts_every_builder(name, kwargs):
    est = registry.estimate(name, **kwargs)
    plan = registry.BUILDERS[name].plan(**kwargs)
    assert isinstance(plan, Plan) and est.keys() == plan.size.keys()
    assert est["n_total"] == est["n_fluid"] + est["n_boundary"] + est["n_wheel"] > 0
    assert est["bytes"] > 0 and est["available_bytes"] > 0
    if name in ("dambreak", "waterwheel", "hydrostatic_tank", "custom", "taylor_green",
                "lid_driven_cavity"):
        case = registry.BUILDERS[name](**kwargs)
        assert est["n_fluid"] == case.state.fluid.x.shape[0]
        assert est["n_wheel"] == case.state.wheel_body.samples.shape[0]
        if "obstacles" not in kwargs:
            assert est["n_boundary"] == case.state.boundary.x.shape[0]


def test_estimating_samples_nothing(monkeypatch):
    """A plan stops before the fluid, the walls and the case: a 100-million-particle dam
    break is counted, not built."""
    def boom(*args, **kwargs):
        raise AssertionError("a plan sampled or assembled the scene")

    for name in ("fluid_block", "tank_walls", "make_case"):
        monkeypatch.setattr(builders, name, boom)
    est = registry.estimate("dambreak", dim=2, dx=0.0001)
    assert est["n_fluid"] == 10_000 * 20_000
    wheel = registry.estimate("waterwheel", dim=2, dx=0.05, wheel=PaddleWheel(paddles=8))
    assert wheel["n_wheel"] > 0
    with pytest.raises(AssertionError, match="sampled"):
        jaxsph.dambreak(dim=2, dx=0.1)


def test_building_refuses_beyond_memory_unless_forced():
    for name, build in registry.BUILDERS.items():
        assert inspect.signature(build).parameters["force"].default is False, name
        assert inspect.signature(build) == inspect.signature(build.plan).replace(
            return_annotation="Case"), name
    with pytest.raises(ValueError, match="GiB needed"):
        jaxsph.dambreak(dim=2, dx=0.0001)
    plan = jaxsph.dambreak.plan(dim=2, dx=0.0001, force=True)
    assert plan.force and plan.size["n_fluid"] == 10_000 * 20_000  # (built, it would run)
