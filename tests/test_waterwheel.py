"""The rigid wheel: hydrostatics, exact reaction (momentum balance), parameter trends,
prescribed motion, bad input, differentiability, and the default waterwheel run."""
import dataclasses
import math
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.core.kernels import get_kernel
from jaxsph import cli
from jaxsph.scenes import geometry
from jaxsph.core import rigid
from jaxsph.scenes.numerics import Numerics

RHO0, G = 1000.0, 9.81


def settings(dim, dx, v_ref, wheel_motion="free", **kw):
    return Numerics(**kw).resolve(dim, dx, v_ref, rest_density=RHO0, wheel_motion=wheel_motion)


def test_paddle_wheel_samples_and_volumes():
    dx = 0.02
    s = geometry.paddle_wheel_samples(2, dx, 6, 0.1, 0.4, 0.06)
    r = np.linalg.norm(s, axis=1)
    assert r.max() < 0.5 and r.max() > 0.5 - dx  # tip face at hub + length
    # the nearest-neighbour spacing is ~dx everywhere (no gaps, no stacked samples)
    from scipy.spatial import cKDTree
    d, _ = cKDTree(s).query(s, k=2)
    assert d[:, 1].min() > 0.6 * dx and d[:, 1].max() < 1.2 * dx
    body = geometry.rigid_body(s, [0.0, 0.0], get_kernel("cubic"), 2 * dx, 2)
    # Akinci volumes of samples deep inside the hub ≈ dx² (as for the walls' samples)
    inner = np.asarray(body.volume)[r < 0.05]
    np.testing.assert_allclose(inner, dx * dx, rtol=0.15)
    s3 = geometry.paddle_wheel_samples(3, dx, 4, 0.1, 0.2, 0.06, width=0.1)
    assert s3.shape == (5 * len(geometry.paddle_wheel_samples(2, dx, 4, 0.1, 0.2, 0.06)), 3)
    np.testing.assert_allclose(np.unique(s3[:, 2]), (np.arange(5) - 2) * dx, atol=1e-12)


def test_rotation_kinematics():
    s = jnp.asarray([[1.0, 0.0, 0.3], [0.0, 2.0, -0.1]])
    body = rigid.RigidBody(samples=s, volume=jnp.ones(2), axle=jnp.asarray([1.0, 1.0, 0.5]))
    x = rigid.sample_positions(body, math.pi / 2)
    np.testing.assert_allclose(x, [[1.0, 2.0, 0.8], [-1.0, 1.0, 0.4]], atol=1e-12)
    v = rigid.sample_velocities(body, math.pi / 2, 3.0)
    # v = ω ẑ × (x − c), and it is the time derivative of the positions
    dxdt = (rigid.sample_positions(body, math.pi / 2 + 1e-6)
            - rigid.sample_positions(body, math.pi / 2 - 1e-6)) / 2e-6 * 3.0
    np.testing.assert_allclose(v, dxdt, atol=1e-6)
    assert np.all(np.asarray(v)[:, 2] == 0.0)


def submerged_wheel_case(wheel_omega=0.0):
    """A fixed 6-paddle wheel, turned 15° so it is not mirror-symmetric, under 1 m of water
    (or one spun at a prescribed ``wheel_omega``)."""
    dim, dx, width, fill = 2, 0.05, 2.0, 2.0
    hub, length, thick = 0.1, 0.4, 0.15
    samples = geometry.paddle_wheel_samples(dim, dx, 6, hub, length, thick, phase=math.radians(15))
    axle = np.array([width / 2, 1.0])
    v_ref = math.sqrt(2 * G * fill)
    config, k = settings(dim, dx, v_ref, wheel_motion="prescribed")
    params = jaxsph.Params.create(dim, viscosity=1e-3, stiffness=k)
    fluid = geometry.remove_overlap(geometry.fluid_block([0, 0], [width, fill], dx),
                                    axle + samples, 0.9 * dx)
    tank = [width, 1.5 * fill]
    case = jaxsph.make_case(fluid, geometry.tank_walls([0, 0], tank, dx), config, params,
                            tank_lower=[0, 0], tank_upper=tank, v_ref=v_ref,
                            wheel_samples=samples, axle=axle, wheel_omega=wheel_omega)
    # one paddle's torque scale: the pressure at axle depth on one face times its arm
    tau_paddle = RHO0 * G * (fill - axle[1]) * length * (hub + length / 2)
    solid_area = math.pi * hub**2 + 6 * length * thick
    return case, tau_paddle, solid_area


