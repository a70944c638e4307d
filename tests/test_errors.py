"""Bad input fails early with a message naming the value and what to do."""
import dataclasses

import numpy as np
import pytest

import jaxsph
from jaxsph.core.solvers import BasicSESPH
from jaxsph.core.state import FluidState
from jaxsph.scenes.geometry import fluid_block, tank_walls


@pytest.mark.parametrize("kwargs, match", [
    ({"dx": 0.0}, "dx=0.0"),
    ({"dx": -0.02}, "dx=-0.02"),
    ({"dt": 0.0}, "dt=0.0"),
    ({"dt": -1e-4}, "dt=-0.0001"),
    ({"rest_density": 0.0}, "rest_density=0.0"),
    ({"rest_density": -5.0}, "rest_density=-5.0"),
    ({"viscosity": -1e-3}, "viscosity=-0.001"),
    ({"stiffness": -1.0}, "stiffness=-1.0"),
    ({"dim": 4}, "dim=4"),
    ({"dim": 1}, "dim=1"),
    ({"kernel": "gaussian"}, "unknown kernel 'gaussian'"),
    ({"solver": "pcisph"}, "unknown solver 'pcisph'"),
    ({"iterations": 0}, "iterations=0"),
    ({"boundary_pressure": "ghost"}, "boundary_pressure='ghost'"),
])
def test_bad_settings(kwargs, match):
    args = {"dim": 2, "dx": 0.1, **kwargs}
    with pytest.raises(ValueError, match=match):
        jaxsph.dambreak(**args)


def test_dt_above_cfl_is_rejected():
    with pytest.raises(ValueError, match=r"dt=0.01 s violates CFL for dx=0.02 m .*dt ≤"):
        jaxsph.dambreak(dim=2, dx=0.02, dt=0.01, stiffness=1e3)


def test_dt_above_sound_speed_limit_is_rejected():
    with pytest.raises(ValueError, match="sound-speed limit of stiffness=1e\\+08 Pa"):
        jaxsph.dambreak(dim=2, dx=0.02, dt=5e-4, stiffness=1e8)


def _make(fluid, dx=0.1):
    cfg = jaxsph.Config(dim=2, dx=dx, dt=1e-3)
    params = jaxsph.Params.create(2, stiffness=1e4)
    walls = tank_walls([0, 0], [1, 1], dx)
    return jaxsph.make_case(fluid, walls, cfg, params, tank_lower=[0, 0], tank_upper=[1, 1],
                            v_ref=1.0)


def test_fluid_outside_tank_is_rejected():
    fluid = fluid_block([0.5, 0.5], [1.5, 0.9], 0.1)
    with pytest.raises(ValueError, match="fluid particles lie outside the tank"):
        _make(fluid)


def test_fluid_overlapping_walls_is_rejected():
    fluid = fluid_block([0, 0], [0.5, 0.5], 0.1) - np.array([0.04, 0.0])
    with pytest.raises(ValueError, match="overlaps the walls"):
        _make(np.clip(fluid, 0.0, None))


def test_column_wider_than_tank_is_rejected():
    with pytest.raises(ValueError, match="outside the tank"):
        jaxsph.dambreak(dim=2, dx=0.1, width=1.0, tank_length=0.5)


def test_bad_params_in_rollout_and_simulate():
    case = jaxsph.dambreak(dim=2, dx=0.1)
    bad = dataclasses.replace(case.params, viscosity=case.params.viscosity * 0 - 1.0)
    with pytest.raises(ValueError, match="viscosity=-1.0"):
        jaxsph.simulate(case, t_end=0.01, params=bad, progress=False)
    with pytest.raises(ValueError, match="t_end"):
        jaxsph.simulate(case, t_end=-1.0, progress=False)
    with pytest.raises(ValueError, match="n_steps"):
        jaxsph.rollout(case, n_steps=0)


def test_blow_up_stops_the_run_and_keeps_frames(tmp_path):
    # Basic solver at 30× its stable dt (checks disabled on purpose): particles are shot
    # through the walls within a few steps.
    ok = jaxsph.dambreak(dim=2, dx=0.05, solver="basic")
    case = jaxsph.dambreak(dim=2, dx=0.05, solver="basic", dt=30 * ok.config.dt,
                           check_dt=False, chunk_length=10)
    out = tmp_path / "blowup.h5"
    with pytest.raises(jaxsph.SimulationError, match=r"left the domain .* at step \d+ .*Lower dt") as info:
        jaxsph.simulate(case, t_end=3.0, out=out, frame_every=10, progress=False)
    err = info.value
    assert err.step is not None and err.step > 0
    traj = jaxsph.read_trajectory(out)
    assert traj.n_frames >= 1
    assert traj.steps[-1] < err.step
    steps, _, values = traj.observable("kinetic_energy")
    assert steps.size == err.step - 1 and np.all(np.isfinite(values))
    assert traj.summary["steps"] == err.step - 1


def test_nan_in_state_is_reported_with_its_step(tmp_path):
    case = jaxsph.dambreak(dim=2, dx=0.1, chunk_length=10)
    first = jaxsph.simulate(case, t_end=20 * case.config.dt, out=tmp_path / "a.h5", progress=False)
    fluid = first.state.fluid
    poisoned = jaxsph.State(
        fluid=FluidState(x=fluid.x, v=fluid.v.at[3, 0].set(np.nan), rho=fluid.rho, p=fluid.p),
        boundary=first.state.boundary, time=first.state.time, step=first.state.step)
    out = tmp_path / "b.h5"
    with pytest.raises(jaxsph.SimulationError, match="non-finite positions or velocities at step 21"):
        jaxsph.simulate(case, t_end=60 * case.config.dt, state=poisoned, out=out, progress=False)
    assert jaxsph.read_trajectory(out).n_frames == 1  # the start frame survives


def test_solver_names_are_case_insensitive_and_cli_rejects_mixed_flags(capsys):
    from jaxsph.cli import main

    assert isinstance(jaxsph.dambreak(dim=2, dx=0.1, solver="Basic").config.solver, BasicSESPH)
    assert main(["run", "dambreak", "--dx", "0.1", "--solver", "basic", "--iterations", "5"]) == 2
    assert "apply to --solver sesph or iisph only" in capsys.readouterr().err


def test_t_end_before_start_is_rejected():
    case = jaxsph.dambreak(dim=2, dx=0.1, chunk_length=10)
    first = jaxsph.simulate(case, t_end=20 * case.config.dt, progress=False)
    with pytest.raises(ValueError, match="not after the start state's time"):
        jaxsph.simulate(case, t_end=10 * case.config.dt, state=first.state, progress=False)
