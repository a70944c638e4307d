"""adjoint='custom' (gather transposes of the pressure loop's pair sums) equals JAX's own
reverse mode ('autodiff') to round-off, in float64, for both solvers and every clamp."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.core import adjoint, physics, solvers
from jaxsph.core.step import make_step
from jaxsph.scenes.numerics import Numerics


@dataclasses.dataclass(frozen=True)
class _Capture(solvers.IterativeSESPH):
    """Keeps the problem of an eager step (the test's way to get a real pair table)."""
    store: list = dataclasses.field(default_factory=list, compare=False, hash=False)

    def solve(self, problem):
        self.store.append(problem)
        return super().solve(problem)


def _problem(case, seed):
    """A real ``PressureProblem`` of ``case``'s first step, with v* perturbed so that some
    particles are compressed and some not, and (with a wheel) an arm t_w everywhere, so
    every term of the loop is active."""
    capture = _Capture()
    step = make_step(dataclasses.replace(case.config, solver=capture), case.neighbour_system)

    def first_problem(state, nbrs, params):
        step(state, nbrs, params)
        return capture.store.pop()  # returned from the same trace: concrete outside jit

    problem = jax.jit(first_problem)(case.state, case.neighbours, case.params)
    key_v, key_t = jax.random.split(jax.random.PRNGKey(seed))
    v = problem.v_star + 0.3 * jax.random.normal(key_v, problem.v_star.shape)
    body = problem.body
    if body.n_samples:
        body = dataclasses.replace(body, t_w=body.t_w + 0.05 * jax.random.normal(
            key_t, body.t_w.shape) * jnp.max(jnp.abs(problem.pairs.grad_sum)))
    return dataclasses.replace(problem, v_star=v, body=body)


@pytest.fixture(scope="module")
def problems():
    return {"wheel": _problem(jaxsph.waterwheel(dim=2, dx=0.1), 0),
            "no wheel": _problem(jaxsph.dambreak(dim=2, dx=0.1), 1)}


def _float_leaves(tree):
    return [a for a in jax.tree_util.tree_leaves(tree)
            if jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating)]


def test_rows_symmetric_and_weights_antisymmetric(problems):
    """The precondition of the custom transposes (``core.adjoint``), on real rows."""
    for problem in problems.values():
        jf, m = np.asarray(problem.pairs.jf), np.asarray(problem.pairs.m_grad_w_fluid)
        n = jf.shape[0]
        slot = {(i, j): k for i in range(n) for k, j in enumerate(jf[i]) if j < n}
        assert slot and all((j, i) in slot for (i, j) in slot)
        assert all(np.array_equal(m[i, k], -m[j, slot[(j, i)]]) for (i, j), k in slot.items())


# The clamp is elementwise and differentiated by JAX either way; it is varied because it
# sets which particles' pressures (and so which pair sums) carry a derivative.
# Two cases by default (each solver, each clamp family, with and without the wheel between
# them); the other four with `pytest -m heavy`.
_HEAVY = pytest.mark.heavy


@pytest.mark.parametrize("name, clamp, which", [
    ("sesph", "hard", "wheel"), pytest.param("sesph", "smooth", "wheel", marks=_HEAVY),
    pytest.param("sesph", "none", "wheel", marks=_HEAVY),
    pytest.param("sesph", "hard", "no wheel", marks=_HEAVY),
    pytest.param("basic", "hard", "wheel", marks=_HEAVY), ("basic", "smooth", "no wheel")])
def test_custom_adjoint_equals_autodiff(problems, name, clamp, which):
    problem = problems[which]
    n = problem.rho.shape[0]
    w = jax.random.normal(jax.random.PRNGKey(2), (n, 3))

    def loss(prob, adj):
        # the clamp and the adjoint reach the solver in the problem (from the Config)
        prob = dataclasses.replace(prob, adjoint=adj, pressure_clamp=clamp, clamp_width=1e-2)
        r = solvers.get_solver(name).solve(prob)
        return (jnp.sum(w[:, :2] * r.v) + jnp.sum(w[:, 2] * r.p) / prob.stiffness
                + jnp.sum(w[:, 2] * r.rho) / prob.rest_density + 10.0 * r.omega)

    tangent = jax.tree_util.tree_map(
        lambda a: (jnp.ones_like(a) if jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating)
                   else np.zeros(jnp.shape(a), jax.dtypes.float0)), problem)

    @jax.jit
    def both(prob):  # one compile: values, reverse and forward mode of both adjoints
        out = {}
        for adj in ("autodiff", "custom"):
            f = lambda q, a=adj: loss(q, a)  # noqa: E731
            out[adj] = (f(prob), jax.grad(f, allow_int=True)(prob),
                        jax.jvp(f, (prob,), (tangent,))[1])
        return out

    out = both(problem)
    assert float(out["custom"][0]) == float(out["autodiff"][0])
    pairs = list(zip(_float_leaves(out["autodiff"][1]), _float_leaves(out["custom"][1])))
    assert sum(float(jnp.max(jnp.abs(a))) > 0 for a, _ in pairs) >= 8  # not a vacuous check
    for a, c in pairs:
        scale = float(jnp.max(jnp.abs(a)))
        assert float(jnp.max(jnp.abs(a - c))) <= 1e-10 * max(scale, 1e-300), (scale,)
    # forward mode goes through the same maps (the linear solve's "solve")
    np.testing.assert_allclose(float(out["custom"][2]), float(out["autodiff"][2]), rtol=1e-10)


