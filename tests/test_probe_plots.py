"""Wall probes in scene files (``[probes] wall_pressure``, ``--probe-wall-pressure``), the
warning for a plain pressure probe on a wall face, and what ``jaxsph plot`` / ``render`` draw
of probes: the probe-series figure, the marks on the snapshots and the movie's colour bar;
and which frames the snapshots and the movie show (evenly in time).

One tiny run (a 0.5 m hydrostatic tank at dx = 0.1 m, ~30 steps) made by ``jaxsph run`` on a
scene file serves every plotting test."""
import contextlib
import dataclasses
import io
import warnings

import h5py
import numpy as np
import pytest

import jaxsph
from jaxsph import cli
from jaxsph.io.h5md import TrajectoryWriter
from jaxsph.scenes import scenefile
from jaxsph.viz import plotting

DX = 0.1
SCENE = """
[scene]
builder = "hydrostatic_tank"
dim = 2
dx = 0.1
[column]
width = 0.5
fill = 0.5
[params]
viscosity = 0.01
[numerics]
chunk_length = 10
boundary_pressure = "adami"  # the rule for wall loads (akinci: a warning)
[output]
t_end = 0.2
frame_every = 10
plot = false
[probes]
pressure = [[0.25, 0.25]]
wall_pressure = [[0.5, 0.2, -1.0, 0.0], [0.25, 0.0, 0.0, 2.0]]  # right wall, floor
velocity = [[0.25, 0.3]]
gauge = [0.15, 0.35]
"""
WALLS = [([0.5, 0.2], [-1.0, 0.0]), ([0.25, 0.0], [0.0, 2.0])]


