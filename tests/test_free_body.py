"""The free rigid body's time step (``core.free_body``): what it conserves without force
and torque, the exact response to constant ones, a symmetric top's precession and the
intermediate-axis instability (float64)."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsph.core.free_body import (FreeBodyState, angular_velocity, kinetic_energy,
                                   quaternion_matrix, step)

INERTIA = (1.0, 2.0, 3.0)


def tumble(state, inertia, n, dt, force=(0.0, 0.0, 0.0), torque=(0.0, 0.0, 0.0), mass=2.0):
    """(final state, per-step kinetic energies and world angular momenta)."""
    def body(s, _):
        s = step(s, mass, jnp.asarray(inertia), jnp.asarray(force), jnp.asarray(torque), dt)
        return s, (kinetic_energy(s, mass, jnp.asarray(inertia)), s.angular_momentum,
                   quaternion_matrix(s.orientation).T @ s.angular_momentum)
    return jax.lax.scan(body, state, None, length=n)


def start(pi_body, q=(0.9, 0.1, -0.3, 0.3)):
    q = jnp.asarray(q) / jnp.linalg.norm(jnp.asarray(q))
    return FreeBodyState(position=jnp.zeros(3), velocity=jnp.array([0.1, 0.0, -0.2]),
                         orientation=q,
                         angular_momentum=quaternion_matrix(q) @ jnp.asarray(pi_body))


def test_torque_free_tumbling_keeps_momenta_exactly_and_energy_without_drift():
    assert jax.config.jax_enable_x64  # (tests/conftest.py: float64)
    s0 = start([0.7, -1.1, 2.3])
    final, (energy, L, _) = tumble(s0, INERTIA, 20_000, 0.01)
    # (20 000 steps of round-off: ~1e-12 of |L|)
    np.testing.assert_allclose(L, np.broadcast_to(s0.angular_momentum, L.shape),
                               rtol=0, atol=1e-11)
    np.testing.assert_allclose(final.velocity, s0.velocity, rtol=0, atol=0)
    e0 = float(kinetic_energy(s0, 2.0, jnp.asarray(INERTIA)))
    spread = (np.max(energy) - np.min(energy)) / e0
    drift = abs(np.mean(energy[-2000:]) - np.mean(energy[:2000])) / e0
    assert spread < 2e-3 and drift < 1e-4, (spread, drift)
    assert abs(float(jnp.linalg.norm(final.orientation)) - 1) < 1e-13
    # halving dt cuts the energy's oscillation by 4 (second order)
    _, (fine, _, _) = tumble(s0, INERTIA, 40_000, 0.005)
    ratio = spread / ((np.max(fine) - np.min(fine)) / e0)
    assert 3.5 < ratio < 4.5, ratio


def test_constant_force_and_torque_give_the_exact_momenta():
    assert jax.config.jax_enable_x64  # (tests/conftest.py: float64)
    s0 = start([0.0, 0.0, 0.5])
    F, tau, n, dt = (0.0, -19.62, 0.0), (0.1, 0.0, -0.3), 500, 0.002
    final, _ = tumble(s0, INERTIA, n, dt, force=F, torque=tau)
    t = n * dt
    np.testing.assert_allclose(final.velocity, s0.velocity + np.array(F) * t / 2.0,
                               atol=1e-12)
    np.testing.assert_allclose(final.angular_momentum,
                               s0.angular_momentum + np.array(tau) * t, atol=1e-12)
    # x by symplectic Euler: x0 + v0 t + a t (t + dt)/2
    a = np.array(F) / 2.0
    np.testing.assert_allclose(final.position, s0.velocity * t + 0.5 * a * t * (t + dt),
                               atol=1e-12)


def test_a_symmetric_top_precesses_at_the_rate_of_euler_s_equations():
    """I₁ = I₂: the body-frame momentum turns about e₃ at λ = (I₃ − I₁) ω₃ / I₁."""
    assert jax.config.jax_enable_x64  # (tests/conftest.py: float64)
    inertia = (1.0, 1.0, 2.5)
    pi0 = jnp.array([0.6, 0.0, 2.0])
    omega3 = 2.0 / 2.5
    rate = (2.5 - 1.0) * omega3 / 1.0
    errors = []
    for dt in (0.01, 0.005):  # 10 s: the momentum turns by λt = 12 rad
        n = int(round(10.0 / dt))
        final, _ = tumble(start(pi0), inertia, n, dt)
        pi = quaternion_matrix(final.orientation).T @ final.angular_momentum
        got = math.atan2(float(pi[1]), float(pi[0]))
        errors.append(abs(math.remainder(got - rate * n * dt, 2 * math.pi)))
        assert float(jnp.linalg.norm(pi)) == pytest.approx(math.hypot(0.6, 2.0), abs=1e-12)
        assert float(pi[2]) == pytest.approx(2.0, abs=1e-5)  # the splitting's O(dt²)
    assert errors[0] < 1e-3 and 3.5 < errors[0] / errors[1] < 4.5, errors  # 2nd order


def test_rotation_about_the_intermediate_axis_is_unstable_and_the_others_are_not():
    """The tennis-racket theorem: a spin about the axis of the middle moment flips; about
    the smallest and largest it only wobbles."""
    assert jax.config.jax_enable_x64  # (tests/conftest.py: float64)
    flips = {}
    for axis in range(3):
        pi = np.full(3, 1e-3)
        pi[axis] = 1.0
        _, (_, _, body) = tumble(start(pi, q=(1, 0, 0, 0)), INERTIA, 4000, 0.01)
        flips[axis] = bool(np.any(np.sign(body[:, axis]) != 1))
    assert flips == {0: False, 1: True, 2: False}, flips


def test_the_2d_body_turns_at_l_over_i():
    assert jax.config.jax_enable_x64  # (tests/conftest.py: float64)
    s = FreeBodyState(position=jnp.zeros(2), velocity=jnp.zeros(2),
                      orientation=jnp.asarray(0.0), angular_momentum=jnp.asarray(0.0))
    for _ in range(100):
        s = step(s, 3.0, 0.5, jnp.array([0.0, -29.43]), 0.25, 0.01)
    assert float(s.angular_momentum) == pytest.approx(0.25, abs=1e-12)
    assert float(angular_velocity(s, 0.5)) == pytest.approx(0.5)
    # θ by symplectic Euler from the kicked ω: Σ_k dt·(k·dt·τ/I)
    assert float(s.orientation) == pytest.approx(0.01 * 0.5 * 0.01 * 5050, rel=1e-12)
    assert float(s.velocity[1]) == pytest.approx(-9.81, rel=1e-12)
