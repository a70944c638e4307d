"""Probes and gauges (``jaxsph.Probes``): hydrostatic pressure and water depth, velocity of a
translating block, the H5MD series, CLI flags and scene keys, gradients vs finite differences;
the two gauge modes (wetted length, top of the water) on spray, a jet over a box and a
resting tank; and the boundary-pressure setting reaching ``Config`` from the CLI and scene
files. (The old spellings of the gauge's names: ``test_probe_names.py``.)"""
import argparse
import contextlib
import dataclasses
import io

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph import cli
from jaxsph.core.probes import gauge_heights, probe_readings, wetted_lengths
from jaxsph.core.state import FluidState, observable_names, observables_class
from jaxsph.io.h5md import OBSERVABLES, TrajectoryWriter
from jaxsph.scenes import scenefile
from jaxsph.scenes.geometry import fluid_block

G, RHO0 = 9.81, 1000.0
DX = 0.05


POINTS = dict(pressure=[(0.25, 0.25), (0.25, 0.35), (0.25, 0.7)],
              velocity=[(0.25, 0.25), (0.1, 0.4)], gauge=[0.25, 0.1, 0.4])


@pytest.fixture(scope="module")
def settled(tmp_path_factory):
    """A 0.5 m × 0.5 m tank of water settled for ~2 s, run by ``jaxsph run`` with probe flags.

    The pressure probes sit in the bulk: the first two fluid layers next to a wall carry
    SESPH's wall-pressure error (+60 % / −10 % at this dx), which a probe there reads
    faithfully; the third is above the water.
    """
    case = jaxsph.hydrostatic_tank(dim=2, dx=DX, width=0.5, fill=0.5, viscosity=0.01)
    probed = jaxsph.with_probes(case, jaxsph.Probes(**POINTS))
    out = tmp_path_factory.mktemp("probes") / "tank.h5"
    flags = [w for name, flag in (("pressure", "--probe-pressure"),
                                  ("velocity", "--probe-velocity"), ("gauge", "--probe-gauge"))
             for pt in POINTS[name] for w in (flag, *map(str, np.atleast_1d(pt)))]
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        # 300 steps: 6 chunks of 50, one compile
        assert cli.main(["run", "hydrostatic_tank", "--dx", str(DX), "--width", "0.5",
                         "--fill", "0.5", "--viscosity", "0.01", "--t-end",
                         repr(300 * case.config.dt), "--no-plot", "--quiet", "--out", str(out),
                         *flags]) == 0
    assert "probes: 3 pressure, 2 velocity, 3 gauges" in text.getvalue()
    traj = jaxsph.read_trajectory(out)
    obs = {name: traj.observable(f"probes/{path}")[2]
           for name, path in (("probe_pressure", "pressure"), ("probe_velocity", "velocity"),
                              ("probe_gauge", "gauge"))}
    return case, probed, obs, out


def test_hydrostatic_pressure_gauge_and_velocity(settled):
    case, probed, obs, _ = settled
    assert obs["probe_pressure"].shape == (300, 3)
    p = obs["probe_pressure"][-50:].mean(axis=0)
    for k, depth in enumerate((0.25, 0.15)):
        exact = RHO0 * G * depth
        assert abs(p[k] / exact - 1) < 0.04, (depth, p[k], exact)
    assert np.all(obs["probe_pressure"][:, 2] == 0.0)  # above the water: no fluid within H
    fill = case.geometry["fill_height"]
    depth = obs["probe_gauge"][-50:].mean(axis=0)  # the wetted length (the default mode)
    assert np.all(np.abs(depth - fill) <= 0.5 * DX), (depth, fill)
    assert np.all(np.abs(obs["probe_velocity"][-50:]) < 0.02)  # at rest
    # the gauge moves with the water: at the start the column is at rest density too
    assert abs(obs["probe_gauge"][0, 0] - fill) <= 0.5 * DX


