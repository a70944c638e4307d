"""The generalized wall boundary condition (Adami, Hu & Adams 2012): boundary_pressure='adami'.

Its formula against a direct sum, the tank at rest (the near-wall layers hydrostatic, which
Akinci's one-sided rule is not), the fluid + wheel momentum balance with gravity and the
samples' centripetal head, derivatives against central differences and a bit-for-bit resume.
"""
import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.core import coupling, physics, rigid, wall_pressure
from jaxsph.core.pairs import build_pairs
from jaxsph.run.loads import boundary_loads
from jaxsph.scenes import geometry

G, RHO0 = 9.81, 1000.0


def tank_pairs(case, state):
    """The step's pairs, density and per-list accelerations of ``state``."""
    config, system = case.config, case.neighbour_system
    x_w, v_w = coupling.sample_kinematics(state.wheel_body, state.wheel)
    nbrs = system.allocate(state.fluid.x, state.boundary.x, x_moving=x_w)
    rows, nbrs = system.within_support(nbrs, state.fluid.x, state.boundary.x, x_moving=x_w)
    mass = RHO0 * config.particle_volume
    weights = physics.sender_weights(case.n_fluid, mass, jnp.concatenate(
        [state.wheel_body.volume, state.boundary.volume]), RHO0)
    pairs = build_pairs(nbrs, state.fluid.x, jnp.concatenate([x_w, state.boundary.x]), weights,
                        config.kernel, config.support_radius, config.dim, rows=rows)
    w0 = float(config.kernel.value(0.0, config.support_radius, config.dim))
    rho = physics.density(pairs, mass, w0)
    return pairs, rho, x_w


def test_sample_pressure_is_the_papers_sum():
    """p_b = Σ_f p_f W_bf/Σ_f W_bf + (g − a_b)·Σ_f ρ_f (x_b − x_f) W_bf/Σ_f W_bf, checked
    against a direct double loop on a tank whose fluid has a random pressure, and the
    fluid's acceleration −Σ_b Ψ_b p_b/ρ_i² ∇W_ib against the same loop."""
    case = jaxsph.hydrostatic_tank(dim=2, dx=0.1, width=0.6, fill=0.5,
                                   boundary_pressure="adami")
    state = case.state
    pairs, rho, x_w = tank_pairs(case, state)
    n, m = case.n_fluid, state.boundary.x.shape[0]
    rng = np.random.default_rng(3)
    p_f = jnp.asarray(rng.uniform(0, 5e3, n))
    g = np.array([0.3, -G])
    accel = wall_pressure.sample_accelerations(n, x_w, state.wheel_body.axle, 0.0, m)
    wall = wall_pressure.wall_pressure(pairs, rho, jnp.asarray(g), accel)
    p_b = np.asarray(wall.sample_pressure(pairs, p_f) + wall.head)

    x_f, x_b = np.asarray(state.fluid.x), np.asarray(state.boundary.x)
    kernel, h = case.config.kernel, case.config.support_radius
    d = x_b[:, None, :] - x_f[None, :, :]  # (M, N, D) x_b − x_f
    r = np.linalg.norm(d, axis=-1)
    w = np.asarray(kernel.value(jnp.asarray(r), h, 2)) * (r < h)
    den = w.sum(1)
    head = np.einsum("d,mnd->m", g, np.asarray(rho)[None, :, None] * d * w[..., None])
    expect = np.where(den > 0, (w @ np.asarray(p_f) + head) / np.where(den > 0, den, 1), 0.0)
    assert np.count_nonzero(expect) > 10  # the samples within H of the water
    np.testing.assert_allclose(p_b[n:n + m], expect, rtol=1e-10, atol=1e-9)
    assert p_b[:n].max() == 0 and p_b[-1] == 0  # fluid rows and the dummy carry nothing

    a = np.asarray(wall_pressure.pair_acceleration(pairs, jnp.asarray(p_b), rho))
    vol = np.asarray(state.boundary.volume)
    grad = np.array(kernel.gradient(jnp.asarray(-d), h, 2, r=jnp.asarray(r)))  # ∇_i W_ib
    grad[r >= h] = 0.0
    a_direct = -np.einsum("m,mnd->nd", RHO0 * vol * p_b[n:n + m], grad) / np.asarray(rho)[:, None] ** 2
    np.testing.assert_allclose(a, a_direct, rtol=1e-9, atol=1e-9 * np.abs(a_direct).max())


