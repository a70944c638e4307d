"""Gradient tools for chaotic impacts: the smooth pressure clamp, the forward-mode
sensitivity diagnostic (and fit's horizon warning), truncated-horizon gradients."""
import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import once_for_all_workers
from jaxsph.core import physics
from jaxsph.scenes.numerics import Numerics

K, RHO0 = 1e5, 1000.0


def smooth(case, width=1e-3):
    return dataclasses.replace(case, config=dataclasses.replace(
        case.config, pressure_clamp="smooth", pressure_clamp_width=width))


# --- smooth clamp -------------------------------------------------------------------------

def test_smooth_clamp_is_c1_and_tends_to_the_hard_one():
    eps = 1e-3
    rho = RHO0 * (1 + np.linspace(-5 * eps, 5 * eps, 2000))
    d = lambda clamp, w=eps: np.asarray(jax.vmap(jax.grad(  # noqa: E731
        lambda r: physics.state_equation(r, K, RHO0, clamp, w)))(jnp.asarray(rho)))
    step = np.max(np.abs(np.diff(d("smooth"))))
    jump = np.max(np.abs(np.diff(d("hard"))))
    # dp/dρ of the smooth clamp changes by ~(k/ρ0)·Δe/(4ε) per grid step; the hard one jumps by k/ρ0
    assert step < 0.01 * K / RHO0 and jump == pytest.approx(K / RHO0)
    p = np.asarray(physics.state_equation(jnp.asarray(rho), K, RHO0, "smooth", eps))
    hard = np.asarray(physics.state_equation(jnp.asarray(rho), K, RHO0))
    assert np.all(p > 0) and np.max(np.abs(p - hard)) <= K * eps * math.log(2) * (1 + 1e-12)
    gaps = [np.max(np.abs(np.asarray(physics.state_equation(jnp.asarray(rho), K, RHO0,
                                                            "smooth", w)) - hard))
            for w in (1e-3, 1e-5, 1e-7)]
    assert gaps[2] < 1e-3 * gaps[0] and gaps[2] <= K * 1e-7 * math.log(2)


def test_no_clamp_is_the_linear_state_equation_with_tension():
    rho = jnp.asarray(RHO0 * np.array([0.99, 1.0, 1.02]))
    p = np.asarray(physics.state_equation(rho, K, RHO0, "none"))
    np.testing.assert_allclose(p, K * np.array([-0.01, 0.0, 0.02]), rtol=1e-6, atol=1e-9 * K)
    with pytest.raises(ValueError, match="'none'"):
        physics.state_equation(rho, K, RHO0, "negative")


def test_pressure_clamp_setting_reaches_config_step_and_files():
    config, _ = Numerics(pressure_clamp="Smooth", pressure_clamp_width=2e-3).resolve(
        2, 0.1, 6.0, rest_density=1000.0)
    assert config.pressure_clamp == "smooth" and config.pressure_clamp_width == 2e-3
    again = jaxsph.Config.from_dict(config.to_dict())
    assert again == config and again.solver == config.solver
    hard = jaxsph.Config(dim=2, dx=0.1, dt=1e-3)
    assert "pressure_clamp" not in hard.to_dict()  # files of hard-clamp runs stay as they were
    assert Numerics.from_config(config).pressure_clamp == "smooth"
    with pytest.raises(ValueError, match="pressure_clamp='soft'.*hard.*smooth"):
        jaxsph.Config(dim=2, dx=0.1, dt=1e-3, pressure_clamp="soft")
    with pytest.raises(ValueError, match="pressure_clamp_width=0.0 must be"):
        Numerics(pressure_clamp="smooth", pressure_clamp_width=0.0)


@pytest.fixture(scope="module")
def tank():
    return jaxsph.dambreak(dim=2, dx=0.1, viscosity=1e-3, dtype=jnp.float64)


def test_smooth_clamp_changes_the_flow_a_little_and_tends_to_hard(tank):
    _, hard = jaxsph.rollout(tank, n_steps=40, checkpoint=False)
    _, soft = jaxsph.rollout(smooth(tank), n_steps=40, checkpoint=False)
    _, tiny = jaxsph.rollout(smooth(tank, 1e-9), n_steps=40, checkpoint=False)
    ke = [np.asarray(o.kinetic_energy) for o in (hard, soft, tiny)]
    assert not np.array_equal(ke[0], ke[1])
    assert np.max(np.abs(ke[1] - ke[0])) < 0.05 * np.max(ke[0])
    assert np.max(np.abs(ke[2] - ke[0])) < 1e-4 * np.max(ke[0])