def test_tank_gauge_modes_agree_with_the_fill(settled):
    """Over water resting on the floor the wetted length and the top of the water are one
    depth: both within a particle spacing of the fill, read from the run's last frame
    (the stored series is the wetted length of that same state)."""
    case, probed, obs, out = settled
    traj = jaxsph.read_trajectory(out)
    frame, cfg = traj.frame(-1), probed.config
    x = jnp.asarray(frame["position"])
    read = {mode: np.asarray(probe_readings(
        dataclasses.replace(cfg.probes, gauge_mode=mode), cfg.kernel, cfg.support_radius,
        cfg.dx, x, jnp.asarray(frame["velocity"]), jnp.asarray(frame["density"]),
        jnp.asarray(frame["pressure"]), float(probed.params.rest_density) * cfg.dx**2)[
        "probe_gauge"]) for mode in ("wetted", "top")}
    fill = case.geometry["fill_height"]
    for mode, h in read.items():
        assert np.all(np.abs(h - fill) <= DX), (mode, h, fill)
    np.testing.assert_allclose(read["wetted"], read["top"], atol=0.5 * DX)
    steps, _, stored = traj.observable("probes/gauge")
    assert steps[-1] == frame["step"]
    np.testing.assert_allclose(stored[-1], read["wetted"], atol=1e-5)


def test_trajectory_holds_the_probe_series(settled):
    case, probed, obs, out = settled
    with h5py.File(out, "r") as f:
        g = f["observables/probes"]
        assert set(g) == {"pressure", "velocity", "gauge"}
        t = len(f["observables/kinetic_energy/step"])
        assert g["pressure/value"].shape == (t, 3)
        assert g["velocity/value"].shape == (t, 2, 2)
        assert g["gauge/value"].shape == (t, 3)
        np.testing.assert_array_equal(g["pressure/position"][()], probed.config.probes.pressure)
        np.testing.assert_array_equal(g["gauge/position"][()], [[0.25], [0.1], [0.4]])
        assert g["gauge"].attrs["floor"] == 0.0
        assert g["gauge"].attrs["top"] == case.geometry["tank_upper"][1]
        np.testing.assert_array_equal(g["gauge/step"][()], f["observables/max_speed/step"][()])
        np.testing.assert_array_equal(g["velocity/value"][()], obs["probe_velocity"])
    traj = jaxsph.read_trajectory(out)
    assert traj.config["probes"]["gauge"] == [[0.25], [0.1], [0.4]]
    assert traj.config["probes"]["gauge_mode"] == "wetted" == traj.gauge_mode
    with h5py.File(out, "r") as f:
        assert f["observables/probes/gauge"].attrs["mode"] == "wetted"
    assert "probes/gauge" in traj.observable_names
    # a resumed run records the same probes
    assert jaxsph.load_case(out).config.probes == probed.config.probes


def test_without_probes_nothing_changes(tmp_path):
    case = jaxsph.hydrostatic_tank(dim=2, dx=0.1, width=0.5, fill=0.5)
    assert case.config.probes is None and "probes" not in case.config.to_dict()
    assert jaxsph.with_probes(case, jaxsph.Probes()).config == case.config  # empty = none
    assert observables_class(case.config) is jaxsph.Observables
    with TrajectoryWriter(tmp_path / "plain.h5", case, case.params) as w:  # the layout
        names = sorted(w.observables)
    with h5py.File(tmp_path / "plain.h5", "r") as f:
        assert "probes" not in f["observables"]
    assert names == sorted(OBSERVABLES)
    probed = jaxsph.with_probes(case, jaxsph.Probes(gauge=[0.2]))
    assert observables_class(probed.config) is jaxsph.Observables
    assert jaxsph.with_probes(probed, None).config == case.config


