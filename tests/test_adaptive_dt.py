"""Adaptive time step (Config.time_step='adaptive'): the limits, exact time keeping, landing
on t_end and frame times, bit-for-bit resume, refusal to differentiate, the physics."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.cli import main
from jaxsph.core.config import (CFL_FACTOR, MIN_ADAPTIVE_FRACTION, adaptive_dt, max_stable_dt)
from jaxsph.core.state import AdaptiveObservables
from jaxsph.run.rollout import compiled_rollout
from jaxsph.scenes import scenefile

from test_restart import assert_same_file


def sound_capped(builder, **kwargs):
    """``builder(**kwargs)`` with adaptive steps capped at the sound-speed limit of its
    default stiffness (√2 × its fixed dt): the CFL of the current speed sets the steps once
    the flow is faster than v_ref/√2."""
    fixed = builder(**kwargs)
    cap = max_stable_dt(fixed.config, float(fixed.params.stiffness),
                        float(fixed.params.rest_density), 1e-12,
                        float(fixed.params.viscosity)) * (1 - 1e-6)
    case = builder(time_step="adaptive", dt=cap, **kwargs)
    assert float(case.params.stiffness) == float(fixed.params.stiffness)
    assert cap > 1.4 * fixed.config.dt
    return case, fixed


def test_setting_is_checked_and_reaches_config_scene_and_flags(capsys):
    assert jaxsph.dambreak(dim=2, dx=0.1).config.time_step == "fixed"
    case = jaxsph.dambreak(dim=2, dx=0.1, time_step="Adaptive")
    assert case.config.adaptive and case.config.to_dict()["time_step"] == "adaptive"
    assert "time_step" not in jaxsph.dambreak(dim=2, dx=0.1).config.to_dict()  # files unchanged
    with pytest.raises(ValueError, match="time_step='sometimes'"):
        jaxsph.dambreak(dim=2, dx=0.1, time_step="sometimes")
    with pytest.raises(ValueError, match="choose one of"):
        jaxsph.Config(dim=2, dx=0.1, dt=1e-3, time_step=1)
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    assert "--time-step" in capsys.readouterr().out
    scene = scenefile.load_scene("dambreak").with_overrides(
        {"dx": 0.1, "time_step": "adaptive"})
    assert scene.build().config.adaptive


def test_limits_are_those_of_max_stable_dt():
    config = jaxsph.dambreak(dim=2, dx=0.05).config
    k, rho0, nu = 4.7e5, 1000.0, 1e-6

    def dt(speed, viscosity=nu, stiffness=k):
        return float(adaptive_dt(config, jnp.asarray(speed), viscosity, stiffness, rho0))

    assert dt(0.0) == pytest.approx(config.dt)  # at rest: the cap
    assert dt(100.0) == pytest.approx(CFL_FACTOR * config.dx / 100.0)
    assert dt(100.0) == pytest.approx(max_stable_dt(config, k, rho0, 100.0, nu))
    assert dt(0.0, viscosity=1.0) == pytest.approx(max_stable_dt(config, k, rho0, 1e-9, 1.0))
    assert dt(0.0, stiffness=1e9) == pytest.approx(max_stable_dt(config, 1e9, rho0, 1e-9))
    assert dt(1e9) == pytest.approx(MIN_ADAPTIVE_FRACTION * config.dt)  # a blow-up is floored


def test_steps_follow_the_peak_speed_and_time_is_their_exact_sum():
    """The CFL of the current speed takes over from the cap; float32 time carried by
    compensated summation."""
    case, _ = sound_capped(jaxsph.dambreak, dim=2, dx=0.05, v_ref=4.0, dtype="float32")
    state, obs = jaxsph.rollout(case, n_steps=150, checkpoint=False)
    assert isinstance(obs, AdaptiveObservables) and bool(np.all(obs.finite))
    dt, speed = np.asarray(obs.time_step, np.float64), np.asarray(obs.max_speed, np.float64)
    # each step: the CFL limit of the speed the previous one ended with, at most the cap
    want = np.minimum(case.config.dt, CFL_FACTOR * case.config.dx / speed[:-1])
    np.testing.assert_allclose(dt[1:], want, rtol=2e-6)
    assert dt[0] == pytest.approx(case.config.dt) and dt.min() < 0.7 * case.config.dt
    assert np.count_nonzero(dt < 0.99 * case.config.dt) > 50
    exact = math.fsum(dt)
    true_time = float(state.time) - float(state.time_residual)
    assert abs(true_time - exact) < 1e-9 * exact  # float32 time, to float64 round-off
    np.testing.assert_allclose(np.asarray(obs.time, np.float64), np.cumsum(dt), rtol=2e-7)


def test_fixed_steps_are_as_before_and_refuse_t_stop():
    case = jaxsph.dambreak(dim=2, dx=0.1)
    _, obs = jaxsph.rollout(case, n_steps=3)
    assert type(obs) is jaxsph.Observables and obs.time_step is None
    fn = compiled_rollout(case.config, case.neighbour_system, 3)
    with pytest.raises(ValueError, match="t_stop is for time_step='adaptive'"):
        fn(case.state, case.neighbours, case.params, 0.01)


def test_t_stop_lands_exactly_and_the_steps_after_it_do_nothing():
    case = jaxsph.dambreak(dim=2, dx=0.1, time_step="adaptive", dtype="float32")
    dt = case.config.dt
    t_stop = np.float32(4.3 * dt)
    fn = compiled_rollout(case.config, case.neighbour_system, 8)
    state, nbrs, obs = fn(case.state, case.neighbours, case.params, jnp.asarray(t_stop))
    steps = np.asarray(obs.time_step)
    # 3 full steps, then 1.3 dt left: halved, not a full step and a 0.3 sliver
    np.testing.assert_allclose(steps[:5], [dt, dt, dt, 0.65 * dt, 0.65 * dt], rtol=1e-5)
    assert np.all(steps[5:] == 0) and int(state.step) == 5
    assert float(state.time) == float(t_stop) and float(state.time_residual) == 0
    assert np.all(np.asarray(obs.time)[4:] == t_stop)
    again, _, obs2 = fn(state, nbrs, case.params, jnp.asarray(t_stop))  # already there
    assert np.all(np.asarray(obs2.time_step) == 0) and int(again.step) == 5
    np.testing.assert_array_equal(np.asarray(again.fluid.x), np.asarray(state.fluid.x))


def test_differentiating_an_adaptive_run_raises():
    case = jaxsph.dambreak(dim=2, dx=0.1, time_step="adaptive")

    def loss(params):
        return jaxsph.rollout(case, params, n_steps=3)[1].kinetic_energy[-1]

    assert np.isfinite(float(loss(case.params)))  # forward: fine
    with pytest.raises(ValueError, match="forward-only"):
        jax.grad(loss)(case.params)
    with pytest.raises(ValueError, match="forward-only"):
        jax.jvp(loss, (case.params,), (jax.tree_util.tree_map(jnp.ones_like, case.params),))
    with pytest.raises(ValueError, match="forward-only"):
        jaxsph.fit(case, {"kinetic_energy": np.ones(2)}, n_steps=3, iterations=1,
                   progress=False)


@pytest.fixture(scope="module")
def adaptive_run(tmp_path_factory):
    """A coarse float32 waterwheel, spun up, capped at the sound-speed limit: the steps
    follow the flow; frames every 5·dt (less than a chunk of 10 steps)."""
    out = tmp_path_factory.mktemp("adaptive") / "full.h5"
    case = make_case()
    res = jaxsph.simulate(case, t_end=T_END, out=out, frame_every=FRAME_EVERY, progress=False)
    return out, res


T_END, FRAME_EVERY = 0.5, 5


def make_case():
    return sound_capped(jaxsph.waterwheel, dim=2, dx=0.05, chunk_length=10, wheel_omega=4.0,
                        v_ref=2.5, dtype="float32")[0]


def test_simulate_ends_at_t_end_with_frames_at_the_fixed_runs_times(adaptive_run):
    out, res = adaptive_run
    case = make_case()
    traj = jaxsph.read_trajectory(out)
    dt_cap = case.config.dt
    assert traj.status == "completed" and traj.times[-1] == np.float32(T_END)
    assert float(res.state.time) == np.float32(T_END)
    # frames at k·5·dt, as a fixed-step run of this dt has them, then t_end
    grid = np.float32(np.arange(traj.n_frames - 1) * FRAME_EVERY * dt_cap)
    np.testing.assert_array_equal(traj.times[:-1], grid)
    steps, times, dts = traj.observable("time_step")
    assert len(steps) == res.summary["steps"] == traj.steps[-1]
    np.testing.assert_array_equal(steps, np.arange(1, len(steps) + 1))
    assert dts.max() <= dt_cap * (1 + 1e-4) and dts.min() < 0.7 * dt_cap
    # really adaptive: more steps below the cap than the landings on frame times
    assert np.count_nonzero(dts < 0.99 * dt_cap) > 2 * traj.n_frames
    assert math.fsum(dts) == pytest.approx(T_END, rel=1e-6)
    np.testing.assert_array_equal(dts, res.observables["time_step"])
    assert res.summary["time_step"] == "adaptive"
    assert res.summary["dt_min_s"] == pytest.approx(dts.min())
    assert abs(res.summary["wheel_angle_final_rad"]) > 0.5


@pytest.mark.heavy  # the adaptive twin of test_restart's resume from any frame (45 s)
def test_adaptive_resume_from_any_frame_is_bit_for_bit(adaptive_run, tmp_path):
    full, res = adaptive_run
    part = tmp_path / "part.h5"
    jaxsph.simulate(make_case(), t_end=T_END, out=part, frame_every=FRAME_EVERY,
                    progress=False)
    assert_same_file(part, full)  # deterministic
    for frame in (2, 5):
        again = tmp_path / f"again{frame}.h5"
        r = jaxsph.resume(part, frame=frame, out=again, progress=False)
        assert_same_file(again, full)
        np.testing.assert_array_equal(r.observables["time_step"], res.observables["time_step"])
    jaxsph.resume(again, frame=0, progress=False, overwrite=True)
    assert_same_file(again, full)


def test_dambreak_physics_with_adaptive_steps(martin_moyce_path):
    """The surge front (Martin & Moyce) and the density error with adaptive steps whose cap
    is the sound-speed limit (√2 × the fixed dt): the flow's CFL sets most steps.
    Coarse (dx = a/25) so that it stays quick; the bounds of test_dambreak's surge test."""
    case, fixed = sound_capped(jaxsph.dambreak, dim=2, dx=0.04)
    scale = math.sqrt(2 * 9.81 / 1.0)
    res = jaxsph.simulate(case, t_end=2.6 / scale, frame_every=25, progress=False)
    obs = res.observables
    assert res.summary["steps"] < 0.85 * (2.6 / scale) / fixed.config.dt  # fewer steps
    assert float(np.max(obs["density_error_mean"])) < 0.01
    ref = np.loadtxt(martin_moyce_path, delimiter=",", comments="#", skiprows=3)
    z = jaxsph.surge_front(res.state.fluid.x, case.config.dx) / 1.0
    z_ref = np.interp(2.6, ref[:, 0], ref[:, 1])
    assert -0.03 < z / z_ref - 1 < 0.25, (z, z_ref)
