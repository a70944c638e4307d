"""The waterwheel in a river (``scenes.river.river_wheel``) and the open channel as a scene
(``channel``): built from the schema like every scene, run from the CLI with its
defaults, the torque of a held wheel against the momentum law, a free wheel against its
load, and the builders' checks."""
import dataclasses

import numpy as np
import pytest

import jaxsph
from jaxsph.cli import main
from jaxsph.scenes import registry
from jaxsph.scenes.open_channel import channel
from jaxsph.scenes.river import river_wheel

#: A small river: 5 rows deep, the 6-paddle wheel (tip 0.25 m) half-immersed at x = 0.6 m.
SMALL = dict(dx=0.04, length=1.2)


def test_run_river_wheel_with_its_defaults_in_an_empty_folder(tmp_path, monkeypatch, capsys):
    """What a user types: the built-in scene, only the end time shortened."""
    monkeypatch.chdir(tmp_path)
    assert main(["run", "river_wheel", "--t-end", "0.2", "--quiet"]) == 0
    traj = jaxsph.read_trajectory(tmp_path / "runs" / "river_wheel.h5")
    assert traj.scenario["name"] == "river_wheel" and traj.config["open_boundary"]
    for picture in ("river_wheel.png", "river_wheel_wheel.png", "river_wheel.gif"):
        assert (tmp_path / "runs" / picture).stat().st_size > 1000, picture
    _, _, omega = traj.observable("wheel_angular_velocity")
    assert np.all(np.isfinite(omega)) and omega[-1] > 0  # the stream turns it forwards
    frame = traj.frame(traj.n_frames - 1)
    assert np.all(frame["position"][:, 1] > -1e-9)  # no parked particle in a frame
    capsys.readouterr()
    assert main(["info", "runs/river_wheel.h5"]) == 0
    info = capsys.readouterr().out
    assert "inflow" in info and "wheel" in info, info
    # exports hold the active particles only
    assert main(["export", "runs/river_wheel.h5", "--format", "xyz", "--frames", "-1",
                 "--particles", "fluid", "--out", "xyz", "--quiet"]) == 0
    (xyz,) = (tmp_path / "xyz").glob("*.xyz")
    rows = xyz.read_text().splitlines()
    assert int(rows[0]) == len(frame["position"])
    assert min(float(r.split()[2]) for r in rows[2:]) > -1e-6
    # and so do surfaces (2D: the water's outline), above the floor, none round the lot
    assert main(["surface", "runs/river_wheel.h5", "--frames", "-1", "--out", "surf",
                 "--quiet"]) == 0
    (obj,) = (tmp_path / "surf").glob("*.obj")
    ys = [float(line.split()[2]) for line in obj.read_text().splitlines()
          if line.startswith("v ")]
    assert ys and min(ys) > -0.02 and max(ys) < 0.3, (min(ys), max(ys))


def test_a_gauge_in_the_channel_reads_the_stream_s_depth(tmp_path, monkeypatch):
    """Gauges in an open channel start at its floor (y = 0), not at the parked particles'
    lot below it: 'top' reads the depth."""
    monkeypatch.chdir(tmp_path)
    assert main(["run", "channel", "--t-end", "0.2", "--probe-gauge", "0.5",
                 "--probe-gauge-mode", "top", "--no-plot", "--quiet"]) == 0
    traj = jaxsph.read_trajectory(tmp_path / "runs" / "channel.h5")
    _, _, gauge = traj.observable("probes/gauge")
    assert np.all(np.abs(np.asarray(gauge)[-10:] - 0.2) < 0.02), gauge[-10:]


def test_channel_and_river_wheel_are_scenes_with_exact_sizes():
    for name in ("channel", "river_wheel"):
        case = registry.BUILDERS[name](**SMALL)
        size = registry.estimate(name, **SMALL)
        assert size["n_boundary"] == case.n_boundary, name
        # (river_wheel: the stream before the wheel takes its room, an upper bound)
        assert case.n_fluid <= size["n_fluid"] <= 1.1 * case.n_fluid, name
    # the scenario rebuilds the case (what resume and the fits do)
    case = river_wheel(**SMALL, wheel_load=2.0, immersion=0.06)
    again = registry.rebuild_case(case.scenario, case.config.to_dict(),
                                  {k: np.asarray(v).tolist() for k, v in
                                   dataclasses.asdict(case.params).items()})
    assert again.config == case.config
    np.testing.assert_array_equal(again.state.fluid.x, case.state.fluid.x)
    np.testing.assert_array_equal(again.state.fluid.kind, case.state.fluid.kind)
    assert float(again.params.wheel_load) == 2.0