def test_one_observables_class_whose_optional_parts_are_none_when_not_recorded():
    """A plain run leaves ``time_step`` and the probe readings None; probes fill theirs in,
    an adaptive run its ``time_step``: ``recorded()`` is what the configuration records."""
    case = jaxsph.hydrostatic_tank(dim=2, dx=0.1, width=0.5, fill=0.5)
    probed = jaxsph.with_probes(case, jaxsph.Probes(pressure=[[0.25, 0.1]], gauge=[0.2]))
    adaptive = jaxsph.hydrostatic_tank(dim=2, dx=0.1, width=0.5, fill=0.5,
                                       time_step="adaptive")
    for c, present in ((case, ()), (probed, ("probe_pressure", "probe_velocity",
                                               "probe_gauge")), (adaptive, ("time_step",))):
        _, obs = jaxsph.rollout(c, n_steps=3)
        assert type(obs) is jaxsph.Observables
        recorded = obs.recorded()
        assert tuple(recorded) == observable_names(c.config)
        for name in ("time_step", "probe_pressure", "probe_velocity", "probe_gauge"):
            assert (getattr(obs, name) is not None) == (name in present), name
        assert all(np.shape(v)[0] == 3 for v in recorded.values())
    assert np.shape(obs.time_step) == (3,) and bool(np.all(np.asarray(obs.time_step) > 0))


def test_velocity_probe_reads_a_translating_block():
    """A block moving at u everywhere: the Shepard velocity is u at every probe, near the
    block's edge too (a constant field is interpolated exactly). (The step calls the same
    ``probe_readings`` on its end-of-step state: see the settled tank.)"""
    dx, u = 0.05, np.array([0.3, -0.2])
    cfg = jaxsph.Config(dim=2, dx=dx, dt=1e-3)
    fluid = jnp.asarray(fluid_block([0.3, 0.3], [0.7, 0.7], dx))
    f = FluidState(x=fluid, v=jnp.broadcast_to(jnp.asarray(u), fluid.shape),
                          rho=jnp.full(fluid.shape[0], RHO0), p=jnp.zeros(fluid.shape[0]))
    points = [(0.5, 0.5), (0.4, 0.55), (0.68, 0.33)]
    probes = jaxsph.Probes(velocity=points, pressure=[(0.1, 0.1)])
    now = probe_readings(probes, cfg.kernel, cfg.support_radius, dx, f.x, f.v,
                         f.rho, f.p, RHO0 * dx**2)
    np.testing.assert_allclose(now["probe_velocity"], np.broadcast_to(u, (3, 2)), atol=1e-12)
    assert now["probe_pressure"].shape == (1,) and float(now["probe_pressure"][0]) == 0.0
    # (no fluid within H of (0.1, 0.1): 0)


def test_gauge_interpolates_the_crossing():
    heights = jnp.linspace(0.0, 1.0, 11)
    colour = jnp.array([[1.0] * 5 + [0.7, 0.3] + [0.0] * 4,  # crossing at 0.5 + 0.05
                        [0.0] * 11, [1.0] * 11,
                        [1.0, 1.0, 0.2, 0.0, 0.6, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0]])  # the highest
    got = jax.jit(gauge_heights)(colour, heights)
    np.testing.assert_allclose(got, [0.55, 0.0, 1.0, 0.45], atol=1e-12)
    grad = jax.jit(jax.grad(lambda c: gauge_heights(c, heights)[0]))(colour)
    # ∂h/∂c_k = Δ·(0.5 − c_{k+1})/(c_k − c_{k+1})² etc.: only the two bracketing samples
    assert np.count_nonzero(np.asarray(grad)) == 2 and np.all(np.isfinite(grad))
    # the wetted length: one column from the floor is the same height; the last line adds
    # its wet stretches, 0.1 + 0.5/0.8·0.1 (the crossing 1 → 0.2) + 0.1/0.6·0.1 + 0.05
    wet = jax.jit(wetted_lengths)(colour, heights)
    np.testing.assert_allclose(wet, [0.55, 0.0, 1.0, 0.1 + 0.0625 + 0.1 / 6 + 0.05],
                               atol=1e-12)
    grads = jax.jit(jax.jacrev(lambda c: wetted_lengths(c, heights)))(colour)
    assert np.all(np.isfinite(grads))
    # only the samples at the ends of a crossing segment move it: 5–6; 1–2, 3–4 and 4–5
    assert np.flatnonzero(np.asarray(grads[0, 0])).tolist() == [5, 6]
    assert np.flatnonzero(np.asarray(grads[3, 3])).tolist() == [1, 2, 3, 4, 5]