def test_submerged_fixed_wheel_feels_no_net_torque():
    """Archimedes: still water pushes a body whose centroid is on the axle with no torque
    about it, and with the buoyancy ρ0·g·A upwards — whatever the paddles' orientation."""
    case, tau_paddle, area = submerged_wheel_case()
    _, obs = jaxsph.rollout(case, n_steps=1500, checkpoint=False)
    assert np.all(np.asarray(obs.wheel_angular_velocity) == 0.0)  # held fixed
    assert np.all(np.asarray(obs.wheel_angle) == 0.0)
    late = slice(900, None)
    torque = float(np.mean(np.asarray(obs.wheel_torque)[late]))
    assert abs(torque) < 0.02 * tau_paddle, (torque, tau_paddle)
    force = np.mean(np.asarray(obs.wheel_force)[late], axis=0)
    buoyancy = RHO0 * G * area
    assert abs(force[1] - buoyancy) < 0.10 * buoyancy, (force, buoyancy)
    assert abs(force[0]) < 0.03 * buoyancy


def free_blob_case(dim, body_samples, axle, extent, boundary_pressure="akinci"):
    """Gravity off, walls far away: a blob of fluid thrown at a free body off its axle."""
    dx = 0.05 if dim == 2 else 0.1
    lo, hi = np.full(dim, 0.0), np.full(dim, extent)
    config, k = settings(dim, dx, 3.0, boundary_pressure=boundary_pressure)
    params = jaxsph.Params.create(dim, viscosity=1e-2, stiffness=k, gravity=0.0,
                                  wheel_inertia=0.5 if dim == 2 else 0.2)
    blob_lo = axle - np.array([1.0, 0.55] + [0.3] * (dim - 2))
    blob_hi = blob_lo + np.array([0.6, 0.5] + [0.6] * (dim - 2))
    fluid = geometry.fluid_block(blob_lo, blob_hi, dx)
    # No walls: two lone samples in far corners only size the neighbour-search box.
    corners = np.stack([lo, hi])
    case = jaxsph.make_case(fluid, corners, config, params, tank_lower=lo, tank_upper=hi,
                            v_ref=3.0, wheel_samples=body_samples, axle=axle)
    v = np.zeros_like(fluid)
    v[:, 0] = 2.0
    v[:, 1] = 0.3
    state = dataclasses.replace(case.state, fluid=dataclasses.replace(case.state.fluid,
                                                                      v=jnp.asarray(v)))
    return case, state, RHO0 * dx**dim


# by default the recommended wall rule in 2D and the default one in 3D; the other 2D rules
# (the same balance, another boundary pressure) are heavy repeats
@pytest.mark.parametrize("dim, boundary_pressure",
                         [pytest.param(2, "akinci", marks=pytest.mark.heavy),
                          pytest.param(2, "mirror", marks=pytest.mark.heavy),
                          (2, "adami"), (3, "akinci")])
