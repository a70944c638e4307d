"""The transport-velocity formulation (core.transport, ``Config.transport_velocity``; Adami,
Hu & Adams 2013): the Taylor–Green decay rate, refusal where a free surface may exist, the
default (off) path unchanged, AD against central differences, the settings round trip and
the momentum balance with a free rigid body."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.core import rigid, transport
from jaxsph.scenes import geometry
from jaxsph.scenes.numerics import Numerics
from jaxsph.scenes.scenefile import parse_scene
from jaxsph.scenes.vortex import energy_decay_rate, taylor_green

from test_gradients import central_difference

#: The fit leaves out the start-up, as experiments/taylor_green.py does.
FIT_START = 0.2
T_END = 0.6
#: p_b/k used by the decay checks (``core.transport.DEFAULT_TRANSPORT_VELOCITY``).
TVF = transport.DEFAULT_TRANSPORT_VELOCITY


def decay_ratio(n, transport_velocity, **settings):
    """Fitted kinetic-energy decay rate over FIT_START ≤ t ≤ T_END against 16π²ν/L², of the
    Re = 100 vortex at n × n particles (no shifting)."""
    case = taylor_green(dx=1.0 / n, shifting=0.0, transport_velocity=transport_velocity,
                        **settings)
    _, obs = jaxsph.rollout(case, n_steps=int(round(T_END / case.config.dt)))
    assert np.all(np.asarray(obs.finite))
    t, ke = np.asarray(obs.time), np.asarray(obs.kinetic_energy)
    keep = t >= FIT_START
    rate = -np.polyfit(t[keep], np.log(ke[keep]), 1)[0]
    return rate / energy_decay_rate(float(case.params.viscosity))


#: The settings of the decay checks: Wendland C2 and 3 SESPH iterations (with the default
#: 10, the per-step correction of the whole density error damps the vortex: 1.25× at
#: 50 × 50 even with TVF; experiments/taylor_green_tvf.py).
SETTINGS = {"kernel": "wendland", "iterations": 3}


def test_transport_velocity_brings_a_coarse_taylor_green_decay_close():
    """30 × 30 particles: without TVF the energy decays 1.18× too fast, with p_b = 0.1k
    1.07× (measured)."""
    off = decay_ratio(30, 0.0, **SETTINGS)
    on = decay_ratio(30, TVF, **SETTINGS)
    assert abs(on - 1) < 0.10, (off, on)
    assert abs(on - 1) < 0.5 * abs(off - 1), (off, on)


@pytest.mark.heavy  # ~10 s: `pytest -m heavy`
def test_taylor_green_50_decay_rate_within_five_percent():
    """50 × 50 particles, no shifting: within 5 % of 16π²/Re with TVF (measured 1.033;
    1.108 without, 1.057 with shifting 0.03 instead; experiments/taylor_green_tvf.py)."""
    ratio = decay_ratio(50, TVF, **SETTINGS)
    assert abs(ratio - 1) < 0.05, ratio


def test_refused_where_a_free_surface_may_exist():
    with pytest.raises(ValueError, match=r"transport_velocity=0\.1 with pressure_clamp='hard'"
                                         r".*pressure_clamp='none'"):
        jaxsph.Config(dim=2, dx=0.1, dt=1e-3, transport_velocity=0.1)
    with pytest.raises(ValueError, match="pressure_clamp='smooth'.*free surface"):
        jaxsph.Config(dim=2, dx=0.1, dt=1e-3, pressure_clamp="smooth", transport_velocity=0.1)
    with pytest.raises(ValueError, match="transport_velocity=0.05 with pressure_clamp='hard'"):
        jaxsph.dambreak(dim=2, dx=0.1, transport_velocity=0.05)
    for bad in (-0.1, 5.0, True, "x", float("nan")):
        with pytest.raises(ValueError, match="transport_velocity=.* must be a number from 0"):
            jaxsph.Config(dim=2, dx=0.1, dt=1e-3, pressure_clamp="none",
                          transport_velocity=bad)
        with pytest.raises(ValueError, match="transport_velocity=.* must be a number from 0"):
            Numerics(transport_velocity=bad)


def test_default_off_runs_the_old_operations(monkeypatch):
    """transport_velocity=0 is the config without the field (bit for bit), and its step
    never reaches the TVF code (a static branch); on, it does and changes the flow."""
    kw = dict(dx=1.0 / 10, neighbour_backend="kdtree")
    plain = taylor_green(**kw)
    zero = taylor_green(transport_velocity=0.0, **kw)
    assert zero.config == plain.config and "transport_velocity" not in zero.config.to_dict()
    s1, o1 = jaxsph.rollout(plain, n_steps=5)
    calls = []
    real = transport.transport_correction
    monkeypatch.setattr(transport, "transport_correction",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    s2, o2 = jaxsph.rollout(dataclasses.replace(zero, config=dataclasses.replace(
        zero.config, chunk_length=zero.config.chunk_length + 1)), n_steps=5)  # a new trace
    assert not calls
    for a, b in zip(jax.tree_util.tree_leaves((s1, o1)), jax.tree_util.tree_leaves((s2, o2))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    on = taylor_green(transport_velocity=TVF, **kw)
    s3, _ = jaxsph.rollout(on, n_steps=5)
    assert calls
    assert np.max(np.abs(np.asarray(s3.fluid.x) - np.asarray(s1.fluid.x))) > 1e-6


@pytest.mark.heavy  # 10 s: AD = FD with the transport velocity on; its
# momentum balance and decay run by default
def test_gradient_matches_central_differences():
    """float64 (tests/conftest.py), 3 steps of a 10 × 10 vortex with TVF: AD of a loss of
    positions and energy w.r.t. viscosity and stiffness (p_b = 0.1·k follows k) against
    central differences."""
    case = taylor_green(dx=1.0 / 10, transport_velocity=TVF, shifting=0.0, dtype="float64",
                        neighbour_backend="kdtree")

    def loss(params):
        state, obs = jaxsph.rollout(case, params, n_steps=3)
        return jnp.sum(state.fluid.x[:, 0] * state.fluid.v[:, 1]) + obs.kinetic_energy[-1]

    params = case.params
    grad = jax.grad(loss)(params)
    for name in ("viscosity", "stiffness"):
        fd = central_difference(loss, params, name, rel=1e-4)
        ad = float(getattr(grad, name))
        assert ad != 0.0 and abs(ad - fd) <= 1e-5 * abs(fd), (name, ad, fd)


def test_setting_round_trips():
    cfg = jaxsph.Config(dim=2, dx=0.1, dt=1e-3, pressure_clamp="none", transport_velocity=0.1)
    d = cfg.to_dict()
    assert d["transport_velocity"] == 0.1
    again = jaxsph.Config.from_dict(d)
    assert again == cfg and again.transport_velocity == 0.1
    assert "transport_velocity" not in jaxsph.Config(dim=2, dx=0.1, dt=1e-3).to_dict()
    numerics = Numerics.from_config(cfg, stiffness=1e4)
    assert numerics.transport_velocity == 0.1
    rebuilt, _ = numerics.resolve(2, 0.1, 1.0, rest_density=1000.0)
    assert rebuilt.transport_velocity == 0.1
    case = taylor_green(dx=1.0 / 10, transport_velocity=0.1, neighbour_backend="kdtree")
    redo = jaxsph.rebuild_case(case.scenario, case.config.to_dict(),
                               {"viscosity": float(case.params.viscosity),
                                "stiffness": float(case.params.stiffness),
                                "rest_density": float(case.params.rest_density),
                                "gravity": np.asarray(case.params.gravity).tolist()})
    assert redo.config.transport_velocity == 0.1
    scene = parse_scene('[scene]\nbuilder = "taylor_green"\ndx = 0.1\n[numerics]\n'
                        'pressure_clamp = "none"\ntransport_velocity = 0.1\n'
                        'neighbour_backend = "kdtree"\n')
    assert scene.build().config.transport_velocity == 0.1


def test_momentum_balance_with_a_free_body():
    """A periodic box full of fluid streaming past a free L-shaped body on its axle (no
    walls, no gravity) with TVF on: the fluid's momentum plus the impulse the axle took
    stays constant to round-off (the TVF's momentum term acts between fluid pairs only; the
    background push moves positions, not momentum). Angular momentum is not a check here:
    a periodic box does not keep it, and the TVF's pair forces are not central."""
    dx, extent = 0.05, 1.5
    axle = np.array([0.75, 0.75])
    arm = geometry.fluid_block([0.0, -0.05], [0.5, 0.05], dx)
    leg = geometry.fluid_block([0.4, 0.05], [0.5, 0.35], dx)
    samples = np.asarray(rigid.rotate(jnp.asarray(np.concatenate([arm, leg])), -0.7)) - [0.2, 0]
    config, k = Numerics(pressure_clamp="none", transport_velocity=TVF,
                         neighbour_backend="kdtree").resolve(2, dx, 3.0, rest_density=1000.0)
    params = jaxsph.Params.create(2, viscosity=1e-2, stiffness=k, gravity=0.0,
                                  wheel_inertia=1.0)
    fluid = geometry.remove_overlap(geometry.fluid_block([0, 0], [extent, extent], dx),
                                    axle + samples, 0.9 * dx)
    case = jaxsph.make_case(fluid, np.zeros((0, 2)), config, params, tank_lower=[0, 0],
                            tank_upper=[extent, extent], v_ref=3.0, wheel_samples=samples,
                            axle=axle, periodic=(True, True))
    v = np.zeros_like(fluid)
    v[:] = [1.0, 0.15]
    state = dataclasses.replace(case.state, fluid=dataclasses.replace(case.state.fluid,
                                                                      v=jnp.asarray(v)))
    m = 1000.0 * dx**2
    p0 = m * v.sum(0)
    final, obs = jaxsph.rollout(case, n_steps=150, state=state, checkpoint=False)
    p1 = m * np.asarray(final.fluid.v).sum(0)
    impulse = case.config.dt * np.sum(np.asarray(obs.wheel_force), axis=0)
    assert np.max(np.abs(np.asarray(obs.wheel_angular_velocity))) > 1.0  # the body turned
    assert np.max(np.abs(impulse)) > 0.1 * np.max(np.abs(p0))
    assert np.all(np.asarray(obs.finite))
    np.testing.assert_allclose(p1 + impulse, p0, rtol=0, atol=1e-13 * np.max(np.abs(p0)))
    # and TVF did act on this flow
    off, _ = jaxsph.rollout(dataclasses.replace(case, config=dataclasses.replace(
        case.config, transport_velocity=0.0)), n_steps=150, state=state, checkpoint=False)
    assert np.max(np.abs(np.asarray(off.fluid.x) - np.asarray(final.fluid.x))) > 1e-4
