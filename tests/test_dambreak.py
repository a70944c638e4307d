"""Dam break: surge front vs Martin & Moyce (1952), solver behaviour, determinism, 3D."""
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph


def front_history(case, t_end, chunk=25):
    a = case.geometry["column_width"]
    scale = math.sqrt(2 * 9.81 / a)
    state, T, Z = case.state, [0.0], [1.0]
    while T[-1] < t_end * scale:
        state, obs = jaxsph.rollout(case, n_steps=chunk, state=state)
        assert bool(np.all(np.asarray(obs.finite)))
        T.append(float(state.time) * scale)
        Z.append(jaxsph.surge_front(state.fluid.x, case.config.dx) / a)
    return np.array(T), np.array(Z), obs


def test_surge_front_against_martin_moyce(martin_moyce_path):
    """2D, dx = a/50 (5 000 particles), inviscid water (ν = 1e-6), T ≤ 2.5.

    Measured (README): the front leads the experiment by at most ≈ 21 % (T ≈ 1.2) and by
    12 % at T = 2.5, unchanged at dx = a/100 — the lag of the 1952 data behind inviscid
    solutions is the known gate-release/contact-line effect. After T ≈ 1.4 the front speed
    agrees with the experiment.
    """
    ref = np.loadtxt(martin_moyce_path, delimiter=",", comments="#", skiprows=3)
    case = jaxsph.dambreak(dim=2, dx=0.02)
    T, Z, _ = front_history(case, 2.6 / math.sqrt(2 * 9.81))
    sel = ref[:, 0] <= 2.5
    z_sim = np.interp(ref[sel, 0], T, Z)
    rel = (z_sim - ref[sel, 1]) / ref[sel, 1]
    assert np.all(rel > -0.03), f"front behind the experiment: {rel}"
    assert np.all(rel < 0.25), f"front too far ahead: max {rel.max():.1%}"
    # Front speed dZ/dT after the release phase (1.43 ≤ T ≤ 2.51) within 10 %.
    i0, i1 = np.searchsorted(ref[:, 0], 1.43), np.searchsorted(ref[:, 0], 2.51)
    speed_ref = (ref[i1, 1] - ref[i0, 1]) / (ref[i1, 0] - ref[i0, 0])
    zs = np.interp([ref[i0, 0], ref[i1, 0]], T, Z)
    speed_sim = (zs[1] - zs[0]) / (ref[i1, 0] - ref[i0, 0])
    assert abs(speed_sim / speed_ref - 1) < 0.1, (speed_sim, speed_ref)


def test_density_error_decreases_with_iterations():
    errors = []
    # mean density error over 80 steps: 1 → 3 → 10 iterations 0.43 % → 0.15 % → 0.039 %
    # (30: 0.010 %, the same trend; left out for CI time)
    for it in (1, 3, 10):
        case = jaxsph.dambreak(dim=2, dx=0.05, iterations=it)
        _, obs = jaxsph.rollout(case, n_steps=80)
        errors.append(float(np.mean(np.asarray(obs.density_error_mean))))
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 0.2 * errors[0]


def test_two_identical_runs_are_bit_identical():
    a = jaxsph.rollout(jaxsph.dambreak(dim=2, dx=0.05), n_steps=60)
    b = jaxsph.rollout(jaxsph.dambreak(dim=2, dx=0.05), n_steps=60)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        assert np.array_equal(np.asarray(x), np.asarray(y))


def test_basic_solver_runs_and_is_more_compressible():
    basic = jaxsph.dambreak(dim=2, dx=0.05, solver="basic")
    _, obs_b = jaxsph.rollout(basic, n_steps=int(0.15 / basic.config.dt))
    sesph = jaxsph.dambreak(dim=2, dx=0.05)
    _, obs_s = jaxsph.rollout(sesph, n_steps=int(0.15 / sesph.config.dt))
    assert bool(np.all(np.asarray(obs_b.finite)))
    assert float(np.max(obs_b.density_error_mean)) < 0.05
    assert float(np.max(obs_s.density_error_mean)) < float(np.max(obs_b.density_error_mean))


# float32 is the heavy twin (47 s): the same physics in float64 runs by default
@pytest.mark.parametrize("dtype", [pytest.param(jnp.float32, marks=pytest.mark.heavy),
                                   jnp.float64])
def test_dambreak_3d_flows_and_stays_incompressible(dtype):
    case = jaxsph.dambreak(dim=3, dx=1 / 8, dtype=dtype)
    assert case.state.fluid.x.dtype == dtype
    n = int(0.25 / case.config.dt)
    state, obs = jaxsph.rollout(case, n_steps=n)
    assert bool(np.all(np.asarray(obs.finite)))
    assert float(np.max(obs.density_error_mean)) < 0.01
    front = jaxsph.surge_front(state.fluid.x, case.config.dx)
    assert front > 1.2  # the column collapses forward
    z = np.asarray(state.fluid.x)[:, 2]
    assert z.min() > 0 and z.max() < case.geometry["tank_upper"][2]


@pytest.mark.heavy  # 28 s: an option (Solver(tolerance=...)), not the default fixed loop
def test_tolerance_mode_stops_early_and_is_forward_only():
    case = jaxsph.dambreak(dim=2, dx=0.05, iterations=40, tolerance=1e-3)
    _, obs = jaxsph.rollout(case, n_steps=40)
    its = np.asarray(obs.iterations)
    assert its.min() >= 1 and its.max() <= 40 and its.mean() < 40
    assert float(np.mean(obs.density_error_mean[its < 40])) <= 1e-3 + 1e-12

    def loss(params):
        return jaxsph.rollout(case, params, n_steps=3)[1].kinetic_energy[-1]

    primal, tangent = jax.jvp(loss, (case.params,), (jax.tree_util.tree_map(jnp.ones_like, case.params),))
    assert np.isfinite(float(tangent))
    with pytest.raises(ValueError, match="[Rr]everse-mode"):
        jax.grad(loss)(case.params)