def test_momentum_balance_fluid_plus_body(dim, boundary_pressure):
    """Forces and torques are exact reactions: with no gravity and no walls in reach, the
    fluid's linear momentum plus the impulse the axle took, and the angular momentum of
    fluid + body about the axle, stay constant to round-off (float64)."""
    if dim == 2:
        dx = 0.05  # an L-shaped body, not a wheel: any body-frame samples work
        arm = geometry.fluid_block([0.0, -0.05], [0.5, 0.05], dx)
        leg = geometry.fluid_block([0.4, 0.05], [0.5, 0.35], dx)
        samples = np.concatenate([arm, leg, geometry.fluid_block([-0.1, -0.1], [0.0, 0.1], dx)])
        samples = rigid.rotate(jnp.asarray(samples), -0.7)
        axle, extent, steps = np.array([3.0, 3.0]), 6.0, 150
    else:
        samples = geometry.paddle_wheel_samples(3, 0.1, 3, 0.1, 0.3, 0.2, width=0.6, phase=-1.2)
        axle, extent, steps = np.array([3.0, 3.0, 3.0]), 6.0, 60
    case, state, m = free_blob_case(dim, np.asarray(samples), axle, extent, boundary_pressure)
    inertia = float(case.params.wheel_inertia)

    def momenta(st):
        x, v = np.asarray(st.fluid.x), np.asarray(st.fluid.v)
        ang = m * np.sum(rigid.cross_z(x - axle, v)) + inertia * float(st.wheel.angular_velocity)
        return m * v.sum(0), ang

    p0, l0 = momenta(state)
    final, obs = jaxsph.rollout(case, n_steps=steps, state=state, checkpoint=False)
    p1, l1 = momenta(final)
    impulse = case.config.dt * np.sum(np.asarray(obs.wheel_force), axis=0)
    omega = np.asarray(obs.wheel_angular_velocity)
    assert np.max(np.abs(omega)) > 0.1  # the blob did hit the body and turn it
    assert np.max(np.abs(impulse)) > 0.1 * np.max(np.abs(p0))
    assert np.all(np.asarray(obs.in_domain)) and np.all(np.asarray(obs.finite))
    assert np.min(np.abs(np.asarray(final.fluid.x) - axle)) < 1.0
    assert np.max(np.abs(p1 + impulse - p0)) < 1e-12 * np.max(np.abs(p0))
    assert abs(l1 - l0) < 1e-12 * abs(l0)


def test_wheel_divergence_term_and_neighbour_rows():
    """The ω·t_w shortcut equals Σ_b Ψ_b v_b·∇W_ib with the samples' own velocities, and the
    merged rows hold every fluid–fluid, fluid–wheel and fluid–wall pair within H, also
    after the wheel has turned (prescribed ω) and the list was updated inside jit."""
    from scipy.spatial import cKDTree

    from jaxsph.core import coupling, physics
    from jaxsph.core.pairs import build_pairs
    from jaxsph.core.step import make_step

    case, _, _ = submerged_wheel_case(wheel_omega=4.0)
    config, nsys, state = case.config, case.neighbour_system, case.state
    step = jax.jit(make_step(config, nsys))
    nbrs = case.neighbours
    for _ in range(40):  # 40 steps at 4 rad/s: the paddles sweep ~0.5 rad through the water
        state, nbrs, obs = step(state, nbrs, case.params)
    assert not bool(obs.neighbour_overflow) and float(state.wheel.angle) > 0.4
    body, walls = state.wheel_body, state.boundary
    x_f = state.fluid.x
    x_w = rigid.sample_positions(body, state.wheel.angle)
    v_w = rigid.sample_velocities(body, state.wheel.angle, state.wheel.angular_velocity)
    n, mw = case.n_fluid, nsys.n_moving
    # every pair within H is listed
    x_all = np.concatenate([np.asarray(x_f), np.asarray(x_w), np.asarray(walls.x)])
    needed = {(i, j) for i, nb in enumerate(cKDTree(x_all).query_ball_point(np.asarray(x_f),
                                                                            config.support_radius))
              for j in nb if j != i}
    merged = np.asarray(nbrs.merged)
    listed = {(i, int(j)) for i in range(n) for j in merged[i] if j < len(x_all)}
    assert needed <= listed, f"{len(needed - listed)} pairs missing"
    assert any(n <= j < n + mw for _, j in needed)  # the wheel is in the water
    # the divergence shortcut
    mass = RHO0 * config.particle_volume
    weights = physics.sender_weights(n, mass, jnp.concatenate([body.volume, walls.volume]), RHO0)
    pairs = build_pairs(nbrs, x_f, jnp.concatenate([x_w, walls.x]), weights, config.kernel,
                        config.support_radius, config.dim)
    pad = jnp.zeros((1, config.dim))
    direct = physics.boundary_divergence(pairs, jnp.concatenate([state.fluid.v, v_w, walls.v, pad]))
    static = physics.boundary_divergence(
        pairs, jnp.concatenate([state.fluid.v, jnp.zeros_like(v_w), walls.v, pad]))
    _, _, _, t_w = coupling.wheel_moments(pairs, x_f, body.axle, n, mw)
    assert float(jnp.max(jnp.abs(direct - static))) > 0
    np.testing.assert_allclose(static + state.wheel.angular_velocity * t_w, direct,
                               rtol=1e-10, atol=1e-9 * float(jnp.max(jnp.abs(direct))))