# --------------------------------------------------------------------------- gauge modes
def _slab(heights, lower, upper, width):
    """A colour profile (S,) of water between ``lower`` and ``upper`` (m): 1 inside, 0
    outside, a linear ramp ``width`` wide through c = ½ at each face (as a kernel blurs it)."""
    h = np.asarray(heights)
    return np.clip(np.minimum((h - lower) / width + 0.5, (upper - h) / width + 0.5), 0.0, 1.0)


def test_wetted_gauge_on_colour_profiles():
    """The issue's cases as colour profiles on a 1.6 m line sampled every 1 cm (dx = 2 cm):
    a 0.95 m bulk with a detached spray blob 1.22–1.26 m, and a jet 0.1 m thick at
    0.4–0.5 m over a dry box (no water below it on the line). The top reads the spray's
    and the jet's tops; the wetted length the water there is."""
    dx = 0.02
    heights = jnp.linspace(0.0, 1.6, 161)
    bulk = _slab(heights, -1.0, 0.95, dx)
    spray = np.maximum(bulk, _slab(heights, 1.22, 1.26, dx))
    jet = _slab(heights, 0.4, 0.5, dx)
    colour = jnp.asarray(np.stack([bulk, spray, jet]))
    top, wetted = gauge_heights(colour, heights), wetted_lengths(colour, heights)
    np.testing.assert_allclose(top, [0.95, 1.26, 0.5], atol=1e-6)
    np.testing.assert_allclose(wetted, [0.95, 0.95 + 0.04, 0.1], atol=1e-6)


def _lattice_gauge(blocks, mode, dx=0.01, top=1.6):
    """The gauge at x = 0.5 m over fluid lattices ``blocks`` ((lower, upper) boxes, m) at
    rest density, as a function of the positions (N, 2) — and those positions."""
    x = jnp.asarray(np.concatenate([fluid_block(lo, hi, dx) for lo, hi in blocks]))
    cfg = jaxsph.Config(dim=2, dx=dx, dt=1e-3)
    probes = jaxsph.Probes(gauge=[0.5], gauge_floor=0.0, gauge_top=top, gauge_mode=mode)
    n = x.shape[0]

    def reading(x):
        return probe_readings(probes, cfg.kernel, cfg.support_radius, dx, x, jnp.zeros_like(x),
                              jnp.full(n, RHO0), jnp.zeros(n), RHO0 * dx**2)["probe_gauge"][0]

    return reading, x