def test_the_wheel_is_placed_by_its_immersion_and_the_water_leaves_its_room():
    case = river_wheel(**SMALL, immersion=0.12)
    g = case.geometry["wheel"]
    assert g["axle"][0] == pytest.approx(0.6)
    assert g["axle"][1] - g["tip_radius"] == pytest.approx(0.2 - 0.12)
    fluid = np.asarray(case.state.fluid.x)[np.asarray(case.state.fluid.kind) == 0]
    samples = np.asarray(case.state.wheel_body.samples) + np.asarray(case.state.wheel_body.axle)
    gap = np.min(np.linalg.norm(fluid[:, None] - samples[None], axis=-1), axis=1)
    assert gap.min() >= 0.04 - 1e-9
    # the water the wheel displaced: about its immersed share of the stream
    stream = channel(**SMALL, chunk_length=case.config.chunk_length)
    assert 0 < stream.n_fluid - case.n_fluid < 0.2 * stream.n_fluid


@pytest.mark.parametrize("bad, match", [
    (dict(immersion=0.2), r"immersion=0.2 m must lie in \(0, stream_depth − dx = 0.16 m\]"),
    (dict(immersion=0.1, axle=[0.6, 0.4]), "give immersion .* or axle .* not both"),
    (dict(axle=[0.2, 0.4]), "must stay H \\+ skin = .* inside the inlet"),
    (dict(axle=[0.6, 0.25]), "less than dx = 0.04 m above the floor"),
    (dict(outflow="open"), "outflow='open': choose one of inflow, frozen"),
    (dict(spare=0), "spare"),
])
def test_bad_river_wheels_are_refused_naming_the_value(bad, match):
    with pytest.raises(ValueError, match=match):
        river_wheel(**SMALL, **bad)


def held_torque(lam, seconds=2.0, window=1.0, **extra):
    """Mean torque (N·m/m) of the SMALL wheel held at λ = ω R_c / U over the last
    ``window`` s of ``seconds``, R_c = tip − immersion/2 = 0.2 m."""
    case = river_wheel(**SMALL, wheel_motion="prescribed", wheel_omega=lam * 0.5 / 0.2,
                       dt=0.0084, **extra)
    n, w = int(round(seconds / 0.0084)), int(round(window / 0.0084))
    _, obs = jaxsph.rollout(case, n_steps=n, checkpoint=False)
    return float(np.mean(np.asarray(obs.wheel_torque)[-w:]))


def test_a_held_wheel_follows_the_momentum_law():
    """τ = ρQ(U − ωR_c)R_c: the torque falls linearly with λ = ωR_c/U to about zero at 1
    (fit Q: the straight line's intercept and slope within 25 % of the law's here, at 5
    rows; the experiment's 10 rows reach 15 %)."""
    lams = np.array([0.25, 0.5, 0.75, 1.0])
    tau = np.array([held_torque(lam) for lam in lams])
    basis = 1000.0 * 0.5 * 0.2 * (1 - lams)
    q = float(basis @ tau / (basis @ basis))
    slope, intercept = np.polyfit(lams, tau, 1)
    law = 1000.0 * q * 0.5 * 0.2
    assert 0.02 < q < 0.2, q  # m²/s: of the order of U·d = 0.05 m²/s
    assert abs(intercept / law - 1) < 0.25 and abs(-slope / law - 1) < 0.25, (tau, q)
    assert np.all(np.diff(tau) < 0), tau


