"""Open boundaries (``core.open_boundary``): the kinds' transitions and the buffers'
prescribed motion, particle by particle; the open channel holding its stream."""
import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from jaxsph.core.open_boundary import (FLUID, INLET, OUTLET, PARKED, OpenBoundary, prescribe,
                                       transitions)

OB = OpenBoundary(axis=0, x_in=0.0, x_out=1.0, inlet_length=0.1, outlet_length=0.1,
                  surface=0.2, park_origin=(0.0, -1.0), park_spacing=0.2, park_row=4)
U = 0.5  # the inflow's speed, m/s (Params.inflow_speed)


def test_transitions_move_each_kind_and_refill_the_inlet_from_the_parked_in_order():
    x = jnp.array([[0.01, 0.05],    # inlet past x_in → fluid, its copy 0.1 upstream
                   [-0.05, 0.15],   # inlet still in the buffer
                   [0.5, 0.05],     # fluid
                   [1.02, 0.1],     # fluid past x_out → outlet
                   [1.11, 0.1],     # outlet past the buffer → parked (reused at once)
                   [0.0, -1.0],     # parked (slot 5)
                   [0.2, -1.0]])    # parked (slot 6)
    v = jnp.full((7, 2), 0.3)
    kind = jnp.array([INLET, INLET, FLUID, FLUID, OUTLET, PARKED, PARKED], jnp.int8)
    new_kind, new_x, new_v, moved = transitions(OB, kind, x, v, U)
    assert new_kind.tolist() == [FLUID, INLET, FLUID, OUTLET, INLET, PARKED, PARKED]
    assert (int(moved.n_in), int(moved.n_out), bool(moved.spare_exhausted)) == (1, 1, False)
    # the freed slot 4 is the lowest parked one: it takes the spawn, at x − inlet_length
    np.testing.assert_allclose(new_x[4], [0.01 - 0.1, 0.05])
    np.testing.assert_allclose(new_v[4], [0.5, 0.0])
    np.testing.assert_array_equal(new_x[:4], x[:4])
    np.testing.assert_array_equal(new_x[5:], x[5:])


def test_parked_particles_go_to_their_own_spots_and_a_full_inlet_says_so():
    x = jnp.array([[0.02, 0.05], [0.03, 0.15], [1.15, 0.1]])
    kind = jnp.array([INLET, INLET, OUTLET], jnp.int8)
    new_kind, new_x, new_v, moved = transitions(OB, kind, x, jnp.ones((3, 2)), U)
    # two spawns, one slot (the outlet particle just parked): the second is dropped
    assert bool(moved.spare_exhausted) and int(moved.n_in) == 2
    assert new_kind.tolist() == [FLUID, FLUID, INLET]
    spots = OB.park_positions(6)
    np.testing.assert_allclose(spots[:5], [[0, -1], [0.2, -1], [0.4, -1], [0.6, -1], [0, -1.2]])


def test_prescribe_holds_the_buffers_and_the_parked_and_leaves_the_fluid():
    x_old = jnp.array([[-0.05, 0.1], [0.5, 0.1], [1.05, 0.1], [0.0, -1.0]])
    v_old = jnp.array([[0.0, 0.0], [0.1, 0.2], [0.4, -0.1], [0.0, 0.0]])
    x_new, v_new = x_old + 0.01, jnp.full((4, 2), 9.0)  # what the solve gave
    kind = jnp.array([INLET, FLUID, OUTLET, PARKED], jnp.int8)
    x, v = prescribe(OB, kind, x_old, v_old, x_new, v_new, 0.1, U)
    np.testing.assert_allclose(v, [[0.5, 0], [9, 9], [0.4, -0.1], [0, 0]])
    np.testing.assert_allclose(x, [[0.0, 0.1], [0.51, 0.11], [1.09, 0.09], [0.0, -1.0]])