def settled_layers(rule, dx=0.05, t_settle=1.5, t_mean=0.5, snapshots=5):
    """Of a tank settled for ``t_settle`` s: the first three fluid layers' pressure over
    ρ0 g (fill − y) − 1 (mean over the middle 60 % of the width and ``snapshots`` states
    over the next ``t_mean`` s), their mean kinetic energy, J/m, and the walls' vertical
    load over the water's weight (``boundary_loads``, the last state)."""
    case = jaxsph.hydrostatic_tank(dim=2, dx=dx, viscosity=0.01, boundary_pressure=rule)
    dt = case.config.dt
    state, _ = jaxsph.rollout(case, n_steps=int(round(t_settle / dt)), checkpoint=False)
    fill = case.geometry["fill_height"]
    layers, ke = [], []
    for _ in range(snapshots):
        state, obs = jaxsph.rollout(case, n_steps=int(round(t_mean / snapshots / dt)),
                                    state=state, checkpoint=False)
        x, p = np.asarray(state.fluid.x), np.asarray(state.fluid.p)
        middle = (x[:, 0] > 0.2) & (x[:, 0] < 0.8)
        band = [middle & (np.abs(x[:, 1] - (k + 0.5) * dx) < 0.5 * dx) for k in range(3)]
        layers.append([np.mean(p[b] / (RHO0 * G * (fill - x[b, 1]))) - 1 for b in band])
        ke.append(np.mean(np.asarray(obs.kinetic_energy)))
    walls = boundary_loads(case, state)["walls"]
    weight = case.n_fluid * RHO0 * case.config.particle_volume * G
    floor = -float(walls["force_pressure"][1] + walls["force_viscous"][1]) / weight
    return np.mean(layers, axis=0), float(np.mean(ke)), floor


def test_tank_at_rest_is_hydrostatic_at_the_wall():
    """The issue's target: the layers next to the floor at ρgd (measured here +1.9 % and
    −2.3 % particle by particle; the third, +7 %, is the bulk's lattice noise at this
    coarse size: Akinci's rule and mirroring read +4 % and +5 % there;
    experiments/wall_pressure.py has the finer tank). Akinci's one-sided term, the default
    rule, leaves the first layer +62 % over and the second −14 % (measured by the same
    function): the test fails on it."""
    layers, ke, floor = settled_layers("adami")
    assert np.all(np.abs(layers[:2]) < 0.03), layers
    assert ke < 0.5, ke  # settled (akinci: ~0.06, mirror: ~0.9 J/m at this size)
    # the walls carry the water's weight (``boundary_loads`` with the samples' pressure)
    assert floor == pytest.approx(1.0, abs=0.02)


def test_closed_box_does_not_gain_energy_with_the_iterative_solver():
    """Water filling a closed box, no gravity, nearly inviscid (test_hydrostatic's
    Akinci check): with the default iterative solver the extrapolated pressure does no
    lasting work either (late/early peak kinetic energy 1.8, Akinci 1.9). With the basic
    solver it does (8×, mirroring 69×; experiments/wall_pressure.py): a reason it is not
    the default rule."""
    from test_hydrostatic import closed_box_kinetic_energy

    ke = closed_box_kinetic_energy("sesph", "adami")
    assert ke[-500:].max() < 3.0 * ke[100:400].max()


def free_wheel_in_a_current(boundary_pressure="adami", dx=0.05):
    """A free six-paddle wheel, turned 15°, under 1 m of water that starts moving at
    1 m/s along x in a closed tank: gravity, walls and the wheel's samples all take the
    extrapolated pressure, and the wheel turns from the first steps."""
    from jaxsph.scenes.numerics import Numerics

    dim, width, fill = 2, 2.0, 2.0
    samples = geometry.paddle_wheel_samples(dim, dx, 6, 0.1, 0.4, 0.15, phase=math.radians(15))
    axle = np.array([width / 2, 1.0])
    v_ref = math.sqrt(2 * G * fill)
    config, k = Numerics(boundary_pressure=boundary_pressure).resolve(
        dim, dx, v_ref, rest_density=RHO0, wheel_motion="free")
    # a wooden wheel's inertia (ρ_w = 500 kg/m³): a much lighter one would need an
    # implicit added-mass coupling (the explicit one goes unstable, whatever the rule)
    inertia = geometry.paddle_wheel_inertia(dim, 500.0, 6, 0.1, 0.4, 0.15)
    params = jaxsph.Params.create(dim, viscosity=1e-3, stiffness=k, wheel_inertia=inertia)
    fluid = geometry.remove_overlap(geometry.fluid_block([0, 0], [width, fill], dx),
                                    axle + samples, 0.9 * dx)
    tank = [width, 1.5 * fill]
    case = jaxsph.make_case(fluid, geometry.tank_walls([0, 0], tank, dx), config, params,
                            tank_lower=[0, 0], tank_upper=tank, v_ref=v_ref,
                            wheel_samples=samples, axle=axle)
    v = np.zeros_like(fluid)
    v[:, 0] = 1.0
    fluid_state = dataclasses.replace(case.state.fluid, v=jnp.asarray(v))
    return dataclasses.replace(case, state=dataclasses.replace(case.state, fluid=fluid_state))