def test_a_free_wheel_turns_slower_against_a_larger_load():
    case = river_wheel(**SMALL, wheel_inertia=0.2)
    n = int(round(2.0 / case.config.dt))
    omega = []
    for load in (0.0, 4.0):
        _, obs = jaxsph.rollout(case, params={"wheel_load": load}, n_steps=n, checkpoint=False)
        omega.append(float(np.mean(np.asarray(obs.wheel_angular_velocity)[n // 2:])))
    assert omega[0] > omega[1] > 0, omega
    # unloaded it runs at about the stream's speed at R_c (λ ≈ 1)
    assert 0.7 < omega[0] * 0.2 / 0.5 < 1.3, omega


def test_a_3d_river_wheel_between_side_walls_turns_with_the_stream():
    case = river_wheel(dim=3, dx=0.04, length=1.2, stream_width=0.24)
    g = case.geometry["wheel"]
    assert g["width"] == pytest.approx(0.24 - 4 * 0.04) and g["axle"][2] == pytest.approx(0.12)
    _, obs = jaxsph.rollout(case, n_steps=80, checkpoint=False)
    omega = np.asarray(obs.wheel_angular_velocity)
    assert np.all(np.isfinite(omega)) and omega[-1] > 0.3, omega[::10]
    assert float(np.sum(obs.open_mass_in)) > 0 and not bool(np.any(obs.open_spare_exhausted))


def test_an_obstacle_in_the_channel_backs_the_stream_up():
    """A sill across the floor: the water piles up upstream of it and runs shallower past
    it, with the mass in and out still balanced; bodies at the buffers are refused."""
    sill = [{"lower": [0.48, 0.0], "upper": [0.64, 0.08]}]
    case = channel(dx=0.04, length=1.2, stream_depth=0.2, obstacles=sill)
    assert registry.estimate("channel", dx=0.04, length=1.2, obstacles=sill)["n_boundary"] == \
        case.n_boundary
    x = np.asarray(case.state.fluid.x)
    assert not np.any((x[:, 0] > 0.46) & (x[:, 0] < 0.66) & (x[:, 1] > 0) & (x[:, 1] < 0.1))
    n = int(round(3.0 / case.config.dt))
    final, obs = jaxsph.rollout(case, n_steps=n, checkpoint=False)
    late = slice(n // 2, None)
    m_in, m_out = (float(np.sum(np.asarray(o)[late])) for o in (obs.open_mass_in,
                                                                 obs.open_mass_out))
    assert abs(m_in - m_out) < 0.1 * m_in, (m_in, m_out)  # (5 particles: still settling)
    x, kind = np.asarray(final.fluid.x), np.asarray(final.fluid.kind)

    def depth(lo, hi):
        return np.sum((kind == 0) & (x[:, 0] >= lo) & (x[:, 0] < hi)) * 0.04**2 / (hi - lo)

    assert depth(0.08, 0.44) > 0.2 > depth(0.68, 1.12), (depth(0.08, 0.44), depth(0.68, 1.12))
    with pytest.raises(ValueError, match=r"obstacle #1 spans x = 0…0.1 m: it must stay H \+ "
                                         "skin inside the inlet"):
        channel(dx=0.04, length=1.2, obstacles=[{"lower": [0.0, 0.0], "upper": [0.1, 0.08]}])
    with pytest.raises(ValueError, match="an obstacle lies in the circle"):
        river_wheel(**SMALL, obstacles=[{"lower": [0.56, 0.0], "upper": [0.64, 0.12]}])


def test_a_power_law_inflow_feeds_its_discharge_with_its_profile():
    """inflow_profile='power': the inlet buffer moves at U (1 + 1/7) (y/h)^(1/7), mean U,
    so the inflow over a run is ρ0 U h t as with a uniform inflow."""
    case = channel(dx=0.04, length=1.2, stream_depth=0.2, stream_speed=0.5,
                   inflow_profile="power")
    v, x, kind = (np.asarray(a) for a in (case.state.fluid.v, case.state.fluid.x,
                                          case.state.fluid.kind))
    inlet = kind == 1
    expected = 0.5 * (1 + 1 / 7) * (x[inlet, 1] / 0.2) ** (1 / 7)
    np.testing.assert_allclose(v[inlet, 0], expected, rtol=1e-6)
    assert np.ptp(v[inlet, 0]) > 0.1  # a profile, not a uniform stream
    n = int(round(2.0 / case.config.dt))
    final, obs = jaxsph.rollout(case, n_steps=n, checkpoint=False)
    fed = float(np.sum(obs.open_mass_in))
    assert abs(fed / (1000 * 0.5 * 0.2 * n * case.config.dt) - 1) < 0.03, fed
    k, xf, vf = (np.asarray(a) for a in (final.fluid.kind, final.fluid.x, final.fluid.v))
    np.testing.assert_allclose(vf[k == 1, 0], 0.5 * (1 + 1 / 7) * (xf[k == 1, 1] / 0.2)
                               ** (1 / 7), rtol=1e-5)
    with pytest.raises(ValueError, match="inflow_profile='log': choose one of uniform, power"):
        channel(dx=0.04, length=1.2, inflow_profile="log")


def test_a_resumed_river_wheel_repeats_the_uninterrupted_run_bit_for_bit(tmp_path,
                                                                          monkeypatch):
    monkeypatch.chdir(tmp_path)
    flags = ["--dx", "0.04", "--length", "1.2", "--chunk-length", "10", "--frame-every", "20",
             "--no-plot", "--quiet"]
    assert main(["run", "river_wheel", *flags, "--t-end", "0.6", "--out", "full.h5"]) == 0
    assert main(["run", "river_wheel", *flags, "--t-end", "0.3", "--out", "half.h5"]) == 0
    assert main(["run", "--resume", "half.h5", "--t-end", "0.6", "--no-plot", "--quiet"]) == 0
    a, b = jaxsph.read_trajectory("full.h5"), jaxsph.read_trajectory("half.h5")
    assert a.times[-1] == b.times[-1]
    fa, fb = a.frame(-1, parked=True), b.frame(-1, parked=True)
    for field in ("position", "velocity", "kind"):
        np.testing.assert_array_equal(fa[field], fb[field])
    for name in ("wheel_angular_velocity", "open/mass_in"):
        np.testing.assert_array_equal(a.observable(name)[2], b.observable(name)[2])