def test_bad_boundaries_are_refused_with_the_value():
    import jaxsph

    with pytest.raises(ValueError, match="x_out=0 m must lie downstream"):
        OpenBoundary(axis=0, x_in=0.0, x_out=0.0, inlet_length=0.1, outlet_length=0.1,
                     surface=0.2, park_origin=(0, -1), park_spacing=0.2, park_row=4)
    case = jaxsph.channel(dx=0.04, length=0.4, stream_depth=0.16, stream_speed=0.4)
    with pytest.raises(ValueError, match=r"inflow_speed=-0.5 is invalid: must be > 0 in an "
                                         "open channel"):
        jaxsph.rollout(case, params={"inflow_speed": -0.5}, n_steps=1)


# --------------------------------------------------------------------------- the channel
#: A short flume at a coarse size: 10 flow-through times of L/U = 1 s (about 1 900 steps).
FLUME = dict(dim=2, dx=0.02, length=0.4, stream_depth=0.12, stream_speed=0.4)
FLOW_THROUGHS = 10


@pytest.fixture(scope="module")
def flume(tmp_path_factory):
    import jax

    import jaxsph
    from jaxsph.scenes.open_channel import channel

    x64 = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", False)
    try:
        case = channel(**FLUME)
        out = tmp_path_factory.mktemp("flume") / "flume.h5"
        t_end = FLOW_THROUGHS * FLUME["length"] / FLUME["stream_speed"]
        jaxsph.simulate(case, t_end=t_end, out=out, frame_every=50, progress=False)
        return case, jaxsph.read_trajectory(out)
    finally:
        jax.config.update("jax_enable_x64", x64)


def _mass_depth(frame, lo, hi, dx):
    """The depth of the fluid between x = lo and hi from its particle count: N·dx²/(hi − lo)
    (the water's volume, as the particles carry it, over the window's length), m."""
    x, kind = frame["position"], frame["kind"]
    inside = (kind == FLUID) & (x[:, 0] >= lo) & (x[:, 0] < hi)
    return inside.sum() * dx**2 / (hi - lo)


def test_channel_holds_its_depth_and_discharge_for_ten_flow_throughs(flume):
    """Uniform inflow over a flat floor (part 2 of the issue): over the last 5 flow-through
    times the mass in and out balance within 1 %, the depth at mid-channel stays within 2 %
    of the inflow's, and nothing leaks (no backflow past the inlet, no empty inlet)."""
    case, traj = flume
    dx, L, h, U = FLUME["dx"], FLUME["length"], FLUME["stream_depth"], FLUME["stream_speed"]
    assert traj.status == "completed"
    _, t, m_in = traj.observable("open/mass_in")
    _, _, m_out = traj.observable("open/mass_out")
    _, _, m_back = traj.observable("open/mass_back")
    _, _, exhausted = traj.observable("open/spare_exhausted")
    late = t > t[-1] / 2
    fed = m_in[late].sum()
    assert fed == pytest.approx(1000.0 * h * U * t[-1] / 2, rel=0.02)  # ρ0·h·U per second
    assert abs(fed - m_out[late].sum()) <= 0.01 * fed
    assert not m_back.any() and not exhausted.any()
    frames = [traj.frame(i, parked=True) for i in range(traj.n_frames)
              if traj.times[i] > t[-1] / 2]
    depths = np.array([_mass_depth(f, L / 3, 2 * L / 3, dx) for f in frames])
    assert abs(depths.mean() / h - 1) <= 0.02, depths
    # every frame: each particle in exactly one place, the buffers full
    counts = np.array([np.bincount(f["kind"], minlength=4) for f in frames])
    assert (counts.sum(1) == case.n_fluid).all()
    assert (counts[:, INLET] == counts[0, INLET]).all()


def test_an_open_run_resumes_bit_for_bit(tmp_path):
    """The kinds are part of every frame: a run resumed from a frame between spawns and
    exits writes the same file as the run that never stopped."""
    import jaxsph
    from jaxsph.scenes.open_channel import channel
    from test_restart import assert_same_file

    def case():
        return channel(dim=2, dx=0.04, length=0.4, stream_depth=0.16, stream_speed=0.4,
                       chunk_length=20)

    c = case()
    n = 120  # ~5 columns of the buffer cross each plane
    full, part = tmp_path / "full.h5", tmp_path / "part.h5"
    jaxsph.simulate(c, t_end=n * c.config.dt, out=full, frame_every=40, progress=False)
    jaxsph.simulate(case(), t_end=n * c.config.dt, out=part, frame_every=40, progress=False)
    jaxsph.resume(part, frame=1, progress=False, overwrite=True)
    assert_same_file(part, full)
    _, _, m_in = jaxsph.read_trajectory(full).observable("open/mass_in")
    assert m_in.sum() > 0