@pytest.mark.parametrize("case, blocks, top, wetted", [
    ("spray", [([0.3, 0.0], [0.7, 0.95]), ([0.4, 1.22], [0.6, 1.26])], 1.26, 0.99),
    ("jet over a box", [([0.3, 0.4], [0.7, 0.5])], 0.5, 0.1),
    # heavy: the spray case holds the same resting block, and test_tank_gauge_modes_agree_with_
    # the_fill reads both modes on a tank at rest
    pytest.param("resting water", [([0.3, 0.0], [0.7, 0.95])], 0.95, 0.95,
                 marks=pytest.mark.heavy),
])
def test_gauge_modes_on_particles(case, blocks, top, wetted):
    """The same cases made of particles (dx = 1 cm, the colour field the step computes): the
    top reads 1.26 m and 0.5 m, the wetted length 0.95 + 0.04 m and 0.1 m, within a
    tenth of dx. Both are differentiable in the particles' positions: finite gradients,
    and lifting the water clear of the floor by ε moves the top by about ε (1.15: the
    linear interpolation between samples), the wetted length not at all — as central
    differences say."""
    up = jnp.array([0.0, 1.0])
    for mode, want in (("top", top), ("wetted", wetted)):
        reading, x = _lattice_gauge(blocks, mode)
        got, grad = jax.value_and_grad(reading)(x)
        assert abs(float(got) - want) < 0.1 * 0.01, (case, mode, float(got), want)
        assert np.all(np.isfinite(grad)) and np.any(np.asarray(grad) != 0.0), (case, mode)
        if mode == "top" or case == "jet over a box":  # (the floor's sample c ≈ ½ is a kink)
            lift = float(jnp.sum(grad[:, 1]))  # d reading / d ε for x + ε·ŷ
            eps = 1e-5
            fd = float(reading(x + eps * up) - reading(x - eps * up)) / (2 * eps)
            assert abs(lift - fd) < 0.01 * max(1.0, abs(fd)), (case, mode, lift, fd)
            assert abs(lift - (1.15 if mode == "top" else 0.0)) < 0.05, (case, mode, lift)


@pytest.mark.heavy  # 19 s: probes are observables like the wheel's ω,
# whose AD = FD runs by default; the probes' values are checked by default above
def test_grad_of_probe_series_matches_finite_differences():
    case = jaxsph.dambreak(dim=2, dx=0.1, viscosity=1e-3)
    probed = jaxsph.with_probes(case, jaxsph.Probes(pressure=[(0.5, 0.3)],
                                                    velocity=[(0.5, 1.0)], gauge=[0.5]))

    def series(params):
        _, obs = jaxsph.rollout(probed, params, n_steps=20)
        return jnp.stack([jnp.mean(obs.probe_pressure[-5:, 0]),
                          jnp.mean(obs.probe_gauge[-5:, 0]),
                          jnp.mean(obs.probe_velocity[-5:, 0, 1])])

    ad = np.asarray(jax.jacrev(series)(probed.params).stiffness)
    k = probed.params.stiffness
    # a small step: at 1e-5·k a particle's hard clamp p = k·max(ρ/ρ0 − 1, 0) switches
    # within ±h and FD is off by 2e-4; at 1e-6 FD and AD agree to 1e-9
    h = 1e-6 * float(k)
    up = series(dataclasses.replace(probed.params, stiffness=k + h))
    down = series(dataclasses.replace(probed.params, stiffness=k - h))
    fd = np.asarray((up - down) / (2 * h))
    assert np.all(np.isfinite(ad)) and np.all(ad != 0.0), ad
    np.testing.assert_allclose(ad, fd, rtol=1e-5)


def test_probe_input_errors():
    case = jaxsph.hydrostatic_tank(dim=2, dx=0.1, width=0.5, fill=0.5)
    with pytest.raises(ValueError, match=r"pressure\[0\].*outside the tank"):
        jaxsph.with_probes(case, jaxsph.Probes(pressure=[(0.25, 2.0)]))
    with pytest.raises(ValueError, match=r"gauge\[1\]=\[0.2, 0.3\] has 2 coordinates"):
        jaxsph.with_probes(case, jaxsph.Probes(gauge=[0.1, (0.2, 0.3)]))
    with pytest.raises(ValueError, match="gauge_mode='height': choose one of wetted, top"):
        jaxsph.Probes(gauge=[0.2], gauge_mode="height")
    with pytest.raises(ValueError, match=r"velocity\[0\].*finite"):
        jaxsph.Probes(velocity=[(0.1, float("nan"))])
    with pytest.raises(ValueError, match="gauge_floor and gauge_top"):
        jaxsph.Config(dim=2, dx=0.1, dt=1e-3, probes=jaxsph.Probes(gauge=[0.2]))
    cfg = jaxsph.Config(dim=2, dx=0.1, dt=1e-3, probes=jaxsph.Probes(gauge=[0.2],
                                                                     gauge_floor=0.0,
                                                                     gauge_top=1.0,
                                                                     gauge_mode="top"))
    assert jaxsph.Config.from_dict(cfg.to_dict()) == cfg
    np.testing.assert_allclose(jaxsph.wall_probe([1.0, 0.2], [-2.0, 0.0], 0.02), [0.99, 0.2])


