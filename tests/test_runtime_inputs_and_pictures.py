"""The runtime's inputs and pictures (what the user typed): a Taylor–Green file
(no walls) plots and renders (M1); a case and params/state of different float dtypes (M3),
a state of another particle count or params as a dict (M4) get a one-line message or run;
a file without observables says so in its diagnostics picture; ``render`` does not
replace an existing movie (DL2)."""
import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.cli import main
from jaxsph.io import h5md
from jaxsph.run.checks import DtypeMismatchError
from jaxsph.viz import plotting

TG_SCENE = """\
[scene]
builder = "taylor_green"
dim = 2
dx = 0.1

[output]
t_end = 0.05
"""


def error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1 and "error" in lines[0], err
    return lines[0]


def one_line(e) -> str:
    text = str(e.value)
    assert "\n" not in text, text
    return text


# ----------------------------------------------------------------------- M1 no walls
@pytest.fixture(scope="module")
def tg(tmp_path_factory):
    """``jaxsph run tg.toml`` (pictures on, as the scene's default) in a fresh folder."""
    work = tmp_path_factory.mktemp("tg")
    (work / "tg.toml").write_text(TG_SCENE)
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(work)
        rc = main(["run", "tg.toml", "--quiet"])
    return work, rc


def test_taylor_green_run_makes_its_pictures(tg, capsys):
    work, rc = tg
    assert rc == 0
    h5 = next(work.rglob("*.h5"))
    assert h5.with_suffix(".gif").stat().st_size > 0 and h5.with_suffix(".png").exists()


def test_plot_and_render_a_file_without_walls(tg, capsys, monkeypatch):
    work, _ = tg
    monkeypatch.chdir(work)
    h5 = next(work.rglob("*.h5"))
    assert main(["plot", str(h5), "--out", "plots"]) == 0, capsys.readouterr().err
    assert main(["render", str(h5), "--out", "tg_movie.gif", "--quiet"]) == 0, \
        capsys.readouterr().err
    assert Path("tg_movie.gif").stat().st_size > 0
    # the picture shows the periodic box [0, 1]², not an empty or a degenerate one
    traj = jaxsph.read_trajectory(h5)
    fig, ax = plotting.pyplot().subplots()
    plotting.draw_frame(ax, traj, 0)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    plotting.pyplot().close(fig)
    assert x0 < 0 < 1 < x1 and x1 - x0 < 1.5 and y0 < 0 < 1 < y1