def test_friction_and_load_integrate_exactly():
    """Before the water arrives: ω_{n+1} = (I ω_n − Δt τ_load)/(I + Δt c_f) (implicit friction)."""
    case = jaxsph.waterwheel(dim=2, dx=0.05, wheel_omega=2.0, wheel_friction=30.0,
                             wheel_load=5.0)
    _, obs = jaxsph.rollout(case, n_steps=60, checkpoint=False)
    inertia, dt = float(case.params.wheel_inertia), case.config.dt
    expect, w = [], 2.0
    for _ in range(60):
        w = (inertia * w - dt * 5.0) / (inertia + dt * 30.0)
        expect.append(w)
    np.testing.assert_allclose(obs.wheel_angular_velocity, expect, rtol=1e-12)
    np.testing.assert_allclose(obs.wheel_angle, np.cumsum(expect) * dt, rtol=1e-12)
    assert np.all(np.asarray(obs.wheel_torque) == 0.0)  # no water near the wheel yet


@pytest.fixture(scope="module")
def coarse():
    return jaxsph.waterwheel(dim=2, dx=0.05, viscosity=1e-4)


def test_friction_load_and_inertia_trends(coarse):
    """More axle friction or load → lower ω; more inertia → slower spin-up. One vmap."""
    p = coarse.params
    inertia = float(p.wheel_inertia)
    variants = [p,
                dataclasses.replace(p, wheel_friction=jnp.asarray(5.0 * inertia)),
                dataclasses.replace(p, wheel_load=jnp.asarray(2.0 * inertia)),
                dataclasses.replace(p, wheel_inertia=jnp.asarray(4.0 * inertia))]
    batch = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *variants)
    run = jax.jit(jax.vmap(lambda q: jaxsph.rollout(coarse, q, n_steps=400,
                                                    checkpoint=False)[1]))
    obs = run(batch)
    assert not np.any(np.asarray(obs.neighbour_overflow))
    omega = np.asarray(obs.wheel_angular_velocity)
    hit = int(np.argmax(np.abs(omega[0]) > 0))  # first step the surge touches the wheel
    assert 100 < hit < 300
    late = omega[:, hit + 50:].mean(axis=1)
    assert late[0] > 0.5  # the surge turns the wheel counter-clockwise (with the flow)
    assert late[1] < 0.9 * late[0]  # friction
    assert late[2] < 0.9 * late[0]  # load
    spin_up = omega[:, hit:hit + 30].mean(axis=1)
    assert spin_up[3] < 0.5 * spin_up[0]  # inertia
    # the load torque acts from the start: without water the wheel runs back, I ω̇ = −τ_load
    k = hit // 2
    np.testing.assert_allclose(omega[2, k], -2.0 * coarse.config.dt * (k + 1), rtol=1e-9)


def test_prescribed_wheel_stays_put_and_reports_torque(coarse):
    case = jaxsph.waterwheel(dim=2, dx=0.05, wheel_motion="prescribed")
    assert case.config.wheel_motion == "prescribed"
    _, obs = jaxsph.rollout(case, n_steps=600, checkpoint=False)
    assert np.all(np.asarray(obs.wheel_angular_velocity) == 0.0)
    assert np.all(np.asarray(obs.wheel_angle) == 0.0)
    torque = np.asarray(obs.wheel_torque)
    hit = int(np.argmax(torque != 0))
    assert 100 < hit < 300
    # the surge pushes the wheel downstream and the lower paddles counter-clockwise
    assert np.asarray(obs.wheel_force)[hit:, 0].mean() > 0
    assert torque[hit:].mean() > 0
    # a prescribed spin turns the samples at that rate
    spin = jaxsph.waterwheel(dim=2, dx=0.05, wheel_motion="prescribed", wheel_omega=2.0)
    _, obs = jaxsph.rollout(spin, n_steps=20, checkpoint=False)
    np.testing.assert_allclose(obs.wheel_angle, 2.0 * spin.config.dt * np.arange(1, 21))


