"""One name per probe kind K (pressure, velocity, wall_pressure, gauge): ``Probes(K=…)``,
``[probes] K``, ``--probe-K``, the observable ``probe_K`` under ``/observables/probes/K``;
the gauge's old spellings (``Probes(gauges=…)``, ``[probes] gauges``, ``--gauge``, the
observable ``gauge_height``) still work with a DeprecationWarning naming the new one, and
trajectory files written before the rename still read (their gauges: mode 'top').
``Trajectory.observable_names`` is a property; calling it warns."""
import argparse
import dataclasses
import json
import warnings

import h5py
import numpy as np
import pytest

import jaxsph
from jaxsph import cli
from jaxsph.core import probes as probes_
from jaxsph.core.state import (PROBE_FIELDS, ObservableDict, ProbeObservables,
                               observable_name)
from jaxsph.io.h5md import PROBE_OBSERVABLES, ObservableNames, TrajectoryWriter
from jaxsph.scenes import scenefile
from jaxsph.viz import plotting

SCENE = """
[scene]
builder = "hydrostatic_tank"
dx = 0.1
[column]
width = 0.5
fill = 0.5
[probes]
gauge = [0.25]
"""


@pytest.fixture(scope="module")
def tank():
    return jaxsph.hydrostatic_tank(dim=2, dx=0.1, width=0.5, fill=0.5)