def test_smooth_clamp_ad_matches_fd_at_relative_step_1e4(tank):
    case = smooth(tank)

    def loss(k):
        _, o = jaxsph.rollout(case, dataclasses.replace(case.params, stiffness=k), 40,
                              checkpoint=False)
        return jnp.mean(o.kinetic_energy[-10:])

    k0 = case.params.stiffness
    ad = float(jax.jvp(loss, (k0,), (jnp.ones_like(k0),))[1])
    h = 1e-4 * k0
    fd = float((loss(k0 + h) - loss(k0 - h)) / (2 * h))
    assert ad != 0 and fd == pytest.approx(ad, rel=1e-3)


# --- sensitivity ----------------------------------------------------------------------------

def wheel_case():
    return jaxsph.waterwheel(dim=2, dx=0.1, viscosity=1e-3, dtype=jnp.float64)


def _wheel_sensitivity(folder, n):
    import pickle

    # growth alone: these tests are about the growth horizon (the secant check has its own)
    s = jaxsph.sensitivity(wheel_case(), n_steps=n, wrt="viscosity", growth_factor=100.0,
                           secant_steps=())
    (folder / "s.pickle").write_bytes(pickle.dumps(s))


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """Coarse 2D waterwheel (200 fluid particles, float64) past the impact, and its
    sensitivity, computed once for both xdist workers (its tests often land on both: ~6 s)."""
    import pickle

    n = 150
    folder = once_for_all_workers(tmp_path_factory, "gradient_tools_wheel",
                                  lambda f: _wheel_sensitivity(f, n))
    return wheel_case(), n, pickle.loads((folder / "s.pickle").read_bytes())


def test_sensitivity_growth_rate_and_horizon_past_the_impact(wheel):
    case, n, s = wheel
    norm, ref = s.norm["viscosity"], s.reference_step
    assert 20 < ref < n - 40  # the surge turns the wheel inside the run
    assert np.any(s.wheel_angular_velocity["viscosity"][ref:] > 0)
    h = s.horizon["viscosity"]
    assert h is not None and 0 < h < n - ref
    assert norm[ref + h] >= 100 * norm[ref] > 0 and np.all(norm[ref:ref + h] < 100 * norm[ref])
    rate = s.growth_rate["viscosity"][ref:ref + h]
    # ~e-fold per few steps after the impact: the mean rate explains the growth it measured
    assert np.nanmean(rate) > 0 and s.trusted_steps == ref + 1 + h
    assert np.nanmean(rate) * h * case.config.dt == pytest.approx(
        math.log(norm[ref + h] / norm[ref]), rel=0.5)


@pytest.mark.heavy  # 33 s: fit's own check; the warning text it prints is
# horizon_warning's, checked by default in test_sensitivity_flags_the_issue_s_rough_window_at_nu_0_01
def test_fit_warns_past_the_trustworthy_horizon(wheel):
    case, n, s = wheel
    omega = s.wheel_omega[-10:]
    with pytest.warns(RuntimeWarning, match=r"past the trustworthy window: .*viscosity"):
        r = jaxsph.fit(case, {"wheel_angular_velocity": omega}, n, names=("viscosity",),
                       iterations=1, progress=False, check_horizon=True)
    assert r.sensitivity is not None and r.sensitivity.horizon["viscosity"] is not None
    from jaxsph.run.sensitivity import horizon_warning
    inside = s.reference_step + 6  # ends inside the horizon: no warning text
    assert horizon_warning(case, case.params, inside, 5, ("viscosity",))[1] is None


# --- roughness: the secant check and the loss check ---------------------------------------

def test_sensitivity_matches_finite_differences_of_the_state(tank):
    # 8 steps as in the loss check below: the same compiled tangent scan and rollout (the
    # loss is applied outside them), so the two tests in one worker compile them once
    n, nu = 8, tank.params.viscosity
    s = jaxsph.sensitivity(tank, n_steps=n, wrt=("viscosity",), window=2)
    h = 1e-5 * nu
    up = jaxsph.rollout(tank, dataclasses.replace(tank.params, viscosity=nu + h), n,
                        checkpoint=False)[0]
    down = jaxsph.rollout(tank, dataclasses.replace(tank.params, viscosity=nu - h), n,
                          checkpoint=False)[0]
    dx = np.asarray((up.fluid.x - down.fluid.x) / (2 * h)) * float(nu)
    dv = np.asarray((up.fluid.v - down.fluid.v) / (2 * h)) * float(nu)
    rms = lambda a: math.sqrt(np.mean(np.sum(a * a, -1)))  # noqa: E731
    assert s.fluid_position["viscosity"][-1] == pytest.approx(rms(dx), rel=1e-4)
    assert s.fluid_velocity["viscosity"][-1] == pytest.approx(rms(dv), rel=1e-4)
    assert s.reference_step == 0 and np.all(s.wheel_angle["viscosity"] == 0)
    assert np.isnan(s.growth_rate["viscosity"][:2]).all()
    # after step 1 the velocity tangent is still 0 (ν acts on v = 0): from step 2 on it is finite
    assert np.isfinite(s.growth_rate["viscosity"][3:]).all()
    with pytest.raises(ValueError, match="wrt 'viscosty' is not a Params field"):
        jaxsph.sensitivity(tank, n_steps=2, wrt="viscosty")


