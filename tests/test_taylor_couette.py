"""Circular Couette flow: loads on a rotating, curved body against the exact steady flow
(experiments/taylor_couette.py runs the full matrix: both starts, Re 0.5 and 10, both
kernels, 16 rings)."""
import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from jaxsph.cli import main
from jaxsph.run.loads import boundary_loads
from jaxsph.run.rollout import rollout
from jaxsph.scenes.taylor_couette import (taylor_couette, taylor_couette_profile,
                                          taylor_couette_torque)

R1, R2, OMEGA = 1e-3, 2e-3, 5.0


def _tangential(state):
    x, v = np.asarray(state.fluid.x), np.asarray(state.fluid.v)
    r = np.linalg.norm(x, axis=1)
    return r, (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0]) / r


@pytest.fixture(scope="module")
def steady():
    """8 rings across the gap (603 particles), Re 0.5, cubic, one viscous time (640 steps)."""
    case = taylor_couette(dx=(R2 - R1) / 8, dtype="float64")
    n = int(round(case.geometry["viscous_time"] / case.config.dt))
    state, obs = rollout(case, case.params, n, checkpoint=False)
    return case, state, obs


def test_steady_torque_and_profile_match_the_exact_flow(steady):
    # The rule before this test (ghost velocity from the samples' own ω×r, no isotropic
    # weights) read 0.727 of the torque and a profile 7.3 % of ωR1 off at this size.
    case, state, obs = steady
    exact = case.geometry["torque_analytic"]
    assert exact == pytest.approx(taylor_couette_torque(R1, R2, OMEGA, 1e-5, 1000.0))
    assert exact < 0  # the fluid holds the cylinder back
    torque = np.asarray(obs.wheel_torque)[-64:].mean()
    assert torque / exact == pytest.approx(1.0, abs=0.05)
    r, u = _tangential(state)
    error = np.max(np.abs(u - taylor_couette_profile(r, R1, R2, OMEGA))) / (OMEGA * R1)
    assert error < 0.03
    # a steady flow passes the torque on: the fixed outer cylinder feels the opposite
    loads = boundary_loads(case, state)
    assert loads["walls"]["torque"] == pytest.approx(-loads["wheel"]["torque"], rel=0.02)
    assert abs(loads["wheel"]["torque_pressure"]) < 0.02 * abs(exact)


def test_fluid_turning_with_the_body_feels_no_viscous_torque():
    # A rigid rotation has no shear: the no-slip ghost must mirror the fluid's velocity
    # relative to the body's own field ω×(x − c). With the samples' velocity at their
    # depth (the earlier rule) this read 0.1 of the steady torque.
    case = taylor_couette(dx=(R2 - R1) / 6, dtype="float64")
    x = case.state.fluid.x
    spin = OMEGA * jnp.stack([-x[:, 1], x[:, 0]], -1)
    state = dataclasses.replace(case.state,
                                fluid=dataclasses.replace(case.state.fluid, v=spin))
    loads = boundary_loads(case, state)
    assert abs(loads["wheel"]["torque_viscous"]) < 1e-10 * abs(case.geometry["torque_analytic"])


def test_boundary_loads_read_what_the_step_applies():
    # The viscous torque of a step is evaluated on the state it starts from.
    case = taylor_couette(dx=(R2 - R1) / 6, dtype="float64")
    state, _ = rollout(case, case.params, 20, checkpoint=False)
    loads = boundary_loads(case, state)
    _, obs = rollout(case, case.params, 1, state=state, checkpoint=False)
    assert loads["wheel"]["torque_viscous"] == pytest.approx(
        float(obs.wheel_torque_viscous[0]), rel=1e-10)


@pytest.mark.parametrize("lattice", ["rings", "jittered"])
def test_builder_records_the_case(lattice):
    case = taylor_couette(lattice=lattice, dtype="float64")
    g = case.geometry
    assert g["rings"] == 16 and g["reynolds_number"] == pytest.approx(0.5)
    assert case.config.wheel_motion == "prescribed"
    assert float(case.state.wheel.angular_velocity) == OMEGA
    r = np.linalg.norm(np.asarray(case.state.fluid.x), axis=1)
    assert r.min() > R1 and r.max() < R2
    assert case.scenario["lattice"] == lattice and case.config.pressure_clamp == "none"


@pytest.mark.parametrize("kwargs, words", [
    (dict(dim=3), "2D"),
    (dict(outer_radius=0.5e-3), "must exceed inner_radius"),
    (dict(wheel_omega=0.0), "wheel_omega=0"),
    (dict(lattice="square"), "rings"),
    (dict(dx=0.4e-3), "at least 4 rings"),
    (dict(viscosity=0.0), "ν > 0"),
])
def test_bad_input_is_named(kwargs, words):
    with pytest.raises(ValueError, match=words):
        taylor_couette(**kwargs)


def test_scene_runs_from_an_empty_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "taylor_couette", "--dx", "2.5e-4", "--t-end", "0.004", "--quiet",
                 "--lattice", "jittered"]) == 0
    assert (tmp_path / "runs" / "taylor_couette.h5").is_file()
    assert (tmp_path / "runs" / "taylor_couette.png").is_file()


@pytest.mark.heavy  # 32 s: the torque's AD = FD; by default the steady
# torque and profile, the loads and the rigid rotation (the wheel's AD: test_waterwheel_gradients)
def test_torque_gradient_matches_finite_differences_and_resume_is_exact(tmp_path):
    # Both new rules (the body-field ghost, the isotropic weights) inside the derivative:
    # d(mean torque over 30 steps)/d(ν, k) by reverse mode against central differences.
    import jax

    import jaxsph
    from test_gradients import central_difference
    from test_restart import assert_same_file

    case = taylor_couette(dx=(R2 - R1) / 6, dtype="float64")
    assert case.config.viscosity_correction == "isotropic"

    def loss(params):
        _, obs = rollout(case, params, n_steps=30)
        return jnp.mean(obs.wheel_torque[-10:])

    grads = jax.grad(loss)(case.params)
    for name in ("viscosity", "stiffness"):
        fd = central_difference(loss, case.params, name)
        ad = float(getattr(grads, name))
        assert np.isfinite(ad) and ad != 0.0
        assert abs(ad - fd) <= 1e-5 * abs(fd), (name, ad, fd)
    # a run resumed from its first frame ends bit for bit where the whole run ends
    full, part = tmp_path / "full.h5", tmp_path / "part.h5"
    for out in (full, part):
        c = taylor_couette(dx=(R2 - R1) / 6, dtype="float64", chunk_length=10)
        jaxsph.simulate(c, t_end=40 * c.config.dt, out=out, frame_every=20, progress=False)
    jaxsph.resume(part, frame=1, progress=False, overwrite=True)
    assert_same_file(part, full)
    assert jaxsph.load_case(part).config.viscosity_correction == "isotropic"
