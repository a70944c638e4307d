"""rollout is differentiable: AD (reverse and forward) vs central finite differences, float64."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph


@pytest.fixture(scope="module")
def case():
    return jaxsph.dambreak(dim=2, dx=0.1, viscosity=1e-3)


def loss_fn(case, solver_case=None):
    c = solver_case or case

    def loss(params):
        _, obs = jaxsph.rollout(c, params, n_steps=30)
        return jnp.mean(obs.kinetic_energy[-10:])

    return loss


def central_difference(f, params, name, rel=1e-5):
    p0 = getattr(params, name)
    h = rel * float(p0)
    up = f(dataclasses.replace(params, **{name: p0 + h}))
    down = f(dataclasses.replace(params, **{name: p0 - h}))
    return float((up - down) / (2 * h))


@pytest.mark.parametrize("solver", ["sesph", "basic"])
def test_grad_matches_finite_differences(case, solver):
    c = case if solver == "sesph" else jaxsph.dambreak(dim=2, dx=0.1, viscosity=1e-3, solver="basic")
    loss = loss_fn(c)
    grads = jax.grad(loss)(c.params)
    for name in ("viscosity", "stiffness"):
        # rel=1e-6: the hard clamp's kink (a particle crossing ρ0) lies within ±1e-5·k of
        # the default trajectory with the basic solver (FD at 1e-5: 0.5 % off, at 1e-6 and
        # 1e-7: equal to AD to 1e-9).
        fd = central_difference(loss, c.params, name, rel=1e-6)
        ad = float(getattr(grads, name))
        assert np.isfinite(ad) and ad != 0.0
        assert abs(ad - fd) <= 1e-4 * abs(fd), (name, ad, fd)


def test_forward_mode_matches_reverse(case):
    loss = loss_fn(case)
    grads = jax.grad(loss)(case.params)
    tangent = jax.tree_util.tree_map(jnp.zeros_like, case.params)
    tangent = dataclasses.replace(tangent, viscosity=jnp.asarray(1.0))
    _, jvp = jax.jvp(loss, (case.params,), (tangent,))
    np.testing.assert_allclose(float(jvp), float(grads.viscosity), rtol=1e-8)


def test_rollout_jits_and_vmaps_over_params(case):
    nus = jnp.array([1e-4, 1e-3, 1e-2])
    batch = dataclasses.replace(case.params, viscosity=nus)
    axes = dataclasses.replace(jax.tree_util.tree_map(lambda _: None, case.params), viscosity=0)

    def final_ke(p):
        return jaxsph.rollout(case, p, n_steps=10)[1].kinetic_energy[-1]

    ke = jax.jit(jax.vmap(final_ke, in_axes=(axes,)))(batch)
    single = [float(final_ke(dataclasses.replace(case.params, viscosity=nu))) for nu in nus]
    np.testing.assert_allclose(np.asarray(ke), single, rtol=1e-10)