@pytest.mark.parametrize("kwargs, match", [
    (dict(axle=[0.9, 1.2]), "overlaps the fluid"),
    (dict(paddle_length=1.5), "sweeps a circle"),
    (dict(axle=[2.5, 0.3]), "sweeps a circle"),
    (dict(axle=[7.0, 0.6]), "outside the tank"),
    (dict(wheel_inertia=0.0), "wheel_inertia"),
    (dict(wheel_inertia=-1.0), "wheel_inertia"),
    (dict(wheel_density=-5.0), "wheel_density"),
    (dict(hub_radius=0.0), "hub_radius"),
    (dict(paddle_length=-0.1), "paddle_length"),
    (dict(paddles=0), "paddles"),
    (dict(paddles=2.5), "paddles"),
    (dict(paddle_thickness=0.05), "fewer than 2 sample layers"),
    (dict(wheel_friction=-1.0), "wheel_friction"),
    (dict(wheel_width=0.5), "3D setting"),
    (dict(wheel_motion="spinning"), "wheel_motion"),
    (dict(wheel_inertia=1.0, wheel_density=500.0), "not both"),
])
def test_bad_wheel_input_is_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jaxsph.waterwheel(dim=2, dx=0.05, **kwargs)


def test_bad_wheel_input_3d_and_make_case():
    with pytest.raises(ValueError, match="channel depth"):
        jaxsph.waterwheel(dim=3, dx=0.1, wheel_width=2.0)
    config, k = settings(2, 0.1, 3.0, wheel_motion="prescribed")
    with pytest.raises(ValueError, match="without wheel_samples"):
        jaxsph.make_case(geometry.fluid_block([0, 0], [1, 1], 0.1),
                         geometry.tank_walls([0, 0], [2, 2], 0.1), config,
                         jaxsph.Params.create(2, stiffness=k), tank_lower=[0, 0],
                         tank_upper=[2, 2], v_ref=3.0)


def test_cli_rejects_wheel_flags_for_the_dam_break(capsys):
    assert cli.main(["run", "dambreak", "--dx", "0.1", "--paddles", "4", "--quiet"]) == 2
    assert "waterwheel / river_wheel scenario only" in capsys.readouterr().err
    assert cli.main(["run", "waterwheel", "--dx", "0.05", "--wheel-inertia", "-2",
                     "--quiet"]) == 2
    assert "wheel_inertia" in capsys.readouterr().err


def test_waterwheel_3d_turns_about_z():
    case = jaxsph.waterwheel(dim=3, dx=0.1, height=1.0, width=0.5, tank_length=2.5,
                             paddle_length=0.3, hub_radius=0.1, axle=[1.5, 0.55, 0.25],
                             dtype=jnp.float32, wheel_motion="prescribed", wheel_omega=3.0)
    final, obs = jaxsph.rollout(case, n_steps=40, checkpoint=False)
    x0 = np.asarray(rigid.moving_positions(case.state))
    x1 = np.asarray(rigid.moving_positions(final))
    np.testing.assert_array_equal(x0[:, 2], x1[:, 2])  # the axle is z: z never changes
    r0 = np.linalg.norm(x0[:, :2] - [1.5, 0.55], axis=1)
    r1 = np.linalg.norm(x1[:, :2] - [1.5, 0.55], axis=1)
    np.testing.assert_allclose(r0, r1, atol=1e-5)
    assert np.all(np.asarray(obs.finite))
    np.testing.assert_allclose(float(final.wheel.angle), 3.0 * 40 * case.config.dt, rtol=1e-5)