@pytest.fixture
def no_deprecations():
    """Fail on any DeprecationWarning: the new names must not warn."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        yield


# --------------------------------------------------------------------------- the rule
@pytest.mark.parametrize("kind", ["pressure", "velocity", "gauge"])
def test_one_name_per_probe_kind(kind):
    key = scenefile.TABLES["probes"][kind]
    assert key.name == f"probe_{kind}" and key.flag == f"--probe-{kind}"
    assert kind in {f.name for f in dataclasses.fields(jaxsph.Probes)}
    assert f"probe_{kind}" in PROBE_FIELDS
    assert f"probe_{kind}" in {f.name for f in dataclasses.fields(ProbeObservables)}
    assert PROBE_OBSERVABLES[f"probe_{kind}"] == f"probes/{kind}"


def test_wall_pressure_names():
    # wall probes are pressure probes placed dx/2 inside the fluid: read into probe_pressure
    key = scenefile.TABLES["probes"]["wall_pressure"]
    assert key.name == "probe_wall_pressure" and key.flag == "--probe-wall-pressure"
    key = scenefile.TABLES["probes"]["gauge_mode"]
    assert key.name == "probe_gauge_mode" and key.flag == "--probe-gauge-mode"
    assert key.choices == probes_.GAUGE_MODES == ("wetted", "top")


# --------------------------------------------------------------------------- Python
def test_probes_gauges_keyword_is_deprecated(no_deprecations):
    new = jaxsph.Probes(gauge=[0.2, 0.3])
    assert new.gauge == ((0.2,), (0.3,)) and new.gauge_mode == "wetted"
    with pytest.warns(DeprecationWarning, match=r"Probes\(gauges=\.\.\.\) is deprecated: use "
                                                r"Probes\(gauge=\.\.\.\)"):
        old = jaxsph.Probes(gauges=[0.2, 0.3])
    assert old == new
    with pytest.warns(DeprecationWarning, match="Probes.gauges is deprecated: use Probes.gauge"):
        assert new.gauges == new.gauge
    with pytest.raises(TypeError, match="give gauge= only"):
        jaxsph.Probes(gauge=[0.2], gauges=[0.3])
    # rebuilt from its dict, replaced, attached: no warning
    assert jaxsph.Probes(**new.to_dict()) == new
    assert dataclasses.replace(new, gauge_mode="top").gauge_mode == "top"


def test_old_observable_name_is_deprecated(tank, no_deprecations):
    assert observable_name("probe_gauge") == "probe_gauge"
    with pytest.warns(DeprecationWarning, match="'gauge_height' is deprecated: use "
                                                "'probe_gauge'"):
        assert observable_name("gauge_height") == "probe_gauge"
    probed = jaxsph.with_probes(tank, jaxsph.Probes(gauge=[0.25]))
    _, obs = jaxsph.rollout(probed, n_steps=2)
    assert obs.probe_gauge.shape == (2, 1)
    with pytest.warns(DeprecationWarning, match="use 'probe_gauge'"):
        np.testing.assert_array_equal(obs.gauge_height, obs.probe_gauge)
    logged = ObservableDict(probe_gauge=np.arange(3.0), kinetic_energy=np.zeros(3))
    assert list(logged) == ["probe_gauge", "kinetic_energy"]
    assert "gauge_height" in logged and "probe_pressure" not in logged
    with pytest.warns(DeprecationWarning, match="use 'probe_gauge'"):
        np.testing.assert_array_equal(logged["gauge_height"], np.arange(3.0))
    with pytest.raises(KeyError):
        logged["probe_pressure"]


# --------------------------------------------------------------------------- scene files
def test_scene_key_gauges_is_deprecated(no_deprecations):
    new = scenefile.parse_scene(SCENE).probes()
    with pytest.warns(DeprecationWarning, match=r"\[probes\]: gauges is deprecated: write "
                                                r"gauge = \[0.25\]"):
        old = scenefile.parse_scene(SCENE.replace("gauge =", "gauges =")).probes()
    assert old == new == jaxsph.Probes(gauge=[0.25])
    with pytest.raises(ValueError, match="gauges and gauge are the same key"):
        scenefile.parse_scene(SCENE + "gauges = [0.3]\n")
    # the old schema name in overrides (a program's with_overrides)
    scene = scenefile.parse_scene(SCENE)
    with pytest.warns(DeprecationWarning, match="'gauge' is deprecated: use 'probe_gauge'"):
        moved = scene.with_overrides({"gauge": [0.1]})
    assert moved.probes().gauge == ((0.1,),)
    assert scene.with_overrides({"probe_gauge": [0.1], "probe_gauge_mode": "top"}).probes() \
        == jaxsph.Probes(gauge=[0.1], gauge_mode="top")


def test_gauge_flag_is_deprecated(no_deprecations):
    parser = argparse.ArgumentParser()
    scenefile.add_arguments(parser)  # the flags of `jaxsph run`
    new = scenefile.overrides(parser.parse_args(["--probe-gauge", "0.2", "--probe-gauge",
                                                 "0.3", "--probe-gauge-mode", "top"]))
    assert new == {"probe_gauge": [[0.2], [0.3]], "probe_gauge_mode": "top"}
    with pytest.warns(DeprecationWarning, match="--gauge is deprecated: use --probe-gauge"):
        old = scenefile.overrides(parser.parse_args(["--gauge", "0.2", "--probe-gauge", "0.3",
                                                     "--probe-gauge-mode", "top"]))
    assert old == new
    assert "deprecated: --probe-gauge" in parser.format_help()


def test_gauge_flag_in_a_run(capsys):
    with pytest.warns(DeprecationWarning, match="--gauge is deprecated: use --probe-gauge"):
        assert cli.main(["run", "hydrostatic_tank", "--dx", "0.1", "--no-plot",
                         "--gauge", "7.0"]) == 2
    assert "gauge[0]=[7.0] lies outside the tank" in capsys.readouterr().err


# --------------------------------------------------------------------------- files
@pytest.fixture(scope="module")
def written(tank, tmp_path_factory):
    """A file of a 2-step run with a pressure probe and a gauge: (path, probed case)."""
    probed = jaxsph.with_probes(tank, jaxsph.Probes(pressure=[(0.25, 0.2)], gauge=[0.25]))
    path = tmp_path_factory.mktemp("names") / "new.h5"
    jaxsph.simulate(probed, t_end=2 * probed.config.dt, out=path, progress=False)
    return path, probed


def test_trajectory_names(written, no_deprecations):
    path, probed = written
    traj = jaxsph.read_trajectory(path)
    names = traj.observable_names  # a property, as n_frames and status are
    assert isinstance(names, list) and isinstance(names, ObservableNames)
    assert "probes/gauge" in names and "probes/pressure" in names
    assert set(names) >= {"kinetic_energy", "probes/gauge"}
    with pytest.warns(DeprecationWarning, match=r"observable_names is a property now: drop "
                                                r"the \(\)"):
        called = traj.observable_names()
    assert called == names and type(called) is list
    steps, _, heights = traj.observable("probes/gauge")
    assert heights.shape == (len(steps), 1) and len(steps) == 2
    # the field's name reads the same series; its old name too, with a warning
    np.testing.assert_array_equal(traj.observable("probe_gauge")[2], heights)
    with pytest.warns(DeprecationWarning, match="'gauge_height' is deprecated: use "
                                                "'probe_gauge'"):
        np.testing.assert_array_equal(traj.observable("gauge_height")[2], heights)
    with pytest.raises(KeyError, match="no observable 'gauge'"):
        traj.observable("gauge")
    assert traj.gauge_mode == "wetted" and traj.probes == probed.config.probes


def _as_old_file(path):
    """Rewrite ``path``'s metadata as files were written before the rename: the config's
    probes name the gauges ``gauges`` and have no mode, the gauge group no ``mode`` attr."""
    with h5py.File(path, "a") as f:
        par = f["parameters"].attrs
        config = json.loads(par["config"])
        p = config["probes"]
        p["gauges"] = p.pop("gauge")
        del p["gauge_mode"]
        par["config"] = json.dumps(config)
        gauge = f["observables/probes/gauge"]
        del gauge.attrs["mode"]
        gauge.attrs["about"] = ("water height above the floor (m): the highest point of the "
                                "vertical line at position (x in 2D, x z in 3D) where the "
                                "SPH colour field reaches 0.5")


def test_files_written_before_the_rename_still_read(written, tmp_path, no_deprecations):
    path, probed = written
    old = tmp_path / "old.h5"
    old.write_bytes(path.read_bytes())
    _as_old_file(old)
    traj = jaxsph.read_trajectory(old)
    assert "gauges" in traj.config["probes"]
    # what its gauges recorded: the highest wet point
    assert traj.gauge_mode == "top"
    assert traj.probes == dataclasses.replace(probed.config.probes, gauge_mode="top")
    config = jaxsph.Config.from_dict(traj.config)
    assert config.probes == traj.probes
    assert jaxsph.load_case(old).config.probes.gauge_mode == "top"  # a resume keeps it
    layout = plotting.probe_layout(traj)
    np.testing.assert_array_equal(layout["gauge"], [[0.25]])
    assert layout["gauge_mode"] == "top"
    assert plotting.has_probes(traj)
    png = plotting.probes_plot(traj, tmp_path / "p.png")
    assert png.is_file() and png.stat().st_size > 0
    np.testing.assert_array_equal(traj.observable("probes/gauge")[2],
                                  jaxsph.read_trajectory(path).observable("probes/gauge")[2])


def test_gauge_mode_is_recorded(tank, tmp_path, no_deprecations):
    probed = jaxsph.with_probes(tank, jaxsph.Probes(gauge=[0.25], gauge_mode="top"))
    path = tmp_path / "top.h5"
    with TrajectoryWriter(path, probed, probed.params) as w:
        w.write_frame(probed.state)
    with h5py.File(path, "r") as f:
        g = f["observables/probes/gauge"]
        assert g.attrs["mode"] == "top" and "highest point" in g.attrs["about"]
    traj = jaxsph.read_trajectory(path)
    assert traj.gauge_mode == "top" and traj.config["probes"]["gauge_mode"] == "top"
    assert jaxsph.read_trajectory(path).probes.gauge_mode == "top"
