"""Every bad input to the library — Config, Params, the builders,
make_case, rollout/sweep/ensemble/fit — fails early with a one-line ValueError naming the
value; the size guard refuses cases beyond the machine's memory before building them."""
import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph import cli
from jaxsph.core.config import check_time_step, floor_digits, max_stable_dt
from jaxsph.scenes import registry, sizing
from jaxsph.scenes.geometry import fluid_block, tank_walls
from jaxsph.scenes.scenefile import load_scene

NAN, INF = float("nan"), float("inf")


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a run that got through would write runs/ here


def _cli_error(capsys, *argv):
    """Run ``jaxsph run ...``; it must refuse (exit 2) with a one-line message."""
    rc = cli.main(["run", *argv, "--no-plot", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


# --------------------------------------------------------------------------- D8 size guard
def test_estimate_counts_particles_without_building():
    est = load_scene("dambreak").with_overrides({"dx": 0.0005}).estimate()
    assert est["n_fluid"] == 2000 * 4000 and est["n_wheel"] == 0
    assert est["n_boundary"] > 0 and est["bytes"] > 40 * 2**30
    small = registry.estimate("waterwheel", dim=2, dx=0.1)
    case = jaxsph.waterwheel(dim=2, dx=0.1)
    assert (small["n_fluid"], small["n_boundary"]) == (case.n_fluid, case.n_boundary)
    assert small["n_wheel"] >= case.state.wheel_body.samples.shape[0] > 0


def test_dx_0_0005_is_refused_before_building(capsys, monkeypatch):
    monkeypatch.setattr(sizing, "available_memory", lambda: 8 * 2**30)
    err = _cli_error(capsys, "dambreak", "--dx", "0.0005", "--t-end", "0.02")
    assert "8,000,000 fluid" in err and "GiB needed, 8.0 GiB available" in err
    assert "raise --dx or pass --force" in err
    with pytest.raises(ValueError, match="GiB needed"):
        load_scene("dambreak").with_overrides({"dx": 0.0005}).build()


def test_force_builds_past_the_guard(monkeypatch):
    monkeypatch.setattr(sizing, "available_memory", lambda: 2**20)
    with pytest.raises(ValueError, match="available on this machine"):
        jaxsph.dambreak(dim=2, dx=0.1)
    assert jaxsph.dambreak(dim=2, dx=0.1, force=True).n_fluid == 200
    assert load_scene("dambreak").with_overrides({"dx": 0.1}).build(force=True).n_fluid == 200


# --------------------------------------------------------------------------- D9 representable, k > 0
def test_rest_density_1e20_is_not_representable_in_float32(capsys):
    # the command line's default dtype is float32 (the tests run with x64 enabled)
    err = _cli_error(capsys, "dambreak", "--dx", "0.1", "--t-end", "0.02", "--rest-density", "1e20",
                     "--dtype", "float32")
    assert "rest_density=1e+20" in err and "float32" in err
    with pytest.raises(ValueError, match="rest_density=1e\\+200 is not representable in float64"):
        jaxsph.Params.create(2, rest_density=1e200, dtype=jnp.float64)


def test_stiffness_zero_is_refused(capsys):
    err = _cli_error(capsys, "dambreak", "--dx", "0.1", "--t-end", "0.02", "--stiffness", "0")
    assert "stiffness=0" in err
    with pytest.raises(ValueError, match="stiffness=0"):
        jaxsph.dambreak(dim=2, dx=0.1, stiffness=0.0)
    with pytest.raises(ValueError, match="stiffness=0.0"):
        jaxsph.Params.create(2, stiffness=0.0)


# --------------------------------------------------------------------------- D13 rollout/sweep/ensemble
@pytest.fixture(scope="module")
def small():
    return jaxsph.dambreak(dim=2, dx=0.1)


@pytest.mark.parametrize("field, value", [("viscosity", NAN), ("viscosity", -1e-3),
                                          ("stiffness", -1.0), ("rest_density", 0.0)])
def test_rollout_validates_params(small, field, value):
    bad = dataclasses.replace(small.params, **{field: jnp.asarray(value, small.params.stiffness.dtype)})
    with pytest.raises(ValueError, match=field):
        jaxsph.rollout(small, bad, 5)


def test_sweep_and_ensemble_name_the_bad_member(small):
    with pytest.raises(ValueError, match="ensemble member 1: viscosity=nan"):
        jaxsph.sweep(small.params, viscosity=[1e-3, NAN])
    with pytest.raises(ValueError, match="ensemble member 2: rest_density=0.0"):
        jaxsph.sweep(small.params, rest_density=[1000.0, 900.0, 0.0])
    good = jaxsph.sweep(small.params, viscosity=[1e-3, 1e-2])
    bad = dataclasses.replace(good, stiffness=good.stiffness.at[1].set(-1.0))
    with pytest.raises(ValueError, match="ensemble member 1: stiffness=-1.0"):
        jaxsph.ensemble(small, bad, 5)


# --------------------------------------------------------------------------- D14 builders
@pytest.mark.parametrize("builder, kwargs, match", [
    ("dambreak", dict(gravity=0.0), "gravity=0.0 .*give v_ref"),
    ("dambreak", dict(support_radius=0.05), "support_radius=0.05"),
    ("dambreak", dict(support_radius=0.1), "support_radius=0.1"),
    ("hydrostatic_tank", dict(fill=0), "fill=0"),
    ("hydrostatic_tank", dict(fill=-1), "fill=-1"),
    ("dambreak", dict(width=NAN), "width=nan"),
    ("dambreak", dict(tank_length=NAN), "tank_length=nan"),
    ("dambreak", dict(v_ref=NAN), "v_ref=nan"),
    ("dambreak", dict(gravity=NAN), "gravity=nan"),
    ("dambreak", dict(gravity=[0.0, NAN]), r"gravity=\[0.0, nan\]"),
    ("dambreak", dict(layers=INF), "layers=inf"),
    ("dambreak", dict(dim=2.0), "dim=2.0"),
    ("dambreak", dict(skin=1e9), "skin=1000000000"),
    ("dambreak", dict(capacity_multiplier=NAN), "capacity_multiplier=nan"),
    ("dambreak", dict(dtype="int32"), "dtype='int32'"),
])
def test_builder_arguments_are_named(builder, kwargs, match):
    args = {"dim": 2, "dx": 0.1, **kwargs}
    with pytest.raises(ValueError, match=match):
        getattr(jaxsph, builder)(**args)


def test_gravity_zero_builds_with_an_explicit_v_ref():
    case = jaxsph.dambreak(dim=2, dx=0.1, gravity=0.0, v_ref=5.0)
    assert case.config.dt == pytest.approx(0.4 * 0.1 / 5.0)


def _make(fluid, **kw):
    cfg = jaxsph.Config(dim=2, dx=0.1, dt=1e-3)
    params = jaxsph.Params.create(2, stiffness=1e4)
    args = dict(tank_lower=[0, 0], tank_upper=[1, 1], v_ref=1.0) | kw
    return jaxsph.make_case(fluid, tank_walls([0, 0], [1, 1], 0.1), cfg, params, **args)


def test_make_case_rejects_nan_positions_int_dtype_and_nan_v_ref():
    fluid = fluid_block([0, 0], [0.5, 0.5], 0.1)
    bad = fluid.copy()
    bad[3, 0] = NAN
    with pytest.raises(ValueError, match=r"fluid positions: 1 are not finite \(first: #3"):
        _make(bad)
    with pytest.raises(ValueError, match="dtype=int32 must be a floating-point dtype"):
        _make(fluid, dtype=jnp.int32)
    with pytest.raises(ValueError, match="v_ref=nan"):
        _make(fluid, v_ref=NAN)
    with pytest.raises(ValueError, match="tank_upper"):
        _make(fluid, tank_upper=[1, NAN])


# --------------------------------------------------------------------------- D16 dx coarser than the column
def test_dx_coarser_than_the_column_is_refused(capsys):
    err = _cli_error(capsys, "dambreak", "--dx", "5", "--t-end", "0.02")
    assert "width=1 m is only 0.2·dx" in err and "at least 4 particles" in err
    err = _cli_error(capsys, "dambreak", "--width", "0.01", "--dx", "0.1", "--t-end", "0.02")
    assert "width=0.01 m" in err and "lower dx to ≤ 0.0025 m" in err
    with pytest.raises(ValueError, match="fill=0.2 m is only 2·dx"):
        jaxsph.hydrostatic_tank(dim=2, dx=0.1, fill=0.2)


# --------------------------------------------------------------------------- D17 the right value named
def test_messages_name_the_value_given(capsys):
    assert "stiffness=inf" in _cli_error(capsys, "dambreak", "--dx", "0.1", "--stiffness", "inf")
    assert "rest_density=inf" in _cli_error(capsys, "dambreak", "--dx", "0.1",
                                            "--rest-density", "inf")
    with pytest.raises(ValueError, match="gravity=nan"):
        jaxsph.dambreak(dim=2, dx=0.1, gravity=NAN)
    err = _cli_error(capsys, "waterwheel", "--dx", "0.1", "--paddle-length", "5")
    assert "paddle_length=5 m" in err and "default axle" in err
    with pytest.raises(ValueError, match="lower dx") as info:
        jaxsph.waterwheel(dim=3, dx=0.25)
    assert "wheel_width=0.0" not in str(info.value)


def test_printed_dt_limit_is_itself_accepted(capsys):
    err = _cli_error(capsys, "dambreak", "--dx", "0.1", "--t-end", "0.02", "--dt", "0.00452")
    limit = err.split("dt ≤ ")[1].split(" s")[0]
    assert len(limit.replace("0.", "", 1).lstrip("0")) == 4  # 4 significant digits
    case = jaxsph.dambreak(dim=2, dx=0.1, dt=float(limit))
    assert case.config.dt == float(limit)
    assert floor_digits(0.0045186) == "0.004518" and float(floor_digits(1 / 3)) <= 1 / 3


# --------------------------------------------------------------------------- D18–D20 wheel ω, viscosity
@pytest.mark.parametrize("omega", ["inf", "nan"])
def test_wheel_omega_must_be_finite(capsys, omega):
    assert f"wheel_omega={omega}" in _cli_error(capsys, "waterwheel", "--dx", "0.1",
                                                "--wheel-omega", omega)
    assert f"wheel_omega={omega}" in _cli_error(capsys, "waterwheel", "--dx", "0.1",
                                                "--fixed-wheel", "--wheel-omega", omega)


def test_default_dt_sees_the_wheel_tip_speed():
    still = jaxsph.waterwheel(dim=2, dx=0.1, wheel_motion="prescribed")
    fast = jaxsph.waterwheel(dim=2, dx=0.1, wheel_motion="prescribed", wheel_omega=100.0)
    radius = fast.geometry["wheel"]["swept_radius"]
    assert fast.config.dt <= 0.4 * 0.1 / (100.0 * radius) * (1 + 1e-9) < still.config.dt
    with pytest.raises(ValueError, match="violates CFL"):
        jaxsph.waterwheel(dim=2, dx=0.1, wheel_motion="prescribed", wheel_omega=100.0,
                          dt=still.config.dt)


def test_viscous_time_step_limit(capsys):
    err = _cli_error(capsys, "dambreak", "--dx", "0.1", "--t-end", "0.02", "--viscosity", "1e6",
                     "--dt", "0.001")
    assert "viscosity=1e+06" in err and "largest stable dt 1e-09 s" in err
    case = jaxsph.dambreak(dim=2, dx=0.1, viscosity=1e6)  # the default dt obeys the limit
    assert case.config.dt <= 0.1 * 0.1**2 / 1e6 * (1 + 1e-12)
    assert jaxsph.dambreak(dim=2, dx=0.1, viscosity=1e6, dt=1e-9).config.dt == 1e-9
    assert max_stable_dt(case.config, 1e6, 1000.0, 1.0, viscosity=1.0) == pytest.approx(1e-3)
    with pytest.raises(ValueError, match="viscous limit"):
        check_time_step(dataclasses.replace(case.config, dt=1e-3), 1e3, 1000.0, 1.0,
                        viscosity=2.0)


# --------------------------------------------------------------------------- D10 int32 settings
def test_iterations_beyond_int32_are_refused(capsys):
    err = _cli_error(capsys, "dambreak", "--dx", "0.1", "--t-end", "0.02",
                     "--iterations", "100000000000")
    assert "iterations=100000000000" in err and "from 1 to 100000" in err
    with pytest.raises(ValueError, match="chunk_length=10000000000"):
        jaxsph.dambreak(dim=2, dx=0.1, chunk_length=10**10)
    with pytest.raises(ValueError, match="capacity_multiplier=1e\\+30"):
        jaxsph.Config(dim=2, dx=0.1, dt=1e-3, capacity_multiplier=1e30)


# --------------------------------------------------------------------------- D12 paddles
def test_paddle_count_is_bounded(capsys):
    err = _cli_error(capsys, "waterwheel", "--dx", "0.05", "--paddles", "100000")
    assert "paddles=100000" in err
    err = _cli_error(capsys, "waterwheel", "--dx", "0.05", "--paddles", "60")
    assert "paddles=60" in err and "at most 15 paddles" in err
    assert jaxsph.waterwheel(dim=2, dx=0.05, paddles=15).geometry["wheel"]["paddles"] == 15


# --------------------------------------------------------------------------- D25 fit / rollout
def test_fit_and_rollout_arguments(small):
    target = {"kinetic_energy": np.ones(3)}
    with pytest.raises(ValueError, match="iterations=0"):
        jaxsph.fit(small, target, 5, iterations=0, progress=False)
    with pytest.raises(ValueError, match="'gravity' is a vector"):
        jaxsph.fit(small, target, 5, names=("gravity",), progress=False)
    with pytest.raises(ValueError, match="all zeros"):
        jaxsph.fit(small, {"kinetic_energy": np.zeros(3)}, 5, progress=False)
    with pytest.raises(ValueError, match="n_steps=None"):
        jaxsph.rollout(small, n_steps=None)
    with pytest.raises(ValueError, match="n_steps=10000000000"):
        jaxsph.rollout(small, n_steps=10**10)
    with pytest.raises(ValueError, match="learning_rate=nan"):
        jaxsph.fit(small, target, 5, learning_rate=NAN, progress=False)


# --------------------------------------------------------------------------- fuzz-style sweep
@pytest.mark.parametrize("builder", ["dambreak", "hydrostatic_tank", "waterwheel"])
@pytest.mark.parametrize("value", [NAN, INF, -INF, 0.0, -1.0, 1e300, 1e-300])
def test_every_numeric_argument_raises_a_value_error(builder, value):
    """Each numeric argument of the builders, set to a hostile value, builds or raises a
    ValueError (never another exception, a NaN case or a hang)."""
    names = [n for n, d in registry.builder_arguments(builder).items()
             if isinstance(d, float) and not isinstance(d, bool)
             or n in ("dx", "dt", "stiffness", "support_radius", "v_ref", "skin", "tolerance",
                      "paddles", "hub_radius", "paddle_length", "paddle_thickness",
                      "wheel_density", "wheel_inertia", "tank_length", "tank_height", "layers",
                      "iterations", "chunk_length")]
    names = [n for n in names if n in registry.builder_arguments(builder)]
    for name in names:
        args = {"dim": 2, "dx": 0.1, name: value}
        try:
            case = getattr(jaxsph, builder)(**args)
        except ValueError as e:
            assert "\n" not in str(e)
            continue
        for leaf in (case.params.viscosity, case.params.stiffness, case.config.dt):
            assert math.isfinite(float(leaf)), (name, value)