def test_waterwheel_trajectory_pictures_and_rebuild(tmp_path, coarse):
    """Wheel samples per frame and /observables/wheel/* in the file; plots and the GIF; a
    case rebuilt from the file's metadata repeats the run bit for bit."""
    from jaxsph.viz import plotting

    case = jaxsph.waterwheel(dim=2, dx=0.05, viscosity=1e-4)
    out = tmp_path / "ww.h5"
    res = jaxsph.simulate(case, t_end=0.6, out=out, frame_every=50, progress=False)
    traj = jaxsph.read_trajectory(out)
    assert traj.has_wheel
    names = traj.observable_names
    for name in ("angle", "angular_velocity", "torque", "torque_pressure", "torque_viscous",
                 "force"):
        assert f"wheel/{name}" in names
    steps, _, angle = traj.observable("wheel/angle")
    _, _, force = traj.observable("wheel/force")
    assert force.shape == (len(steps), 2)
    np.testing.assert_array_equal(angle, res.observables["wheel_angle"])
    # each frame's samples are the body rotated by the angle of that step
    body = case.state.wheel_body
    for i in (1, traj.n_frames - 1):
        fr = traj.frame(i)
        theta = angle[steps == fr["step"]][0]
        expect = rigid.sample_positions(body, theta)
        np.testing.assert_allclose(fr["wheel_position"], expect, atol=1e-12)
    assert res.summary["wheel_omega_peak_rad_s"] > 0
    png = plotting.wheel_plot(traj, tmp_path / "w.png")
    gif = plotting.animate(traj, tmp_path / "w.gif", max_frames=5)
    assert png.stat().st_size > 1000 and gif.stat().st_size > 1000
    from PIL import Image
    assert Image.open(gif).n_frames == 5
    mp4 = plotting.animate(traj, tmp_path / "w.mp4", max_frames=5)  # ffmpeg via imageio-ffmpeg
    assert mp4.read_bytes()[4:8] == b"ftyp"  # an MP4 container
    with pytest.raises(ValueError, match=".gif or .mp4"):
        plotting.animate(traj, tmp_path / "w.avi")

    again = jaxsph.rebuild_case(traj.scenario, traj.config, traj.params)
    res2 = jaxsph.simulate(again, t_end=0.6, progress=False)
    np.testing.assert_array_equal(res2.observables["wheel_angular_velocity"],
                                  res.observables["wheel_angular_velocity"])
    np.testing.assert_array_equal(np.asarray(res2.state.fluid.x), np.asarray(res.state.fluid.x))


def test_default_waterwheel_run(tmp_path):
    """The README's main job (CLI defaults): no NaN, the wheel turns with the flow, and the
    mean density error stays within the solver's 1 % bound at every step.

    In CI the README's Quick start has just made this very run (``.ci/run`` exports its
    trajectory as JAXSPH_QUICKSTART_H5): that file is checked instead of a second run."""
    # the CLI's defaults, in the CLI's float32 (the suite itself runs with x64 on)
    case = jaxsph.waterwheel(dim=2, dtype=jnp.float32)
    given = os.environ.get("JAXSPH_QUICKSTART_H5")
    if given:
        out = Path(given)
        traj = jaxsph.read_trajectory(out)
        assert traj.scenario.get("name") == "waterwheel" and traj.n_fluid == case.n_fluid
        assert traj.config["dt"] == pytest.approx(case.config.dt, rel=1e-6)
        assert traj.status == "completed"
    else:
        out = tmp_path / "ww.h5"
        jaxsph.simulate(case, t_end=cli.DEFAULT_T_END["waterwheel"], out=out, progress=False)
    traj = jaxsph.read_trajectory(out)
    assert traj.summary["steps"] > 1500
    assert traj.times[-1] == pytest.approx(1.5, abs=traj.config["dt"])  # the step nearest t_end
    _, t, omega = traj.observable("wheel/angular_velocity")
    assert np.all(np.isfinite(omega))
    assert np.all(np.isfinite(traj.frame(-1)["position"]))
    moving = t > t[np.argmax(omega > 0)]
    assert omega[moving].mean() > 1.0 and omega.max() > 5.0  # counter-clockwise, with the flow
    assert omega.min() > -0.5
    _, _, err = traj.observable("density_error_mean")
    assert err.max() < 0.01
    _, _, angle = traj.observable("wheel/angle")
    assert angle[-1] > math.pi / 2  # it visibly turns: more than a quarter turn


@pytest.mark.heavy  # the Quick start and the README's CLI block (run by
# tests/test_docs.py) write a waterwheel's trajectory, pictures and movie by default
def test_cli_waterwheel_writes_trajectory_pictures_and_movie(tmp_path, capsys):
    out = tmp_path / "ww.h5"
    assert cli.main(["run", "waterwheel", "--dx", "0.1", "--t-end", "0.5", "--out", str(out),
                     "--paddles", "4", "--wheel-friction", "1.0", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "wheel: peak ω" in printed
    for suffix in (".h5", ".png", "_wheel.png", ".gif"):
        path = tmp_path / f"ww{suffix}"
        assert path.exists() and path.stat().st_size > 1000, path
    traj = jaxsph.read_trajectory(out)
    assert traj.geometry["wheel"]["paddles"] == 4
    assert traj.params["wheel_friction"] == 1.0