def test_sensitivity_loss_check_is_the_loss_s_tangent_and_its_secants(tank):
    """loss= gives p·∂L/∂p by forward mode and the central secants of the runs at p(1 ± h):
    both equal what rollout gives for them, and a smooth loss is trusted."""
    n, nu = 8, tank.params.viscosity
    loss = lambda obs: jnp.mean(obs.kinetic_energy[-3:])  # noqa: E731
    s = jaxsph.sensitivity(tank, n_steps=n, wrt=("viscosity",), loss=loss, window=2)

    def run(v):
        return loss(jaxsph.rollout(tank, dataclasses.replace(tank.params, viscosity=v), n,
                                   checkpoint=False)[1])

    ad = float(jax.jvp(run, (nu,), (nu,))[1])  # relative tangent: p ∂L/∂p
    assert s.loss_value == pytest.approx(float(run(nu)), rel=1e-12)
    assert s.loss_gradient["viscosity"] == pytest.approx(ad, rel=1e-7)
    for h, sec in zip(s.secant_steps, s.loss_secants["viscosity"]):
        fd = float((run(nu * (1 + h)) - run(nu * (1 - h))) / (2 * h))
        assert sec == pytest.approx(fd, rel=1e-6)  # vmapped and single runs round differently
    assert s.secant_steps == (1e-2, 1e-3, 1e-4) and s.loss_trusted is True
    assert np.all(s.loss_secant_error["viscosity"] < 1e-2)
    err = s.secant_error["viscosity"]
    assert err.shape == (3, n) and np.nanmax(err) < 0.1 and s.rough_step["viscosity"] is None
    text = repr(s)
    assert "loss_trusted: True" in text and "secant check at h = 0.01, 0.001, 0.0001" in text
    with pytest.raises(ValueError, match=r"secant_steps contains 0.7"):
        jaxsph.sensitivity(tank, n_steps=2, secant_steps=(0.7,))
    with pytest.raises(ValueError, match="loss=3 must be a function"):
        jaxsph.sensitivity(tank, n_steps=2, loss=3)
    with pytest.raises(ValueError, match=r"loss returned loss of shape \(8,\)"):
        jaxsph.sensitivity(tank, n_steps=n, wrt="viscosity", window=2,
                           loss=lambda obs: obs.kinetic_energy)


def test_sensitivity_flags_the_issue_s_rough_window_at_nu_0_01():
    """The issue's case: coarse 2D waterwheel (dx 0.05, float64), ν = 0.01, the impact at
    step 143. Mean ω over the 20 steps after it: AD −2.85 (−3.62 before the wheel's ghost
    velocity took the body's field), FD +333 / −121 / +181 at 1e-2…1e-4, once called
    trusted — now not; over 10 steps AD 100.8 and FD within 5.5 % at 1e-4: trusted."""
    case = jaxsph.waterwheel(dim=2, dx=0.05, dtype=jnp.float64)
    p = dataclasses.replace(case.params, viscosity=jnp.asarray(0.01))
    from jaxsph.run.sensitivity import DEFAULT_SECANT_STEPS, horizon_warning
    loss20 = lambda obs: obs.wheel_angular_velocity[-20:].mean()  # noqa: E731
    s, text = horizon_warning(case, p, 163, 20, ("viscosity",), loss=loss20,
                              secant_steps=DEFAULT_SECANT_STEPS)
    assert s.reference_step == 143 and s.horizon["viscosity"] is None  # growth: no warning
    assert s.loss_gradient["viscosity"] / 0.01 == pytest.approx(-2.85, rel=1e-2)
    np.testing.assert_allclose(np.asarray(s.loss_secants["viscosity"]) / 0.01,
                               [333, -121, 181], rtol=1e-2)
    assert s.loss_trusted is False
    assert text is not None and "does not predict its change over a relative step of 0.0001" in text
    assert "viscosity: p·∂L/∂p = -0.0285, secant 1.81 (off by 65)" in text
    assert "6 steps past the trustworthy window" in text  # the rough step, 157
    s10 = jaxsph.sensitivity(case, p, 153, wrt="viscosity",
                             loss=lambda obs: obs.wheel_angular_velocity[-10:].mean())
    assert s10.loss_gradient["viscosity"] / 0.01 == pytest.approx(100.8, rel=1e-2)
    assert s10.loss_secant_error["viscosity"][-1] < 0.1 and s10.loss_trusted is True


