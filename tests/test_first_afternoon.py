"""A user's first afternoon: float64 asked for without JAX's x64 mode is refused with the
line that fixes it, and ``print()`` of a ``Sensitivity`` is a few lines.

x64 is process-wide and this suite turns it on (conftest.py), so what a user sees in a
fresh interpreter is run in a subprocess; ``jax.enable_x64(False)`` gives the same
message in-process (checked below), which covers the other entry points cheaply.
"""
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

import jaxsph
from jaxsph.scenes.registry import BUILDERS
from jaxsph.scenes.numerics import X64_LINE, Numerics

FIX = 'jax.config.update("jax_enable_x64", True)'


def fresh_python(code: str, cwd, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python -c code`` in a new interpreter, x64 off as in a user's: JAX_ENABLE_X64 unset."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    env.setdefault("JAX_PLATFORMS", "cpu")
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def check_x64_message(message: str, caller: str | None = "waterwheel()"):
    assert "dtype='float64'" in message, message
    assert "x64 mode is off" in message, message
    assert FIX in [line.strip() for line in message.splitlines()], message  # alone on its line
    if caller:
        assert message.startswith(caller), message


def test_float64_without_x64_is_refused_in_a_fresh_python(tmp_path):
    """What the user typed, in a fresh interpreter: refused before anything is built, no
    JAX UserWarnings; the line from the message, run first, fixes it."""
    typed = 'import jaxsph; jaxsph.waterwheel(dim=2, dtype="float64")'
    r = fresh_python(typed, tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    err = r.stderr
    assert "UserWarning" not in err and "truncated to dtype float32" not in err, err
    raised = err[err.index("ValueError: "):].removeprefix("ValueError: ").rstrip()
    check_x64_message(raised)
    assert X64_LINE == FIX

    # In-process with jax.enable_x64(False) the message is the same: that block reproduces
    # the user's situation for this check (the other tests below rely on it).
    with jax.enable_x64(False), pytest.raises(ValueError) as info:
        jaxsph.waterwheel(dim=2, dtype="float64")
    assert str(info.value) == raised

    # The fix, as the message says it: that line first, then the same call builds float64.
    fixed = ("import jax\n" + FIX + "\nimport jaxsph\n"
             "case = jaxsph.waterwheel(dim=2, dx=0.1, dtype='float64')\n"
             "print(case.state.fluid.x.dtype, case.params.stiffness.dtype)")
    r = fresh_python(fixed, tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["float64", "float64"], r.stdout


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_every_builder_refuses_float64_without_x64(name):
    """Each builder checks first (its own defaults), by name and by NumPy/JAX dtype, and
    with the dtype inside a ``Numerics``."""
    with jax.enable_x64(False):
        for dtype in ("float64", np.float64, jax.numpy.float64):
            with pytest.raises(ValueError) as info:
                BUILDERS[name](dtype=dtype)
            check_x64_message(str(info.value), f"{name}()")
        with pytest.raises(ValueError) as info:
            BUILDERS[name](numerics=Numerics(dtype="float64"))
        check_x64_message(str(info.value), f"{name}()")


def test_other_entry_points_refuse_float64_without_x64():
    from jaxsph.core.config import Config
    from jaxsph.scenes.geometry import fluid_block, tank_walls

    with jax.enable_x64(False):
        # a scene file with dtype = "float64", built from Python (the CLI enables x64 itself)
        scene = jaxsph.load_scene("dambreak").with_overrides({"dtype": "float64"})
        for build in (scene.build, scene.estimate):
            with pytest.raises(ValueError) as info:
                build()
            check_x64_message(str(info.value), None)
        with pytest.raises(ValueError) as info:
            Numerics(dtype="float64").resolve(2, 0.1, 1.0, rest_density=1000.0)
        check_x64_message(str(info.value), None)
        cfg = Config(dim=2, dx=0.1, dt=1e-3)
        params = jaxsph.Params.create(2, stiffness=1e5)
        with pytest.raises(ValueError) as info:
            jaxsph.make_case(fluid_block([0, 0], [0.5, 0.5], 0.1), tank_walls([0, 0], [1, 1], 0.1),
                             cfg, params, tank_lower=[0, 0], tank_upper=[1, 1], v_ref=1.0,
                             dtype="float64")
        check_x64_message(str(info.value), None)
        # a Numerics is only settings: made without x64, it is refused where it builds
        settings = Numerics(dtype="float64")
        assert settings.effective_dtype == np.float32
        # float32 and the default stay allowed
        assert jaxsph.dambreak(dx=0.2, dtype="float32").state.fluid.x.dtype == np.float32
    assert settings.state_dtype == np.float64  # x64 on again (the suite's setting)


@pytest.mark.heavy  # CI time: test_cli's float64 resume starts with this very run, checked
def test_cli_float64_run_enables_x64_itself(tmp_path):
    """`jaxsph run … --dtype float64` in a fresh process: the CLI turns x64 on before the
    builder checks, so the run goes through and is stored in float64."""
    out = tmp_path / "f64.h5"
    code = ("import sys\nfrom jaxsph.cli import main\n"
            f"sys.exit(main(['run', 'dambreak', '--dx', '0.2', '--dtype', 'float64', "
            f"'--t-end', '0.02', '--no-plot', '--quiet', '--out', {str(out)!r}]))")
    r = fresh_python(code, tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "UserWarning" not in r.stderr, r.stderr
    assert jaxsph.read_trajectory(out).frame(-1)["position"].dtype == np.float64


# --------------------------------------------------------------------------- Sensitivity
def test_print_of_a_sensitivity_is_a_few_lines(capsys):
    """What the user typed: print(jaxsph.sensitivity(case, …)) of a real (tiny) run."""
    case = jaxsph.waterwheel(dim=2, dx=0.2, paddles=3, viscosity=1e-3, dtype="float64")
    n = 40
    sens = jaxsph.sensitivity(case, n_steps=n, wrt=("viscosity", "stiffness"))
    print(sens)
    text = capsys.readouterr().out
    lines = text.rstrip("\n").splitlines()
    assert len(lines) < 20 and len(text) < 2000, text
    assert repr(sens) == str(sens) == text.rstrip("\n")
    assert "array(" not in text and "[" not in text.replace("{parameter:", ""), text
    assert lines[0].startswith(f"Sensitivity: {n} steps") and "viscosity, stiffness" in lines[0]
    assert f"reference step {sens.reference_step}" in text
    for name in ("viscosity", "stiffness"):
        h = sens.horizon[name]
        row = next(line for line in lines if line.strip().startswith(f"{name}:"))
        assert ("not reached" if h is None else f"horizon {h} steps") in row, row
        assert f"median growth rate {sens.median_growth_rate(name):.3g}/s" in row, row
    assert f"trusted_steps: {sens.trusted_steps}" in text
    assert f"({n},)" in lines[-1] and "norm" in lines[-1] and "growth_rate" in lines[-1]


def test_print_of_a_run_result_is_short(tmp_path):
    """``print(jaxsph.simulate(...))`` dumped every observable array."""
    case = jaxsph.dambreak(dim=2, dx=0.2)
    result = jaxsph.simulate(case, t_end=0.05, out=tmp_path / "r.h5", progress=False)
    text = repr(result)
    assert len(text.splitlines()) <= 6 and len(text) < 1500, text
    assert "RunResult: completed" in text and "r.h5" in text and "density_error" in text


def test_frame_every_off_the_chunk_names_chunk_length(tmp_path):
    """``simulate(case, t_end, out=..., frame_every=10)`` said only 'use 50'."""
    case = jaxsph.dambreak(dim=2, dx=0.2)
    with pytest.raises(ValueError, match=r"chunk_length=10") as e:
        jaxsph.simulate(case, t_end=0.5, out=tmp_path / "r.h5", frame_every=10,
                        progress=False)
    assert "frame_every=50" in str(e.value)
    case = jaxsph.dambreak(dim=2, dx=0.2, chunk_length=10)  # the way out it names
    result = jaxsph.simulate(case, t_end=0.2, out=tmp_path / "r.h5", frame_every=10,
                             progress=False)
    assert np.all(np.diff(jaxsph.read_trajectory(result.path).steps)[:-1] == 10)


# --------------------------------------------------------------------------- the start line
@pytest.mark.parametrize("dim,dx", [(2, 0.05), (2, 0.04), (3, 0.1)])
def test_start_line_counts_the_wheel_samples_the_case_has(dim, dx):
    """`jaxsph run waterwheel` printed "218 wheel particles" where `info` and the summary
    said 200 samples (158 vs 140 at dx 0.04): the line before building now gives the
    count the built case has (the scene's estimate, which the start line prints)."""
    from jaxsph.scenes import scenefile
    scene = scenefile.load_scene("waterwheel").with_overrides({"dim": dim, "dx": dx})
    built = scene.build()
    assert scene.estimate()["n_wheel"] == built.state.wheel_body.samples.shape[0] > 0


def test_density_error_line_says_whether_it_is_acceptable(tmp_path, capsys):
    """The basic solver's "density error max 21.6 %" came without saying whether that is
    acceptable: the line now leads with the mean, judges it against the 1 % target and
    says what to change (the basic solver: use sesph)."""
    from jaxsph.cli import density_error_text, main
    ok = density_error_text({"density_error_mean": 0.0009, "density_error_max": 0.135}, "sesph")
    assert ok.startswith("density error mean 0.090% (max 13.500%") and "within the 1% target" in ok
    bad = density_error_text({"density_error_mean": 0.03, "density_error_max": 0.216}, "basic")
    assert "above the 1% target: the basic solver makes one pressure pass" in bad
    assert "raise --iterations" in density_error_text(
        {"density_error_mean": 0.03, "density_error_max": 0.2}, "sesph")
    out = tmp_path / "basic.h5"
    assert main(["run", "dambreak", "--dx", "0.1", "--t-end", "0.05", "--solver", "basic",
                 "--no-plot", "--quiet", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "density error mean" in text and "target" in text


# --------------------------------------------------------------------------- the docs' example
@pytest.mark.heavy  # ~2 min: a reverse-mode gradient, a 2-parameter sensitivity, 32 members
def test_docs_first_gradient_example_runs_as_written(tmp_path):
    """The gradient guide's first example (docs/how-to/gradients.md: its first three Python
    blocks, at full size), in a fresh Python: float64 with the x64 line, the loss inside the
    window after the impact, and its own check says the gradient can be trusted (the
    example followed none of this advice before: the last 100 of 400 steps, the wheel first
    turning at step 373, float32). tests/test_docs.py runs it by default with 4 members."""
    import re
    from pathlib import Path
    page = (Path(__file__).resolve().parents[1] / "docs" / "how-to" / "gradients.md").read_text()
    code = "\n".join(re.findall(r"```python\n(.*?)```", page, re.S)[:3])
    assert 'jax.config.update("jax_enable_x64", True)' in code and "loss=omega20" in code
    r = fresh_python(code + "\nassert hit == 140, hit\nassert sens.loss_trusted, sens\n"
                     "print('ok', float(g.viscosity), eg.gradient['viscosity'])\n", tmp_path,
                     timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.splitlines()[-1].startswith("ok ")