def quiet_main(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main(argv)
        except SystemExit as e:  # argparse
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """(scene file, trajectory) of ``jaxsph run tank.toml``: 3 pressure probes (one in the
    bulk, two wall probes), 1 velocity probe, 2 gauges."""
    folder = tmp_path_factory.mktemp("probe_plots")
    scene = folder / "tank.toml"
    scene.write_text(SCENE)
    out = folder / "tank.h5"
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # wall probes are not on the faces
        rc, stdout, err = quiet_main(["run", str(scene), "--out", str(out), "--quiet"])
    assert rc == 0, err
    assert "probes: 3 pressure, 1 velocity, 2 gauges" in stdout
    return scene, out


@pytest.fixture(scope="module")
def tank():
    return jaxsph.hydrostatic_tank(dim=2, dx=DX, width=0.5, fill=0.5)


# --------------------------------------------------------------------------- scene key
def test_wall_probe_key_is_placed_like_wall_probe_and_recorded(run, tmp_path):
    scene, out = run
    want = [[0.25, 0.25]] + [jaxsph.wall_probe(p, n, DX) for p, n in WALLS]
    np.testing.assert_allclose(want[1:], [[0.45, 0.2], [0.25, 0.05]], atol=1e-12)
    case = scenefile.load_scene(scene).build()
    np.testing.assert_allclose(case.config.probes.pressure, want, atol=1e-12)
    traj = jaxsph.read_trajectory(out)
    np.testing.assert_allclose(traj.config["probes"]["pressure"], want, atol=1e-12)
    steps, t, p = traj.observable("probes/pressure")
    assert p.shape == (len(steps), 3) and len(steps) >= 10
    with h5py.File(out, "r") as f:
        np.testing.assert_allclose(f["observables/probes/pressure/position"][()], want,
                                   atol=1e-12)
    # the floor probe under 0.45 m of water reads about ρ g · 0.45 once the tank settles a bit
    assert 0.3 * 1000 * 9.81 * 0.45 < p[-5:, 2].mean() < 2.0 * 1000 * 9.81 * 0.45, p[-5:, 2]
    # the same probe from the flag, as a user types `jaxsph run` (the default akinci rule:
    # the run warns that wall probes want boundary_pressure = "adami")
    flagged = tmp_path / "flag.h5"
    with pytest.warns(UserWarning, match=r"wall_pressure probes .* boundary_pressure = \"adami\""):
        rc, _, err = quiet_main(["run", "hydrostatic_tank", "--dx", "0.1", "--width", "0.5",
                                 "--fill", "0.5", "--probe-wall-pressure", "0.5", "0.2", "-1",
                                 "0", "--t-end", "0.01", "--no-plot", "--out", str(flagged)])
    assert rc == 0, err
    with h5py.File(flagged, "r") as f:
        np.testing.assert_allclose(f["observables/probes/pressure/position"][()], [want[1]],
                                   atol=1e-12)


def test_wall_probes_with_the_default_rule_warn_and_name_adami():
    """Akinci's one-sided wall term leaves the first layer, which a wall probe reads,
    ~+40 % over hydrostatic at rest (adami: ~+1 %): a scene with wall probes and the
    default rule says so, and names the rule that reads wall loads."""
    text = SCENE.replace('boundary_pressure = "adami"', "")
    scene = scenefile.parse_scene(text, "tank.toml")
    with pytest.warns(UserWarning, match=r"tank\.toml: wall_pressure probes .*akinci.* "
                                         r"boundary_pressure = \"adami\""):
        case = scene.build()
    assert case.config.boundary_pressure == "akinci"


@pytest.mark.parametrize("value, message", [
    ("[[0.5, 0.2, -1.0]]", r"wall_pressure\[0\]=\[0.5, 0.2, -1.0\] has 3 numbers: give 4 "
                           r"\(x, y, nx, ny\) in 2D or 6"),
    ("[[0.5, 0.2, 0.0, 0.0]]", r"wall_pressure\[0\]=.*the normal \[0.0, 0.0\] is zero"),
    ("[[0.5, nan, -1.0, 0.0]]", r"wall_pressure\[0\]=\[0.5, nan, -1.0, 0.0\] must be finite"),
    ("[[0.5, 0.2, -1.0, 0.0], [0.0, inf, 1.0, 0.0]]", r"wall_pressure\[1\]=.*must be finite"),
    ("[0.5, 0.2, -1.0, 0.0]", r"wall_pressure=\[0.5, 0.2, -1.0, 0.0\] must be a list of wall "
                              r"probes, one list each"),
    ('"right wall"', r"wall_pressure='right wall' must be a list of wall probes"),
])
def test_wall_probe_key_bad_values(value, message):
    text = SCENE.replace("[[0.5, 0.2, -1.0, 0.0], [0.25, 0.0, 0.0, 2.0]]", value)
    with pytest.raises(ValueError, match=r"tank\.toml \[probes\]: " + message):
        scenefile.parse_scene(text, "tank.toml")


def test_wall_probe_dimension_and_flag_errors():
    # a 3D entry in a 2D scene: known once the case is built
    text = SCENE.replace("[[0.5, 0.2, -1.0, 0.0], [0.25, 0.0, 0.0, 2.0]]",
                         "[[0.5, 0.2, 0.1, -1.0, 0.0, 0.0]]")
    scene = scenefile.parse_scene(text, "tank.toml")
    with pytest.raises(ValueError, match=r"tank\.toml: wall_pressure\[0\]=.* has 6 numbers: "
                                         r"give 4 \(x, y, nx, ny\) in a 2D scene"):
        scene.build()
    # the normal pointing out of the fluid puts the probe outside the tank
    text = SCENE.replace("[[0.5, 0.2, -1.0, 0.0], [0.25, 0.0, 0.0, 2.0]]",
                         "[[0.5, 0.2, -1.0, 0.0], [0.5, 0.2, 1.0, 0.0]]")
    with pytest.raises(ValueError, match=r"wall_pressure\[1\]=\[0.5, 0.2, 1.0, 0.0\] puts its "
                                         r"probe at \[0.55, 0.2\], outside the tank"):
        scenefile.parse_scene(text, "tank.toml").build()
    rc, _, err = quiet_main(["run", "hydrostatic_tank", "--dx", "0.1", "--no-plot",
                             "--probe-wall-pressure", "0.5", "0.2", "-1"])
    assert rc == 2
    (line,) = err.strip().splitlines()
    assert "--probe-wall-pressure: probe_wall_pressure[0]=[0.5, 0.2, -1.0] has 3 numbers" in line
    rc, _, err = quiet_main(["run", "hydrostatic_tank", "--dx", "0.1", "--no-plot",
                             "--probe-wall-pressure", "0.5", "0.2", "0", "0"])
    assert rc == 2 and "the normal [0.0, 0.0] is zero" in err


# --------------------------------------------------------------------------- on-wall warning
def test_pressure_probe_on_a_wall_face_warns(tank, tmp_path):
    with pytest.warns(UserWarning, match=r"pressure\[0\]=\[0.5, 0.2\] lies exactly on the "
                                         r"wall face x = 0.5 m.*jaxsph.wall_probe\(\[0.5, 0.2\], "
                                         r"\[-1.0, 0.0\], dx\) = \[0.45, 0.2\].*wall_pressure = "
                                         r"\[\[0.5, 0.2, -1.0, 0.0\]\]"):
        jaxsph.with_probes(tank, jaxsph.Probes(pressure=[(0.5, 0.2)]))
    with pytest.warns(UserWarning, match=r"pressure\[1\]=\[0.25, 1e-12\] lies exactly on "
                                         r"the wall face y = 0 m"):
        jaxsph.with_probes(tank, jaxsph.Probes(pressure=[(0.25, 0.25), (0.25, 1e-12)]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # in the fluid, or dx/2 inside it: no warning
        jaxsph.with_probes(tank, jaxsph.Probes(
            pressure=[(0.25, 0.25), jaxsph.wall_probe([0.5, 0.2], [-1, 0], DX)],
            velocity=[(0.5, 0.2)]))  # velocity probes are not judged
    # from a scene file: the face is known when the case is built
    text = SCENE.replace("pressure = [[0.25, 0.25]]", "pressure = [[0.0, 0.3]]")
    with pytest.warns(UserWarning, match=r"pressure\[0\]=\[0.0, 0.3\] lies exactly on the wall "
                                         r"face x = 0 m.*\[1.0, 0.0\]"):
        scenefile.parse_scene(text).build()
    # a box obstacle's face: the fluid lies outside the box
    case = jaxsph.dambreak(dim=2, dx=DX, width=0.5, height=0.5, tank_length=2.0,
                           tank_height=1.0, obstacles=[{"lower": [1.0, 0.0],
                                                        "upper": [1.2, 0.3]}])
    with pytest.warns(UserWarning, match=r"wall face x = 1 m.*\[-1.0, 0.0\], dx\) = \[0.95, 0.1\]"):
        jaxsph.with_probes(case, jaxsph.Probes(pressure=[(1.0, 0.1)]))


# --------------------------------------------------------------------------- jaxsph plot
def test_jaxsph_plot_writes_the_probe_series(run, tmp_path):
    _, out = run
    rc, stdout, err = quiet_main(["plot", str(out), "--out", str(tmp_path)])
    assert rc == 0, err
    png = tmp_path / "tank_probes.png"
    assert png.is_file() and png.stat().st_size > 0
    assert f"picture: {png}" in stdout
    assert (tmp_path / "tank_snapshots.png").is_file()


def test_probe_series_figure_and_snapshot_marks(run, tmp_path, monkeypatch):
    _, out = run
    traj = jaxsph.read_trajectory(out)
    assert plotting.has_probes(traj)
    figures = []
    save = plotting.save_figure
    monkeypatch.setattr(plotting, "save_figure", lambda fig, path, **k: (figures.append(fig),
                                                                    save(fig, path, **k))[1])
    png = plotting.probes_plot(traj, tmp_path / "p.png")
    assert png.is_file() and png.stat().st_size > 0
    (fig,) = figures
    panels = [ax for ax in fig.axes if ax.get_ylabel()]
    assert [ax.get_ylabel() for ax in panels] == ["pressure [Pa]", "velocity [m/s]",
                                                  "water height [m]"]
    assert panels[-1].get_xlabel() == "t [s]"
    legends = [[t.get_text() for t in ax.get_legend().get_texts()] for ax in panels]
    assert legends[0] == ["P1 (0.25, 0.25) m", "P2 (0.45, 0.2) m", "P3 (0.25, 0.05) m"]
    assert legends[1] == ["V1 (0.25, 0.3) m: v_x", "V1 (0.25, 0.3) m: v_y"]
    assert legends[2] == ["G1 x = 0.15 m", "G2 x = 0.35 m"]
    # what the heights are: the gauge mode of the run (the default, the wetted length)
    assert panels[2].get_legend().get_title().get_text() == "wetted length"
    # the snapshots: every probe and gauge marked and labelled on each frame
    plt = plotting.pyplot()
    fig, ax = plt.subplots()
    frame = traj.frame(-1)
    plotting.draw_frame(ax, traj, -1, frame=frame)
    assert plotting.ProbeMarks(traj).draw(ax, frame) == 3 + 1 + 2
    labels = sorted(t.get_text() for t in ax.texts)
    assert labels == ["G1", "G2", "P1", "P2", "P3", "V1"]
    plt.close(fig)
    snap = plotting.snapshots(traj, tmp_path / "s.png", n=2)
    assert snap.is_file() and snap.stat().st_size > 0


def test_without_probes_plot_is_unchanged(tank, tmp_path):
    path = tmp_path / "plain.h5"
    with TrajectoryWriter(path, tank, tank.params) as w:  # one frame, no probes
        w.write_frame(tank.state)
    traj = jaxsph.read_trajectory(path)
    assert not plotting.has_probes(traj) and not plotting.ProbeMarks(traj)
    with pytest.raises(ValueError, match="holds no probe or gauge series"):
        plotting.probes_plot(traj, tmp_path / "p.png")
    rc, _, err = quiet_main(["plot", str(path), "--out", str(tmp_path / "plots")])
    assert rc == 0, err
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "plain_diagnostics.png", "plain_snapshots.png"]


# --------------------------------------------------------------------------- movie colour bar
@pytest.mark.parametrize("color_by, label", [("speed", "speed [m/s]"),
                                             ("density", "density [kg/m^D]")])
def test_render_gif_has_a_colour_bar(run, tmp_path, monkeypatch, color_by, label):
    _, out = run
    seen = []
    make = plotting.gif_writer

    def writer(fps, **kw):  # the real writer, noting what each frame's figure holds
        w = make(fps, **kw)
        grab = w.grab_frame

        def grab_frame(**k):
            seen.append([a.get_ylabel() for a in w.fig.axes])
            return grab(**k)

        w.grab_frame = grab_frame
        return w

    monkeypatch.setattr(plotting, "gif_writer", writer)
    gif = tmp_path / "m.gif"
    rc, _, err = quiet_main(["render", str(out), "--out", str(gif), "--frames", "0,-1",
                             "--color-by", color_by, "--quiet"])
    assert rc == 0, err
    assert seen == [["y [m]", label]] * 2  # the particles' axes and the bar, every frame
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 2 and im.size[0] == 630  # 7 inches at 90 dpi, as before


# --------------------------------------------------------------------------- frame choice
def test_frames_in_time():
    # the final partial chunk: a last frame 3 steps after the one before it
    assert plotting.frames_in_time([0, 50, 100, 103], 4).tolist() == [0, 1, 3]
    assert plotting.frames_in_time(np.arange(51) * 0.1, 4).tolist() == [0, 17, 33, 50]
    times = np.r_[np.arange(51) * 50.0, 2503.0]
    assert plotting.frames_in_time(times, 4).tolist() == [0, 17, 33, 51]
    # at most T frames; even with room for all, the one 3 steps before the last is dropped
    assert plotting.frames_in_time(times, 200).tolist() == list(range(50)) + [51]
    assert plotting.frames_in_time([0.0, 1.0, 2.0], 10).tolist() == [0, 1, 2]
    assert plotting.frames_in_time([0.5], 4).tolist() == [0]
    assert plotting.frames_in_time([], 4).tolist() == []
    assert plotting.frames_in_time([0.0, 1.0, 2.0], 1).tolist() == [0]  # as by index
    # nearest, ties to the earlier frame; first and last always
    assert plotting.frames_in_time([0.0, 1.0, 3.0, 4.0], 3).tolist() == [0, 1, 3]


@pytest.fixture
def partial_chunk(tank, tmp_path):
    """A trajectory whose frames are at steps 0, 50, 100 and 103 (a run whose last chunk
    was 3 steps long), the fluid lifted a little more at each, so frames differ."""
    path = tmp_path / "partial.h5"
    dt = tank.config.dt
    with TrajectoryWriter(path, tank, tank.params) as w:
        for k, step in enumerate((0, 50, 100, 103)):
            fluid = dataclasses.replace(tank.state.fluid, x=tank.state.fluid.x + 0.001 * k)
            w.write_frame(dataclasses.replace(tank.state, fluid=fluid, step=np.int32(step),
                                              time=np.float32(step * dt)))
    return jaxsph.read_trajectory(path)


def test_snapshots_and_movie_pick_frames_evenly_in_time(partial_chunk, tmp_path, monkeypatch):
    traj = partial_chunk
    assert traj.steps.tolist() == [0, 50, 100, 103]
    drawn = []
    draw = plotting.draw_frame
    monkeypatch.setattr(plotting, "draw_frame",
                        lambda ax, t, i, **k: (drawn.append(i), draw(ax, t, i, **k))[1])
    png = plotting.snapshots(traj, tmp_path / "s.png", n=4)
    assert png.is_file() and png.stat().st_size > 0
    # by index all four, the last two 3 steps apart; in time the first, the one nearest a
    # third of the run and the last (steps 0, 50, 103)
    assert drawn == [0, 1, 3]
    drawn.clear()
    gif = plotting.animate(traj, tmp_path / "m.gif", max_frames=4)
    assert drawn == [0, 1, 3]
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 3