def test_fluid_and_body_momentum_balance_with_gravity():
    """The samples' pressure (linear part and head, here gravity's and the centripetal
    one) acts on fluid and body as exact reactions: a blob of water falling and thrown at
    a free body, no walls within reach, gains exactly N m g t plus what the axle took,
    to round-off (float64)."""
    from jaxsph.scenes.numerics import Numerics

    dx, g = 0.05, np.array([0.0, -G])
    arm = geometry.fluid_block([0.0, -0.05], [0.5, 0.05], dx)
    leg = geometry.fluid_block([0.4, 0.05], [0.5, 0.35], dx)
    samples = np.asarray(rigid.rotate(jnp.asarray(np.concatenate([arm, leg])), -0.7))
    axle = np.array([3.0, 3.0])
    config, k = Numerics(boundary_pressure="adami").resolve(2, dx, 3.0, rest_density=RHO0,
                                                            wheel_motion="free")
    params = jaxsph.Params.create(2, viscosity=1e-2, stiffness=k, wheel_inertia=0.5)
    fluid = geometry.fluid_block(axle - [1.0, 0.2], axle - [0.4, -0.3], dx)
    corners = np.array([[0.0, 0.0], [6.0, 6.0]])  # lone samples: they only size the box
    case = jaxsph.make_case(fluid, corners, config, params, tank_lower=[0, 0],
                            tank_upper=[6, 6], v_ref=3.0, wheel_samples=samples, axle=axle)
    v = np.tile([2.0, 0.3], (len(fluid), 1))
    state = dataclasses.replace(case.state, fluid=dataclasses.replace(case.state.fluid,
                                                                      v=jnp.asarray(v)))
    m, steps = RHO0 * dx**2, 120
    final, obs = jaxsph.rollout(case, n_steps=steps, state=state, checkpoint=False)
    impulse = case.config.dt * np.sum(np.asarray(obs.wheel_force), axis=0)
    assert np.max(np.abs(np.asarray(obs.wheel_angular_velocity))) > 0.1  # it did hit
    p0 = m * v.sum(0)
    p1 = m * np.asarray(final.fluid.v).sum(0)
    gained = len(fluid) * m * g * steps * case.config.dt
    assert np.max(np.abs(p1 + impulse - p0 - gained)) < 1e-11 * np.max(np.abs(p0))


@pytest.mark.heavy  # 38 s: adami's AD = FD and resume; by default its
# physics (the paper's sum, rest, momentum, the closed box) and test_backends' resume
def test_derivatives_match_central_differences_and_resume_is_exact(tmp_path):
    """d(mean ω over steps 10–20)/d(ν, k) of the free wheel in a current, reverse mode
    against central differences (float64), with the extrapolated wall pressure in every
    part of it; and a run resumed from its first frame ends bit for bit where the whole
    run ends, boundary_pressure kept in the file."""
    from test_gradients import central_difference
    from test_restart import assert_same_file

    case = free_wheel_in_a_current()

    def loss(params):
        _, obs = jaxsph.rollout(case, params, n_steps=20)
        return jnp.mean(obs.wheel_angular_velocity[-10:])

    grads = jax.grad(loss)(case.params)
    for name in ("viscosity", "stiffness"):
        fd = central_difference(loss, case.params, name, rel=1e-6)
        ad = float(getattr(grads, name))
        assert np.isfinite(ad) and ad != 0.0
        assert abs(ad - fd) <= 1e-4 * abs(fd), (name, ad, fd)
    full, part = tmp_path / "full.h5", tmp_path / "part.h5"
    for out in (full, part):
        c = dataclasses.replace(case, config=dataclasses.replace(case.config, chunk_length=10))
        jaxsph.simulate(c, t_end=40 * c.config.dt, out=out, frame_every=20, progress=False)
    jaxsph.resume(part, frame=1, progress=False, overwrite=True)
    assert_same_file(part, full)
    assert jaxsph.load_case(part).config.boundary_pressure == "adami"
