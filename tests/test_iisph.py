"""IISPH (``core.solvers.IISPH``): the diagonal is the density's response to a particle's own
pressure, the warm start changes the iterations and not the converged flow, the water rests
hydrostatically, fixed iterations are differentiable, and the settings name bad values."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.core import coupling
from jaxsph.core.config import max_stable_dt
from jaxsph.core.solvers import IISPH, IterativeSESPH, PressureProblem, get_solver
from test_wall_pressure import tank_pairs  # the step's pairs and density of a tank at rest

G, RHO0 = 9.81, 1000.0


def tank_problem(case, state, dt, boundary_pressure):
    """A ``PressureProblem`` of ``state`` without a body, at rest (v* = 0)."""
    pairs, rho, _ = tank_pairs(case, state)
    zero = jnp.zeros((), rho.dtype)
    body = coupling.EmptyCoupling(omega_star=zero, force_visc=jnp.zeros(case.config.dim, rho.dtype),
                                  torque_visc=zero)
    return PressureProblem(
        pairs=pairs, rho=rho, v_star=jnp.zeros_like(state.fluid.x),
        div_walls=jnp.zeros_like(rho), stiffness=jnp.asarray(1e5), rest_density=RHO0,
        body=body, dt=dt, boundary_pressure=boundary_pressure,
        mass=RHO0 * case.config.particle_volume)


@pytest.mark.parametrize("boundary_pressure", ["akinci", "mirror"])
def test_diagonal_is_the_density_response_to_the_own_pressure(boundary_pressure):
    """d_i = −∂ρ*_i/∂p_i: a unit pressure at one particle alone, applied through the
    problem's own pressure force and divergence, takes d_i from its predicted density —
    in the bulk, beside a wall and at the free surface."""
    case = jaxsph.hydrostatic_tank(dim=2, dx=0.1, width=0.8, fill=0.6,
                                   boundary_pressure=boundary_pressure)
    problem = tank_problem(case, case.state, 1e-3, boundary_pressure)
    d = np.asarray(problem.diagonal())
    assert np.all(d > 0)
    x = np.asarray(case.state.fluid.x)
    picks = {int(np.argmin(x[:, 1])), int(np.argmax(x[:, 1])),
             int(np.argmin(np.abs(x[:, 0] - 0.4) + np.abs(x[:, 1] - 0.3)))}
    v0 = problem.v_star
    rho_before = problem.predicted_density(v0, 0.0)
    for i in picks:
        unit = 1e4  # Pa: a response well above the round-off of ρ ≈ ρ0 (it is linear in p)
        p = jnp.zeros_like(problem.rho).at[i].set(unit)
        v, _ = problem.apply_pressure(v0, 0.0, p)
        response = float(rho_before[i] - problem.predicted_density(v, 0.0)[i]) / unit
        np.testing.assert_allclose(response, d[i], rtol=1e-9, err_msg=f"particle {i}")


def dambreak_run(solver, n_steps, dx=0.1):
    case = jaxsph.dambreak(dim=2, dx=dx, solver=solver)
    return jaxsph.rollout(case, n_steps=n_steps, checkpoint=False)


def test_warm_start_converges_to_the_same_flow():
    """Warm (w = 0.5) and cold (w = 0) starts solve the same problem: at a tolerance of
    1e-8 two dam breaks end 20 steps later within 1e-6 m of each other (they moved 0.3 m;
    measured 2e-7 m, and 2e-5 m at 1e-6: the gap is the tolerance's)."""
    runs = {w: dambreak_run(IISPH(iterations=3000, tolerance=1e-8, warm_start=w), 20)
            for w in (0.0, 0.5)}
    (cold, cold_obs), (warm, warm_obs) = runs[0.0], runs[0.5]
    assert np.asarray(cold_obs.iterations).max() < 3000
    assert np.asarray(warm_obs.iterations).max() < 3000
    moved = float(jnp.max(jnp.abs(cold.fluid.x - jaxsph.dambreak(dim=2, dx=0.1).state.fluid.x)))
    assert moved > 0.2
    assert float(jnp.max(jnp.abs(warm.fluid.x - cold.fluid.x))) < 1e-6


def test_tolerance_mode_meets_the_tolerance_with_fewer_iterations():
    """Tolerance 0.1 % on the 2D dam break (dx 0.05, 300 steps): IISPH keeps the mean density
    error at most the tolerance each step (its two-sided residual bounds it), with fewer
    iterations warm than cold, and fewer than iterative SESPH at the same tolerance."""
    _, obs = dambreak_run(IISPH(iterations=100, tolerance=1e-3), 300, dx=0.05)
    _, cold = dambreak_run(IISPH(iterations=100, tolerance=1e-3, warm_start=0.0), 300, dx=0.05)
    _, ref = dambreak_run(IterativeSESPH(iterations=100, tolerance=1e-3), 300, dx=0.05)
    err = np.asarray(obs.density_error_mean)
    capped = np.asarray(obs.iterations) == 100
    assert np.all(err[~capped] <= 1e-3 * 1.0001)
    assert capped.sum() <= 2  # the first steps start from rest: no pressure to warm from
    mean_it = float(np.mean(obs.iterations))
    assert mean_it < 0.8 * float(np.mean(cold.iterations))
    assert mean_it < 0.8 * float(np.mean(ref.iterations))
    assert np.all(np.asarray(obs.finite)) and np.all(np.asarray(obs.in_domain))


def test_iisph_holds_hydrostatic_pressure():
    """A tank settles to p = ρ0 g (h − y) in the bulk (slope within 5 %, mean within 5 %;
    measured 0.3 % and 3.8 % at dx 0.025, 1.5–5.5 % and 5–7 % at dx 0.05)."""
    case = jaxsph.hydrostatic_tank(dim=2, dx=0.025, viscosity=0.01, solver="iisph")
    assert isinstance(case.config.solver, IISPH)
    state, obs = jaxsph.rollout(case, n_steps=int(round(2.0 / case.config.dt)))
    x, p = np.asarray(state.fluid.x), np.asarray(state.fluid.p)
    fill, width = case.geometry["fill_height"], case.geometry["tank_upper"][0]
    bulk = ((x[:, 1] > 0.2 * fill) & (x[:, 1] < 0.8 * fill)
            & (x[:, 0] > 0.2 * width) & (x[:, 0] < 0.8 * width))
    exact = RHO0 * G * (fill - x[:, 1])
    assert np.mean(np.abs(p[bulk] - exact[bulk])) / np.mean(exact[bulk]) < 0.05
    slope = np.polyfit(x[bulk, 1], p[bulk], 1)[0]
    assert abs(slope / (-RHO0 * G) - 1) < 0.05
    assert float(np.mean(np.asarray(obs.density_error_mean)[-50:])) <= 0.005
    assert float(obs.max_speed[-1]) < 0.1


def test_fixed_iterations_are_differentiable():
    """Reverse mode through the warm-started loop (the last step's pressure is part of the
    state) equals central differences in float64."""
    case = jaxsph.dambreak(dim=2, dx=0.1, solver=IISPH(iterations=4))

    def energy(params):
        _, obs = jaxsph.rollout(case, params, n_steps=20)
        return obs.kinetic_energy[-1]

    params = dataclasses.replace(case.params, viscosity=jnp.asarray(1e-3))
    value, g = jax.value_and_grad(energy)(params)
    assert np.isfinite(float(g.viscosity)) and float(g.viscosity) < 0
    h = 1e-6
    fd = (energy(dataclasses.replace(params, viscosity=params.viscosity + h))
          - energy(dataclasses.replace(params, viscosity=params.viscosity - h))) / (2 * h)
    np.testing.assert_allclose(float(g.viscosity), float(fd), rtol=1e-4)


def test_settings_name_bad_values_and_round_trip():
    for bad, word in [(dict(relaxation=0.0), "relaxation"), (dict(relaxation=1.5), "relaxation"),
                      (dict(relaxation=True), "relaxation"), (dict(warm_start=-0.1), "warm_start"),
                      (dict(warm_start=2), "warm_start"), (dict(iterations=0), "iterations"),
                      (dict(tolerance=0.0), "tolerance")]:
        with pytest.raises(ValueError, match=word):
            IISPH(**bad)
    solver = IISPH(iterations=7, tolerance=1e-3, relaxation=0.4, warm_start=0.25)
    assert get_solver(solver.to_dict()) == solver
    assert get_solver("IISPH") == IISPH()
    config = jaxsph.Config(dim=2, dx=0.05, dt=1e-3, solver=solver)
    assert jaxsph.Config.from_dict(config.to_dict()).solver == solver
    with pytest.raises(ValueError, match="iisph"):
        get_solver("isph")


def test_the_stiffness_does_not_limit_the_time_step():
    """IISPH's gain is its own (ω ρ0/d_i): a stiffness whose sound speed refuses a dt for
    iterative SESPH does not refuse it for IISPH, the adaptive dt ignores it too, and the
    run holds the density error at its tolerance."""
    kw = dict(dim=2, dx=0.05, stiffness=1e7, dt=2e-3)  # SESPH: dt ≤ 0.69 ms at this k
    with pytest.raises(ValueError, match="sound-speed limit"):
        jaxsph.dambreak(**kw)
    case = jaxsph.dambreak(**kw, solver="iisph", tolerance=1e-3, iterations=50)
    assert max_stable_dt(case.config, 1e7, RHO0, 1.0) > 2e-3
    _, obs = jaxsph.rollout(case, n_steps=150, checkpoint=False)
    assert np.all(np.asarray(obs.finite)) and np.all(np.asarray(obs.in_domain))
    err = np.asarray(obs.density_error_mean)[np.asarray(obs.iterations) < 50]
    assert err.size > 140 and np.all(err <= 1e-3 * 1.0001)
    adaptive = jaxsph.dambreak(**kw, solver="iisph", time_step="adaptive")
    _, obs = jaxsph.rollout(adaptive, n_steps=5, checkpoint=False)
    assert float(np.asarray(obs.time_step)[0]) == pytest.approx(2e-3)  # the cap, not c's limit


def test_cli_runs_iisph_with_its_defaults_and_resumes_bit_for_bit(tmp_path, monkeypatch):
    """What a user types, in an empty folder: `jaxsph run dambreak --solver iisph` with a
    tolerance writes runs/dambreak.h5 whose stored solver is IISPH (the warm start and
    relaxation at their defaults); resumed from a middle frame it repeats the uninterrupted
    run bit for bit (the warm start reads the last step's pressure from the frame)."""
    import h5py

    from jaxsph.cli import main

    monkeypatch.chdir(tmp_path)
    argv = ["run", "dambreak", "--dx", "0.1", "--solver", "iisph", "--tolerance", "1e-3",
            "--t-end", "0.12", "--chunk-length", "10", "--frame-every", "10", "--no-plot",
            "--quiet"]
    assert main(argv) == 0
    full = tmp_path / "runs" / "dambreak.h5"
    traj = jaxsph.read_trajectory(full)
    assert traj.config["solver"] == IISPH(iterations=10, tolerance=1e-3).to_dict()
    assert traj.n_frames >= 4
    jaxsph.resume(full, frame=2, out=tmp_path / "again.h5", progress=False)

    def datasets(path):
        out = {}
        with h5py.File(path, "r") as f:
            f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                         if isinstance(obj, h5py.Dataset) else None)
        return out

    a, b = datasets(full), datasets(tmp_path / "again.h5")
    assert a.keys() == b.keys()
    assert all(np.array_equal(a[k], b[k]) for k in a if "particles" in k or "observables" in k)
