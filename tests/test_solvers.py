"""The pressure-solver interface: a solver written outside the package runs through
``rollout`` unchanged, and a case without a wheel carries the empty body."""
import dataclasses

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

import jaxsph
from jaxsph.core import rigid
from jaxsph.core.solvers import PressureProblem, PressureResult, Solver


@dataclasses.dataclass(frozen=True)
class RelaxedSESPH(Solver):
    """Iterative SESPH with under-relaxed pressure iterates: p_k = ω_r·k(ρ*_k/ρ0 − 1)⁺.

    Defined here, not in the package: it only uses the ``PressureProblem`` building blocks,
    so it couples to a wheel (``apply_pressure`` turns it) without knowing there is one.
    """

    iterations: int = 10
    relaxation: float = 1.0
    name = "relaxed-sesph"

    def solve(self, problem: PressureProblem) -> PressureResult:
        def body(_, carry):
            v, omega, rho_star, p_sum = carry
            p = self.relaxation * problem.pressure(rho_star)
            v, omega = problem.apply_pressure(v, omega, p)
            return v, omega, problem.predicted_density(v, omega), p_sum + p

        omega0 = problem.body.omega_star
        carry = (problem.v_star, omega0, problem.predicted_density(problem.v_star, omega0),
                 jnp.zeros_like(problem.rho))
        v, omega, rho_star, p_sum = lax.fori_loop(0, self.iterations, body, carry)
        return PressureResult(v=v, omega=omega, p=p_sum, rho=rho_star,
                              iterations=jnp.asarray(self.iterations, jnp.int32))


def assert_runs_equal(a, b):
    (sa, oa), (sb, ob) = a, b
    for name in oa.recorded():
        want, got = np.asarray(getattr(oa, name)), np.asarray(getattr(ob, name))
        scale = max(1.0, float(np.max(np.abs(want)))) if want.dtype.kind == "f" else 0
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * scale, err_msg=name)
    for name in ("x", "v", "rho", "p"):
        np.testing.assert_allclose(getattr(sb.fluid, name), getattr(sa.fluid, name),
                                   rtol=1e-12, atol=1e-9, err_msg=name)


def test_solver_interface_is_abstract_and_hashable():
    with pytest.raises(TypeError):
        Solver()  # no solve: not a solver

    class NoSolve(Solver):
        pass

    with pytest.raises(TypeError):
        NoSolve()
    config = jaxsph.Config(dim=2, dx=0.05, dt=1e-3, solver=RelaxedSESPH(relaxation=0.5))
    assert config.solver == RelaxedSESPH(relaxation=0.5)  # kept as given, not looked up
    assert hash(config) == hash(dataclasses.replace(config))  # a jit static argument
    assert config.to_dict()["solver"] == {"name": "relaxed-sesph", "iterations": 10,
                                          "relaxation": 0.5}


def test_custom_solver_with_relaxation_one_is_iterative_sesph_on_the_waterwheel():
    """Through ``Config.solver``: with ω_r = 1 the outside solver repeats IterativeSESPH to
    round-off, wheel coupling included (the run turns the wheel by >1 rad/s)."""
    case = jaxsph.waterwheel(dim=2, dx=0.05, axle=[1.6, 0.6])
    reference = jaxsph.rollout(case, n_steps=200, checkpoint=False)
    custom = dataclasses.replace(
        case, config=dataclasses.replace(case.config, solver=RelaxedSESPH(iterations=10)))
    assert isinstance(custom.config.solver, RelaxedSESPH)
    run = jaxsph.rollout(custom, n_steps=200, checkpoint=False)
    assert np.max(np.abs(np.asarray(reference[1].wheel_angular_velocity))) > 1.0
    assert_runs_equal(reference, run)