# ----------------------------------------------------------------------- cosmetic
def test_plot_of_a_file_without_observables_says_so(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    case = jaxsph.dambreak(dim=2, dx=0.2)
    with jaxsph.TrajectoryWriter("one.h5", case, case.params, extra={"t_end": 1.0}) as w:
        w.write_frame(case.state, case.neighbours)
    texts = {}
    from matplotlib.figure import Figure

    save = Figure.savefig

    def spy(fig, out, *args, **kwargs):  # what each saved picture says
        texts[Path(out).name] = [t.get_text() for ax in fig.axes for t in ax.texts]
        return save(fig, out, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", spy)
    assert main(["plot", "one.h5", "--out", "plots"]) == 0
    assert any(plotting.NO_OBSERVABLES in t for t in texts["one_diagnostics.png"]), texts
    assert Path("plots/one_diagnostics.png").stat().st_size > 0


# ----------------------------------------------------------------------- M3 dtypes
@pytest.fixture(scope="module")
def c32():
    return jaxsph.dambreak(dim=2, dx=0.2, dtype="float32")


@pytest.fixture(scope="module")
def c64():
    return jaxsph.dambreak(dim=2, dx=0.2, dtype="float64")


def test_rollout_with_params_of_another_dtype(c32, c64):
    with pytest.raises(TypeError) as e:  # also a ValueError (the CLI's one-line errors)
        jaxsph.rollout(c32, c64.params, 2)
    text = one_line(e)
    assert "float64" in text and "float32" in text and "dtype=" in text
    assert isinstance(e.value, ValueError)
    with pytest.raises(DtypeMismatchError, match="params are float32 but the case is float64"):
        jaxsph.rollout(c64, c32.params, 2)
    # one field of another dtype is named
    p = dataclasses.replace(c32.params, viscosity=np.float64(1e-3))
    with pytest.raises(DtypeMismatchError, match="params.viscosity is float64"):
        jaxsph.rollout(c32, p, 2)


def test_simulate_ensemble_and_state_of_another_dtype(c32, c64):
    with pytest.raises(DtypeMismatchError, match="float64.*float32") as e:
        jaxsph.simulate(c32, t_end=2 * c32.config.dt, params=c64.params, progress=False)
    one_line(e)
    batch = jaxsph.sweep(c64.params, viscosity=[1e-4, 1e-3])
    with pytest.raises(DtypeMismatchError, match="float64.*float32") as e:
        jaxsph.ensemble(c32, batch, 2)
    one_line(e)
    with pytest.raises(DtypeMismatchError, match="state is float64 but the case is float32"):
        jaxsph.rollout(c32, n_steps=2, state=c64.state)
    with pytest.raises(DtypeMismatchError, match="state is float32 but the case is float64"):
        jaxsph.simulate(c64, t_end=2 * c64.config.dt, state=c32.state, progress=False)
    with pytest.raises(DtypeMismatchError, match="float64"):
        jaxsph.ensemble(c32, jaxsph.sweep(c32.params, viscosity=[1e-4, 1e-3]), 2,
                        state=c64.state)


def test_weak_types_still_run_and_grad_still_works(c32):
    _, ref = jaxsph.rollout(c32, n_steps=2, checkpoint=False)
    for nu in (1e-6, jnp.asarray(1e-6)):  # a Python float, a weakly typed jnp scalar
        _, obs = jaxsph.rollout(c32, dataclasses.replace(c32.params, viscosity=nu), 2,
                                checkpoint=False)
        assert obs.kinetic_energy.dtype == jnp.float32
        np.testing.assert_array_equal(np.asarray(obs.kinetic_energy),
                                      np.asarray(ref.kinetic_energy))

    def loss(k):  # jax.grad of a Python float: a weak float64 tracer on a float32 case
        return jaxsph.rollout(c32, dataclasses.replace(c32.params, stiffness=k), 2,
                              checkpoint=False)[1].kinetic_energy[-1]

    g = jax.grad(loss)(float(c32.params.stiffness))
    assert np.isfinite(float(g))


# ----------------------------------------------------------------------- M4 counts, dicts
def test_state_of_another_particle_count(c32):
    other = jaxsph.dambreak(dim=2, dx=0.1, dtype="float32")
    with pytest.raises(ValueError) as e:
        jaxsph.rollout(c32, state=other.state, n_steps=2)
    text = one_line(e)
    assert f"{other.n_fluid} fluid particles" in text and f"{c32.n_fluid} fluid" in text
    with pytest.raises(ValueError, match=f"{other.n_fluid} fluid particles"):
        jaxsph.simulate(c32, t_end=2 * c32.config.dt, state=other.state, progress=False)
    with pytest.raises(ValueError, match="neighbours are a list for"):
        jaxsph.rollout(c32, n_steps=2, neighbours=other.neighbours)


def test_params_as_a_dict(c32):
    _, obs = jaxsph.rollout(c32, params={"viscosity": 1e-3}, n_steps=2, checkpoint=False)
    _, ref = jaxsph.rollout(c32, dataclasses.replace(c32.params, viscosity=1e-3), 2,
                            checkpoint=False)
    np.testing.assert_array_equal(np.asarray(obs.kinetic_energy), np.asarray(ref.kinetic_energy))
    with pytest.raises(ValueError, match="'viscositty' is not a Params field") as e:
        jaxsph.rollout(c32, params={"viscositty": 1e-3}, n_steps=2)
    assert "viscosity" in one_line(e).split("fields are")[1]
    with pytest.raises(TypeError, match="jaxsph.Params") as e:
        jaxsph.rollout(c32, params=[1e-3], n_steps=2)
    one_line(e)
    with pytest.raises(TypeError, match="jaxsph.sweep"):
        jaxsph.ensemble(c32, {"viscosity": [1e-4, 1e-3]}, 2)
    with pytest.raises(ValueError, match="params.gravity has shape"):
        jaxsph.rollout(c32, params={"gravity": [0.0, -9.81, 0.0]}, n_steps=2)


# ----------------------------------------------------------------------- DL2 render
@pytest.fixture(scope="module")
def small_h5(tmp_path_factory):
    out = tmp_path_factory.mktemp("movie") / "run.h5"
    assert main(["run", "dambreak", "--dx", "0.2", "--t-end", "0.02", "--out", str(out),
                 "--no-plot", "--quiet"]) == 0
    return out


def test_render_does_not_replace_an_existing_movie(small_h5, tmp_path, capsys,
                                                       monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("movie.gif").write_bytes(b"GIF89a mine")
    read = []
    monkeypatch.setattr(h5md, "read_trajectory", lambda *a, **k: read.append(a))
    assert main(["render", str(small_h5), "--out", "movie.gif", "--quiet"]) == 2
    line = error_line(capsys)
    assert "movie.gif exists" in line and "--overwrite" in line and "another --out" in line
    assert Path("movie.gif").read_bytes() == b"GIF89a mine" and not read  # nothing read


def test_animate_overwrite(small_h5, tmp_path):
    traj = jaxsph.read_trajectory(small_h5)
    out = tmp_path / "m.gif"
    out.write_bytes(b"GIF89a mine")
    with pytest.raises(FileExistsError, match="overwrite=True"):
        plotting.animate(traj, out, max_frames=2)
    with pytest.raises(FileExistsError, match="m.gif exists"):
        plotting.check_movie(out)
    assert plotting.check_movie(out, overwrite=True) == out
    assert plotting.animate(traj, out, max_frames=2, overwrite=True) == out
    assert out.read_bytes()[:6] == b"GIF89a" and out.stat().st_size > 100
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.gif"]  # nothing left aside


def test_render_overwrite_flag(small_h5, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("movie.gif").write_bytes(b"GIF89a mine")
    assert main(["render", str(small_h5), "--out", "movie.gif", "--overwrite", "--quiet"]) == 0
    assert Path("movie.gif").stat().st_size > 100


def test_run_replaces_its_own_pictures_with_overwrite(tmp_path, capsys, monkeypatch):
    """DL2: DL2: DL2: DL2: M4: M4: M3: M3: M3: M1: M1: ``jaxsph run`` writes ``<stem>.gif``: a second run with --overwrite replaces it,
    one without is refused before it runs."""
    monkeypatch.chdir(tmp_path)
    argv = ["run", "dambreak", "--dx", "0.2", "--t-end", "0.01", "--out", "r.h5", "--quiet"]
    assert main(argv) == 0 and Path("r.gif").exists()
    capsys.readouterr()
    Path("r.h5").unlink()  # only the movie is in the way now
    err = error_line(capsys) if main(argv) == 2 else "ran"
    assert "r.png, r_front.png, r.gif in" in err and "exist (pictures" in err
    assert "--overwrite" in err
    assert not Path("r.h5").exists()  # refused before the run
    assert main([*argv, "--overwrite"]) == 0
