"""Wheel design gradients (``jaxsph.wheel_design``): the traced wheel is the builder's wheel,
its inertia follows the geometry, AD equals central finite differences for pitch, paddle
length and axle height over the first impact steps, and bad designs are refused by name."""
import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.core.kernels import get_kernel
from jaxsph.scenes import geometry
from jaxsph.scenes.wheel_design import paddle_wheel_body

N = 20  # steps per rollout: three before the loss reach the surge's first contact (step ~62)


@pytest.fixture(scope="module")
def wheel():
    """Coarse 2D waterwheel (200 fluid particles, float64, load 5 N·m/m), and its state and
    list 60 steps in: the surge touches the wheel two steps later."""
    case = jaxsph.waterwheel(dim=2, dx=0.1, viscosity=1e-3, wheel_load=5.0, dtype=jnp.float64)
    state, nbrs = case.state, case.neighbours
    for _ in range(3):  # the same compiled N-step rollout as the loss's forward runs
        state, _, nbrs = jaxsph.rollout(case, n_steps=N, state=state, neighbours=nbrs,
                                        checkpoint=False, return_neighbours=True)
    return case, dataclasses.replace(case, state=state, neighbours=nbrs)


def test_design_at_the_case_values_is_the_builders_wheel(wheel):
    case, _ = wheel
    same = jaxsph.wheel_design(case)
    for a, b in ((same.state.wheel_body.samples, case.state.wheel_body.samples),
                 (same.state.wheel_body.volume, case.state.wheel_body.volume),
                 (same.state.wheel_body.axle, case.state.wheel_body.axle)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
    assert float(same.params.wheel_inertia) == pytest.approx(float(case.params.wheel_inertia),
                                                             rel=1e-14)
    # 3D: the cross-section repeated over z, volumes as geometry.akinci_volumes
    dx, kernel = 0.05, get_kernel("cubic")
    body = jax.jit(lambda length: paddle_wheel_body(
        3, dx, kernel, 2 * dx, paddles=4, hub_radius=0.1, paddle_thickness=0.1, n_length=4,
        paddle_length=length, pitch=0.0, axle=[1.0, 0.5, 0.2], width=0.15))(0.2)
    ref = geometry.paddle_wheel_samples(3, dx, 4, 0.1, 0.2, 0.1, width=0.15, phase=-math.pi / 2)
    np.testing.assert_allclose(np.asarray(body.samples), ref, atol=1e-14)
    np.testing.assert_allclose(np.asarray(body.volume),
                               geometry.akinci_volumes(ref, kernel, 2 * dx, 3), rtol=1e-12)


def test_pitch_turns_each_paddle_about_its_root_and_the_inertia_follows(wheel):
    case, _ = wheel
    g, dx = case.geometry["wheel"], case.config.dx
    beta, length = 0.5, 0.36
    d = jaxsph.wheel_design(case, pitch=beta, paddle_length=length, axle_height=0.7)
    s = np.asarray(d.state.wheel_body.samples)
    n_hub = len(geometry.hub_samples(dx, g["hub_radius"]))
    blade = s[n_hub:n_hub + 12]  # paddle 0 (points down): 4 along × 3 across
    root = g["hub_radius"] * np.array([0.0, -1.0])
    along = np.array([math.sin(beta), -math.cos(beta)])  # "down" turned by +β (counter-clockwise)
    proj = (blade - root) @ along
    np.testing.assert_allclose(np.unique(proj.round(12)), (np.arange(4) + 0.5) * length / 4)
    np.testing.assert_allclose(np.asarray(d.state.wheel_body.axle), [2.0, 0.7])
    assert d.geometry["wheel"]["design"] == {"pitch": beta, "paddle_length": length,
                                             "axle_height": 0.7, "samples_per_paddle": 4}
    # inertia = (the case's solid density) × the designed area moment, and its derivatives
    rho_w = float(case.params.wheel_inertia) / geometry.paddle_wheel_inertia(
        2, 1.0, 6, g["hub_radius"], g["paddle_length"], g["paddle_thickness"])
    inertia = lambda L, b: float(rho_w * geometry.paddle_wheel_inertia(  # noqa: E731
        2, 1.0, 6, g["hub_radius"], L, g["paddle_thickness"], pitch=b))
    assert float(d.params.wheel_inertia) == pytest.approx(inertia(length, beta), rel=1e-12)
    grad = jax.jit(jax.grad(lambda L, b: jaxsph.wheel_design(case, pitch=b, paddle_length=L)
                            .params.wheel_inertia, argnums=(0, 1)))(jnp.asarray(length),
                                                                    jnp.asarray(beta))
    h = 1e-6
    assert float(grad[0]) == pytest.approx(
        (inertia(length + h, beta) - inertia(length - h, beta)) / (2 * h), rel=1e-6)
    assert float(grad[1]) == pytest.approx(
        (inertia(length, beta + h) - inertia(length, beta - h)) / (2 * h), rel=1e-6)
    fixed = jaxsph.wheel_design(case, paddle_length=length, inertia="fixed")
    assert float(fixed.params.wheel_inertia) == float(case.params.wheel_inertia)


def test_design_gradients_match_central_differences(wheel):
    """d(mean power ω·τ_load over steps 61–80, the surge's first impact)/d(pitch, paddle
    length, axle height): reverse mode equals central differences (float64)."""
    _, start = wheel
    point = {"pitch": 0.1, "paddle_length": 0.38, "axle_height": 0.62}

    def power(c):
        _, obs = jaxsph.rollout(c, n_steps=N)
        return jnp.mean(obs.wheel_angular_velocity * c.params.wheel_load)

    value, grads = jaxsph.wheel_design_value_and_grad(start, power, **point)
    assert float(value) != 0.0
    for name, x in point.items():
        h = 1e-6
        up = power(jaxsph.wheel_design(start, **{**point, name: x + h}))
        down = power(jaxsph.wheel_design(start, **{**point, name: x - h}))
        fd = float((up - down) / (2 * h))
        ad = float(grads[name])
        assert ad != 0.0 and abs(ad - fd) <= 1e-5 * abs(fd), (name, ad, fd)


@pytest.mark.parametrize("design, match", [
    ({"pitch": 1.6}, r"pitch=1\.6 rad \(91\.7°\) is beyond ±90°"),
    ({"pitch": -2.0}, r"pitch=-2 rad"),
    ({"pitch": 0.7, "paddle_length": 0.3}, r"pitch=0\.7 rad.*tilted paddles would touch"),
    ({"paddle_length": 0.7}, r"paddle_length=0\.7 m spaces this case's 4 samples per paddle"),
    ({"paddle_length": 0.55}, r"paddle_length=0\.55 m.*sweeps a circle.*tank wall"),
    ({"axle_height": 3.0}, r"axle_height=3 m puts the axle outside the tank"),
    ({"axle_height": 0.45}, r"axle_height=0\.45 m: the wheel sweeps a circle"),
    ({"axle_height": math.nan}, r"axle_height=nan must be a finite number"),
    ({"paddle_length": jnp.ones(2)}, r"paddle_length must be a scalar"),
])
def test_bad_designs_are_refused_by_name(wheel, design, match):
    case, _ = wheel
    with pytest.raises(ValueError, match=match):
        jaxsph.wheel_design(case, **design)


def test_designs_that_hit_the_fluid_or_need_a_paddle_wheel_are_refused(wheel):
    case, _ = wheel
    # a wheel just beside the column: longer paddles would reach into the water
    close = jaxsph.waterwheel(dim=2, dx=0.1, axle=[1.5, 0.7], dtype=jnp.float64)
    jaxsph.check_wheel_design(close, paddle_length=0.42)
    with pytest.raises(ValueError, match=r"paddle_length=0\.5 m, axle_height=0\.7 m: the "
                                         "wheel overlaps the fluid"):
        jaxsph.wheel_design(close, paddle_length=0.5)
    with pytest.raises(ValueError, match="needs a case with the built-in paddle wheel"):
        jaxsph.wheel_design(jaxsph.dambreak(dim=2, dx=0.1))
    with pytest.raises(ValueError, match="inertia='free'"):
        jaxsph.wheel_design(case, inertia="free")
    with pytest.raises(ValueError, match="give one or more of pitch"):
        jaxsph.wheel_design_value_and_grad(case, lambda c: 0.0, tilt=0.1)