def test_gradient_through_spawns_and_exits_matches_central_differences():
    """d(mean kinetic energy of the fluid)/dν over a window in which particles enter and
    leave: the kinds switch on positions (no derivative), so for steps small enough not
    to move a particle across a plane AD and central differences agree (float64)."""
    import jax
    import jax.numpy as jnp

    import jaxsph
    from jaxsph.scenes.open_channel import channel
    from test_gradients import central_difference

    case = channel(dim=2, dx=0.04, length=0.4, stream_depth=0.16, stream_speed=0.4,
                   viscosity=1e-3, dtype=jnp.float64)

    def loss(params):
        _, obs = jaxsph.rollout(case, params, n_steps=40)
        return jnp.mean(obs.kinetic_energy[-10:])

    _, obs = jaxsph.rollout(case, n_steps=40)
    assert float(jnp.sum(obs.open_mass_in)) > 0 and float(jnp.sum(obs.open_mass_out)) > 0
    grad = jax.grad(loss)(case.params)
    for name in ("viscosity", "inflow_speed"):  # the fluid's and the inflow's
        ad = float(getattr(grad, name))
        fd = central_difference(loss, case.params, name, rel=1e-6)
        assert np.isfinite(ad) and ad != 0.0, name
        assert abs(ad - fd) <= 1e-4 * abs(fd), (name, ad, fd)


def test_frames_leave_the_parked_rows_out_unless_asked(flume):
    """Readers, plots and exports see the particles in the domain and its buffers; a
    restart sees every row."""
    case, traj = flume
    every, shown = traj.frame(-1, parked=True), traj.frame(-1)
    assert len(every["position"]) == case.n_fluid and (every["kind"] == PARKED).any()
    assert len(shown["position"]) == len(shown["kind"]) == (every["kind"] != PARKED).sum()
    assert not (shown["kind"] == PARKED).any() and shown["position"][:, 1].min() > 0


def test_a_3d_flume_between_side_walls_holds_its_stream():
    """The same boundaries in 3D (side walls, the parking lattice in planes): over the
    second half of 4 flow-through times the mass in and out balance within 1 % and the
    depth from the particle count stays within 2 % of the inflow's."""
    import jax

    import jaxsph
    from jaxsph.scenes.open_channel import channel

    x64 = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", False)
    try:
        dx, L, h, w, U = 0.03, 0.42, 0.12, 0.12, 0.4
        case = channel(dim=3, dx=dx, length=L, stream_depth=h, stream_width=w, stream_speed=U)
        t_end = 4 * L / U
        import tempfile
        from pathlib import Path

        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "flume3d.h5"
            jaxsph.simulate(case, t_end=t_end, out=out, frame_every=50, progress=False)
            traj = jaxsph.read_trajectory(out)
            _, t, m_in = traj.observable("open/mass_in")
            _, _, m_out = traj.observable("open/mass_out")
            frames = [traj.frame(i) for i in range(traj.n_frames) if traj.times[i] > t_end / 2]
    finally:
        jax.config.update("jax_enable_x64", x64)
    late = t > t_end / 2
    assert abs(m_in[late].sum() - m_out[late].sum()) <= 0.01 * m_in[late].sum()
    assert m_in[late].sum() == pytest.approx(1000.0 * h * w * U * t[-1] / 2, rel=0.03)
    depth = np.mean([_mass_depth(f, L / 3, 2 * L / 3, dx) * dx / w for f in frames])
    assert abs(depth / h - 1) <= 0.02, depth