SCENE = """
[scene]
builder = "hydrostatic_tank"
dx = 0.1
[column]
width = 0.5
fill = 0.5
[numerics]
boundary_pressure = "mirror"
[probes]
pressure = [[0.25, 0.2], [0.25, 0.05]]
gauge = [0.25]
"""


def test_scene_file_probes_and_boundary_pressure():
    case = scenefile.parse_scene(SCENE).build()
    assert case.config.boundary_pressure == "mirror"
    assert case.config.probes == jaxsph.Probes(pressure=[(0.25, 0.2), (0.25, 0.05)],
                                               gauge=[0.25], gauge_floor=0.0,
                                               gauge_top=case.geometry["tank_upper"][1])
    top = scenefile.parse_scene(SCENE + 'gauge_mode = "Top"\n').build()
    assert top.config.probes == dataclasses.replace(case.config.probes, gauge_mode="top")
    with pytest.raises(ValueError, match=r"gauge_mode='tallest' is not allowed: choose one "
                                         r"of wetted, top"):
        scenefile.parse_scene(SCENE + 'gauge_mode = "tallest"\n')
    plain = scenefile.parse_scene(SCENE.split("[probes]")[0]).build()
    assert plain.config.probes is None and plain.config.boundary_pressure == "mirror"
    with pytest.raises(ValueError, match=r"\[probes\].*unknown key 'height'"):
        scenefile.parse_scene(SCENE + "height = 1.0\n")
    with pytest.raises(ValueError, match=r"pressure=.*must be a list of points"):
        scenefile.parse_scene(SCENE.replace("[[0.25, 0.2], [0.25, 0.05]]", '"here"'))
    with pytest.raises(ValueError, match="outside the tank"):
        scenefile.parse_scene(SCENE.replace("gauge = [0.25]", "gauge = [3.0]")).build()


@pytest.mark.parametrize("flag, want", [([], "akinci"), (["--boundary-pressure", "mirror"],
                                                         "mirror")])
def test_boundary_pressure_flag_reaches_config(flag, want):
    parser = argparse.ArgumentParser()
    scenefile.add_arguments(parser)  # the flags of `jaxsph run`
    args = parser.parse_args(["--dx", "0.1", *flag])
    scene = scenefile.load_scene("hydrostatic_tank").with_overrides(scenefile.overrides(args))
    assert scene.build().config.boundary_pressure == want


def test_cli_probe_flag_errors(capsys):
    assert cli.main(["run", "hydrostatic_tank", "--dx", "0.1", "--no-plot",
                     "--probe-pressure", "0.25", "0.2", "0.1"]) == 2
    assert "pressure[0]=[0.25, 0.2, 0.1] has 3 coordinates" in capsys.readouterr().err
    assert cli.main(["run", "hydrostatic_tank", "--dx", "0.1", "--no-plot",
                     "--probe-gauge", "7.0"]) == 2
    assert "gauge[0]=[7.0] lies outside the tank" in capsys.readouterr().err
    assert cli.main(["run", "hydrostatic_tank", "--dx", "0.1", "--no-plot",
                     "--probe-gauge", "0.2", "--probe-gauge-mode", "highest"]) == 2
    assert ("--probe-gauge-mode: probe_gauge_mode='highest' is not allowed: choose one of "
            "wetted, top") in capsys.readouterr().err