def test_custom_maps_match_physics(problems):
    """Same values as ``physics`` (the adjoint changes derivatives only)."""
    problem = problems["wheel"]
    pairs, v = problem.pairs, problem.v_star
    np.testing.assert_array_equal(adjoint.velocity_divergence_rate(pairs, v, problem.div_walls),
                                  physics.velocity_divergence_rate(pairs, v, problem.div_walls))
    for rule in ("akinci", "mirror"):
        np.testing.assert_array_equal(
            adjoint.pressure_acceleration(pairs, problem.rho, problem.rho, rule),
            physics.pressure_acceleration(pairs, problem.rho, problem.rho, rule))


@pytest.mark.heavy
def test_rollout_gradient_custom_equals_autodiff():
    """Reverse mode of a short waterwheel rollout w.r.t. all Params: custom = autodiff."""
    case = jaxsph.waterwheel(dim=2, dx=0.1)
    grads = {}
    for adj in ("autodiff", "custom"):
        c = dataclasses.replace(case, config=dataclasses.replace(case.config, adjoint=adj))

        def loss(p, c=c):
            _, obs = jaxsph.rollout(c, p, 3)
            return jnp.mean(obs.kinetic_energy) + jnp.sum(obs.wheel_torque)

        grads[adj] = jax.grad(loss)(case.params)
    for a, c in zip(_float_leaves(grads["autodiff"]), _float_leaves(grads["custom"])):
        np.testing.assert_allclose(np.asarray(c), np.asarray(a), rtol=1e-10, atol=0)


def test_bad_adjoint_is_refused():
    with pytest.raises(ValueError, match="adjoint='fast'"):
        jaxsph.Config(dim=2, dx=0.1, dt=1e-3, adjoint="fast")
    with pytest.raises(ValueError, match="autodiff"):
        Numerics(adjoint=None)


def test_adjoint_is_a_setting_of_the_config_and_its_files():
    """``adjoint`` reaches the pressure loop from the Config (one field, shared with
    Numerics), is written to the file only when not the default, and a file written when it
    was the solver's field still reads back."""
    config, _ = Numerics(adjoint="Custom").resolve(2, 0.1, 6.0, rest_density=1000.0)
    assert config.adjoint == "custom" and "adjoint" not in config.solver.to_dict()
    assert jaxsph.Config.from_dict(config.to_dict()) == config
    old = {**config.to_dict(), "solver": {"name": "sesph", "iterations": 10,
                                          "tolerance": None, "adjoint": "custom"}}
    del old["adjoint"]
    assert jaxsph.Config.from_dict(old) == config
    assert "adjoint" not in jaxsph.Config(dim=2, dx=0.1, dt=1e-3).to_dict()


def test_second_derivatives_raise_with_the_custom_adjoint(problems):
    """The custom transposes hold the pair weights M constant: right for first derivatives,
    wrong for a second derivative through M (in a rollout M depends on the positions, so on
    every parameter after the first step). That must fail loudly, not come out wrong."""
    problem = problems["no wheel"]

    def mean_p(scale, adj):  # M scaled by ``scale``: the loss depends on M
        pairs = dataclasses.replace(problem.pairs,
                                    m_grad_w_fluid=scale * problem.pairs.m_grad_w_fluid)
        solver = solvers.get_solver("sesph")
        return jnp.mean(solver.solve(dataclasses.replace(problem, pairs=pairs, adjoint=adj)).p)

    one = jnp.asarray(1.0)
    assert np.isfinite(float(jax.grad(jax.grad(lambda q: mean_p(q, "autodiff")))(one)))
    np.testing.assert_allclose(float(jax.grad(lambda q: mean_p(q, "custom"))(one)),
                               float(jax.grad(lambda q: mean_p(q, "autodiff"))(one)), rtol=1e-10)
    with pytest.raises(ValueError, match="second derivatives"):
        jax.grad(jax.grad(lambda q: mean_p(q, "custom")))(one)