def test_info_reports_the_planes_and_the_flows(flume, capsys):
    """``jaxsph info`` on an open run says where its planes are and what went through."""
    from jaxsph.cli import main

    _, traj = flume
    assert main(["info", str(traj.path)]) == 0
    out = capsys.readouterr().out
    _, _, m_in = traj.observable("open/mass_in")
    assert "open boundaries: inlet at x = 0 m at 0.4 m/s, outlet at x = 0.4 m" in out
    assert f"flows: {float(m_in.sum()):.4g} kg/m in" in out and "0 kg/m lost upstream" in out


def test_an_inlet_without_parked_particles_stops_the_run_and_keeps_its_frames(tmp_path):
    """Too small a capacity (one parked particle, an outlet that parks none in time): the
    run stops at the first spawn it cannot make with an error naming ``spare``, and the
    frames before it stay in the file."""
    import dataclasses

    import jaxsph
    from jaxsph.errors import SimulationError
    from jaxsph.scenes.open_channel import channel

    case = channel(dim=2, dx=0.04, length=0.4, stream_depth=0.16, stream_speed=0.4,
                   spare=1e-3, chunk_length=2)
    ob = dataclasses.replace(case.config.open_boundary, outlet_length=1.0)  # never parks
    case = dataclasses.replace(case, config=dataclasses.replace(case.config, open_boundary=ob))
    out = tmp_path / "short.h5"
    with pytest.raises(SimulationError, match=r"no parked particle.*spare=0\.001"):
        jaxsph.simulate(case, t_end=40 * case.config.dt, out=out, frame_every=2,
                        progress=False)
    traj = jaxsph.read_trajectory(out)
    assert traj.status == "failed" and traj.n_frames >= 1


def test_a_channel_without_spare_capacity_is_refused():
    from jaxsph.scenes.open_channel import channel

    with pytest.raises(ValueError, match=r"spare=0 must be a positive number: a fraction > 0 of the stream"):
        channel(dim=2, dx=0.04, length=0.4, stream_depth=0.16, stream_speed=0.4, spare=0)


def test_a_characteristic_outlet_moves_with_the_depth_at_the_plane():
    """outflow='characteristic': u_b = U + c (d − h)/h with d from the fluid just upstream
    of the outlet plane (its count per the inlet buffer's area per particle)."""
    from jaxsph.core.open_boundary import characteristic_speed, outlet_depth

    ob = dataclasses.replace(OB, outflow="characteristic")
    # the inlet buffer: 1 column × 4 rows over its 0.1 m length at h = 0.2 m → 0.005 m² each
    inlet = [[-0.05, 0.025 + 0.05 * k] for k in range(4)]
    for rows, depth in ((4, 0.2), (5, 0.25)):  # a column of `rows` in the 0.1 m window
        window = [[0.95, 0.025 + 0.05 * k] for k in range(rows)]
        x = jnp.array(inlet + window + [[0.5, 0.1]])
        kind = jnp.array([INLET] * 4 + [FLUID] * len(window) + [FLUID], jnp.int8)
        assert float(outlet_depth(ob, kind, x)) == pytest.approx(depth)
        u = float(characteristic_speed(ob, kind, x, U, jnp.array([0.0, -9.81])))
        assert u == pytest.approx(U + np.sqrt(9.81 * 0.2) * (depth - 0.2) / 0.2)


def test_a_channel_with_a_characteristic_outlet_holds_its_stream():
    import jaxsph

    case = jaxsph.channel(dx=0.04, length=0.8, stream_depth=0.16, stream_speed=0.4,
                          outflow="characteristic")
    n = int(round(4.0 / case.config.dt))
    final, obs = jaxsph.rollout(case, n_steps=n, checkpoint=False)
    late = slice(n // 2, None)
    m_in, m_out = (float(np.sum(np.asarray(o)[late])) for o in (obs.open_mass_in,
                                                                 obs.open_mass_out))
    assert abs(m_in - m_out) <= 0.03 * m_in, (m_in, m_out)
    kind, x = np.asarray(final.fluid.kind), np.asarray(final.fluid.x)
    depth = np.sum((kind == FLUID) & (x[:, 0] >= 0.2) & (x[:, 0] < 0.6)) * 0.04**2 / 0.4
    assert abs(depth / 0.16 - 1) < 0.05, depth
