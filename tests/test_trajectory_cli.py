"""H5MD trajectory layout, reader, the `jaxsph` command line."""
import json
import subprocess
import sys

import h5py
import numpy as np

import jaxsph
from jaxsph.cli import main


def test_simulate_writes_h5md_layout(tmp_path):
    case = jaxsph.dambreak(dim=2, dx=0.1, chunk_length=10)
    out = tmp_path / "run.h5"
    result = jaxsph.simulate(case, t_end=40 * case.config.dt, out=out, frame_every=20,
                             progress=False)
    assert result.summary["steps"] == 40
    with h5py.File(out, "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/creator"].attrs["name"] == "jaxsph"
        n, d = case.n_fluid, 2
        for name, shape in (("position", (3, n, d)), ("velocity", (3, n, d)),
                            ("density", (3, n)), ("pressure", (3, n))):
            g = f[f"particles/fluid/{name}"]
            assert g["value"].shape == shape
            assert list(g["step"][()]) == [0, 20, 40]
        box = f["particles/fluid/box"]
        assert box.attrs["dimension"] == 2
        assert [b.decode() for b in box.attrs["boundary"]] == ["none", "none"]
        assert f["particles/boundary/position"].shape == (case.n_boundary, 2)
        for name in ("density_error_mean", "density_error_max", "kinetic_energy"):
            assert f[f"observables/{name}/value"].shape == (40,)
            assert list(f[f"observables/{name}/step"][:3]) == [1, 2, 3]
        par = f["parameters"].attrs
        assert json.loads(par["config"])["dt"] == case.config.dt
        assert json.loads(par["params"])["stiffness"] == float(case.params.stiffness)
        assert json.loads(par["scenario"])["name"] == "dambreak"

    traj = jaxsph.read_trajectory(out)
    assert traj.n_frames == 3
    last = traj.frame(-1)
    np.testing.assert_array_equal(last["position"], np.asarray(result.state.fluid.x))
    np.testing.assert_array_equal(last["pressure"], np.asarray(result.state.fluid.p))
    assert last["step"] == 40
    np.testing.assert_allclose(traj.times, [0, 20 * case.config.dt, 40 * case.config.dt])
    # The stored config and params re-create the run exactly.
    cfg = jaxsph.Config.from_dict(traj.config)
    assert cfg == case.config
    _, _, ke = traj.observable("kinetic_energy")
    np.testing.assert_allclose(ke, result.observables["kinetic_energy"])


def test_reader_rejects_other_files(tmp_path):
    import pytest

    bad = tmp_path / "x.h5"
    with h5py.File(bad, "w") as f:
        f["a"] = 1
    with pytest.raises(ValueError, match="not a jaxsph H5MD trajectory"):
        jaxsph.read_trajectory(bad)
    with pytest.raises(FileNotFoundError):
        jaxsph.read_trajectory(tmp_path / "missing.h5")
    txt = tmp_path / "t.h5"
    txt.write_text("hello")
    with pytest.raises(OSError, match="cannot read"):
        jaxsph.read_trajectory(txt)


def test_cli_run_and_info(tmp_path, capsys):
    out = tmp_path / "db.h5"
    rc = main(["run", "dambreak", "--dim", "2", "--dx", "0.1", "--t-end", "0.1",
               "--out", str(out), "--quiet", "--iterations", "5", "--viscosity", "1e-5"])
    assert rc == 0
    text = capsys.readouterr().out
    for word in ("fluid particles", "steps", "wall", "particle-steps/s", "density error mean",
                 "the worst particle at the worst step"):
        assert word in text
    assert out.exists() and (tmp_path / "db.png").stat().st_size > 10_000
    assert (tmp_path / "db_front.png").exists()
    traj = jaxsph.read_trajectory(out)
    assert traj.config["solver"]["iterations"] == 5
    assert traj.params["viscosity"] == 1e-5
    assert main(["info", str(out)]) == 0
    info = capsys.readouterr().out
    assert "frames:" in info and "particles:" in info and "viscosity" in info


def test_cli_bad_input_prints_message_not_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "jaxsph.cli", "run", "dambreak", "--dx", "-1",
         "--out", str(tmp_path / "x.h5")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "dx=-1.0" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "jaxsph.cli", "info", str(tmp_path / "nope.h5")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "does not exist" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_final_state_is_always_a_frame(tmp_path):
    case = jaxsph.dambreak(dim=2, dx=0.1, chunk_length=10)
    out = tmp_path / "r.h5"
    result = jaxsph.simulate(case, t_end=50 * case.config.dt, out=out, frame_every=20,
                             progress=False)
    traj = jaxsph.read_trajectory(out)
    assert list(traj.steps) == [0, 20, 40, 50]
    np.testing.assert_array_equal(traj.frame(-1)["position"], np.asarray(result.state.fluid.x))


def test_stored_metadata_repeats_the_run(tmp_path):
    case = jaxsph.dambreak(dim=2, dx=0.1, chunk_length=10, viscosity=2e-3, iterations=4)
    out = tmp_path / "r.h5"
    first = jaxsph.simulate(case, t_end=30 * case.config.dt, out=out, progress=False)
    traj = jaxsph.read_trajectory(out)
    again = jaxsph.rebuild_case(traj.scenario, traj.config, traj.params)
    assert again.config == case.config
    second = jaxsph.simulate(again, t_end=30 * case.config.dt, progress=False)
    np.testing.assert_array_equal(np.asarray(second.state.fluid.x), traj.frame(-1)["position"])
    np.testing.assert_array_equal(np.asarray(second.state.fluid.x), np.asarray(first.state.fluid.x))


def test_rebuild_from_float32_metadata():
    import jax.numpy as jnp
    import pytest

    from jaxsph.io.h5md import params_to_dict

    case = jaxsph.hydrostatic_tank(dim=2, dx=0.1, dtype=jnp.float32)
    again = jaxsph.rebuild_case(case.scenario, case.config.to_dict(), params_to_dict(case.params))
    assert again.config == case.config and again.n_fluid == case.n_fluid
    with pytest.raises(ValueError, match="cannot rebuild scenario 'x'"):
        jaxsph.rebuild_case({"name": "x"}, case.config.to_dict(), params_to_dict(case.params))