def test_under_relaxed_solver_keeps_the_dam_break_incompressible():
    """Through the builder's ``solver=``: ω_r = 0.7 removes less error per iteration than
    IterativeSESPH (larger mean density error every step), but 10 iterations still keep
    it below the 1 % bound of the default solver; the run stays finite and in the tank."""
    relaxed = jaxsph.dambreak(dim=2, dx=0.05, solver=RelaxedSESPH(relaxation=0.7))
    plain = jaxsph.dambreak(dim=2, dx=0.05)
    _, obs = jaxsph.rollout(relaxed, n_steps=300, checkpoint=False)
    _, ref = jaxsph.rollout(plain, n_steps=300, checkpoint=False)
    assert np.all(np.asarray(obs.finite)) and np.all(np.asarray(obs.in_domain))
    err, err_ref = np.asarray(obs.density_error_mean), np.asarray(ref.density_error_mean)
    assert err.max() < 0.01, err.max()
    late = slice(50, None)  # once the column presses on the floor
    assert np.all(err[late] > err_ref[late])
    assert np.all(np.asarray(obs.iterations) == 10)
    # The column does collapse: the fluid gained kinetic energy.
    assert float(obs.kinetic_energy[-1]) > 0.1 * float(ref.kinetic_energy[-1])


def test_custom_solver_is_differentiable():
    """A fixed-iteration outside solver gets reverse mode through ``rollout`` for free."""
    case = jaxsph.dambreak(dim=2, dx=0.1, solver=RelaxedSESPH(iterations=4, relaxation=0.8))

    def energy(params):
        _, obs = jaxsph.rollout(case, params, n_steps=20)
        return obs.kinetic_energy[-1]

    # a base viscosity the central difference stays positive around (ν < 0 is refused)
    params = dataclasses.replace(case.params, viscosity=jnp.asarray(1e-3))
    g = jax.grad(energy)(params)
    assert np.isfinite(float(g.viscosity)) and float(g.viscosity) < 0  # viscosity brakes
    h = 1e-6
    fd = (energy(dataclasses.replace(params, viscosity=params.viscosity + h))
          - energy(dataclasses.replace(params, viscosity=params.viscosity - h))) / (2 * h)
    np.testing.assert_allclose(float(g.viscosity), float(fd), rtol=1e-4)


def test_case_without_wheel_carries_an_empty_body_that_never_moves(tmp_path):
    case = jaxsph.dambreak(dim=2, dx=0.1, chunk_length=10)
    body, wheel = case.state.wheel_body, case.state.wheel
    assert body.n_samples == 0 and body.samples.shape == (0, 2) and not rigid.has_body(case.state)
    assert float(wheel.angle) == 0.0 and float(wheel.angular_velocity) == 0.0
    assert rigid.moving_positions(case.state).shape == (0, 2)
    # A hand-built State without a wheel gets the same empty body (same pytree structure).
    bare = jaxsph.State(fluid=case.state.fluid, boundary=case.state.boundary,
                        time=case.state.time, step=case.state.step)
    assert (jax.tree_util.tree_structure(bare) == jax.tree_util.tree_structure(case.state))
    # Load torque and a stray ω on the empty body do nothing: no samples, no motion, and
    # the fluid does exactly what it does without them.
    final, obs = jaxsph.rollout(case, n_steps=30, checkpoint=False)
    spun = dataclasses.replace(case.state, wheel=rigid.WheelState(
        angle=jnp.asarray(0.0), angular_velocity=jnp.asarray(3.0)))
    loaded = dataclasses.replace(case.params, wheel_load=jnp.asarray(5.0))
    final2, obs2 = jaxsph.rollout(case, loaded, n_steps=30, state=spun, checkpoint=False)
    assert float(final2.wheel.angle) == 0.0 and float(final2.wheel.angular_velocity) == 3.0
    for name in ("wheel_torque", "wheel_force", "wheel_angle"):
        assert np.all(np.asarray(getattr(obs2, name)) == 0.0), name
    np.testing.assert_array_equal(final2.fluid.x, final.fluid.x)
    # Its trajectory file has no wheel at all (as before bodies were always present).
    out = tmp_path / "db.h5"
    jaxsph.simulate(case, t_end=20 * case.config.dt, out=out, progress=False)
    with h5py.File(out, "r") as f:
        assert "wheel" not in f["particles"] and "wheel" not in f["observables"]
        assert "wheel_state" not in f["restart"]
    traj = jaxsph.read_trajectory(out)
    assert not traj.has_wheel and "wheel_samples" not in traj.summary
    resumed = jaxsph.load_case(out)
    assert resumed.state.wheel_body.n_samples == 0 and resumed.neighbour_system.n_moving == 0