def test_ensemble_gradient_of_a_smooth_loss_agrees_with_its_secant(tank):
    """Where the loss is smooth both estimators and the ensemble secant agree; the API's
    refusals name the bad value."""
    n = 8
    loss = lambda obs: jnp.mean(obs.kinetic_energy[-3:])  # noqa: E731
    g = jaxsph.ensemble_gradient(tank, loss, n_steps=n, members=8, spread=1e-3, check=True,
                                 check_step=1e-3)
    nu = float(tank.params.viscosity)
    _, obs = jaxsph.rollout(tank, n_steps=n, checkpoint=False)
    ad = float(jax.jvp(lambda v: loss(jaxsph.rollout(
        tank, dataclasses.replace(tank.params, viscosity=v), n, checkpoint=False)[1]),
        (tank.params.viscosity,), (jnp.ones_like(tank.params.viscosity),))[1])
    assert g.value == pytest.approx(float(loss(obs)), rel=1e-3)
    assert g.first_order["viscosity"] == pytest.approx(ad, rel=1e-3)
    assert g.secant["viscosity"] == pytest.approx(ad, rel=1e-3)
    assert g.agree["viscosity"] and 0 < g.weight["viscosity"] <= 1
    # the smoothed loss's slope differs from L' by O(σ²) (curvature), not by noise
    assert g.zeroth_order["viscosity"] == pytest.approx(ad, rel=1e-4)
    assert g.gradient["viscosity"] == pytest.approx(ad, rel=1e-2)
    assert g.member_values.shape == (8,) and g.member_gradients["viscosity"].shape == (8,)
    assert "EnsembleGradient: 8 members" in repr(g) and nu > 0
    for kwargs, match in (({"members": 5}, "members=5: give an even number"),
                          ({"spread": 0.7}, "spread=0.7 is a relative spread"),
                          ({"wrt": "viscosty"}, "wrt 'viscosty' is not a Params field"),
                          ({"jitter": -1.0}, "jitter=-1.0 must be")):
        with pytest.raises(ValueError, match=match):
            jaxsph.ensemble_gradient(tank, loss, n_steps=2, **kwargs)
    with pytest.raises(ValueError, match="loss=None must be a function"):
        jaxsph.ensemble_gradient(tank, None, n_steps=2)


# --- truncated horizon ----------------------------------------------------------------------

@pytest.mark.heavy  # the forward-mode twin of the reverse-mode horizon tests above
def test_gradient_horizon_reverse_mode_matches_forward_mode(tank):
    nu, n, k = tank.params.viscosity, 12, 5

    def ke(v):
        _, o = jaxsph.rollout(tank, dataclasses.replace(tank.params, viscosity=v), n,
                              gradient_horizon=k)
        return jnp.sum(o.kinetic_energy)

    fwd = jax.jvp(ke, (nu,), (jnp.ones_like(nu),))[1]
    assert float(jax.grad(ke)(nu)) == pytest.approx(float(fwd), rel=1e-9)


def test_gradient_horizon_is_exact_for_long_horizons_and_bounded_past_the_impact(wheel):
    case, n, s = wheel
    nu = case.params.viscosity

    def omega(v, horizon):
        _, o = jaxsph.rollout(case, dataclasses.replace(case.params, viscosity=v), n,
                              checkpoint=False, gradient_horizon=horizon)
        return o.wheel_angular_velocity

    tangent = lambda horizon: jax.jvp(lambda v: omega(v, horizon), (nu,),  # noqa: E731
                                      (jnp.ones_like(nu),))
    full_value, full = tangent(None)
    _, same = tangent(n)
    np.testing.assert_array_equal(same, full)  # K ≥ n_steps: the exact derivative
    k = 10
    value, cut = tangent(k)
    np.testing.assert_array_equal(value, full_value)  # values unchanged bit for bit
    np.testing.assert_array_equal(cut[:k], full[:k])  # the first block is exact
    late = slice(s.reference_step + 40, None)
    assert np.max(np.abs(full[late])) > 1e3 * np.max(np.abs(cut[late])) > 0
    with pytest.raises(ValueError, match="gradient_horizon=0 must be a whole number"):
        jaxsph.rollout(case, n_steps=3, gradient_horizon=0)
