"""``fit`` says why it stopped: ``FitResult.stop_reason`` / ``stop_message``, the last line
of its progress output, and the time its rejected Gauss–Newton steps took.

One tiny twin (coarse 2D waterwheel, 200 fluid particles, float64 from conftest): a
reference written by ``simulate`` with frames every 10 steps (the wheel first turns at step
62), fitted on three one-frame segments. The Gauss–Newton fits share one compiled program
per fitted name; the Adam ones one small dam break.
"""
import dataclasses

import jax.numpy as jnp
import pytest

import jaxsph
from conftest import once_for_all_workers
from jaxsph.run.fit import GN_TRIALS, STOP_REASONS

NU = 0.02
FRICTION = 20.0  # N·m·s per m (the builder's default is 0: nothing to fit)
K = 10  # segment steps (one frame interval)
TURNING = (5, 6, 7)  # frames 50…70 steps: the segments see the wheel turn
AT_REST = (3, 4, 5)  # frames 30…50 steps: segments end at step 60, before the wheel turns


def twin_case():
    return jaxsph.waterwheel(dim=2, dx=0.1, viscosity=NU, wheel_friction=FRICTION,
                             chunk_length=K)


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    """The case, and its reference written once for both xdist workers (the module's tests
    land on both: the second ~3.5 s simulate is saved)."""
    folder = once_for_all_workers(
        tmp_path_factory, "fit_stops_reference",
        lambda f: jaxsph.simulate(twin_case(), t_end=0.37, out=f / "reference.h5",
                                  frame_every=K, progress=False))
    return twin_case(), folder / "reference.h5"


def last_line(capsys):
    """The last line ``fit`` printed (tqdm.write: stdout; the bar itself is on stderr)."""
    return capsys.readouterr().out.strip().splitlines()[-1]


def test_gauss_newton_says_it_converged(twin, capsys):
    case, path = twin
    init = dataclasses.replace(case.params, viscosity=case.params.viscosity * 3)
    res = jaxsph.fit_reference(case, path, init=init, names=("viscosity",), segment_steps=K,
                     start_frames=TURNING, check_horizon=False)
    out = capsys.readouterr().out
    assert res.stop_reason == "converged" and res.stop_reason in STOP_REASONS
    # stopped on the step it took, or before evaluating one that would move less
    assert res.stop_message.startswith(("converged: the last step moved no log-parameter",
                                        "converged: the next step would move no log-"))
    assert "(< 1e-06)" in res.stop_message and "Gauss–Newton steps" in res.stop_message
    # the segment plan comes first, the stop sentence last
    assert out.startswith("fit: 3 segments of 10 steps (segment_steps given; frames every 10")
    assert out.strip().splitlines()[-1].startswith(f"fit: {res.stop_message} (")
    assert abs(float(res.params.viscosity) / NU - 1) < 1e-6
    assert res.rejected_seconds >= 0.0 and res.evaluations >= len(res.loss)
    assert "stopped: converged" in repr(res) and res.stop_message in repr(res)


def test_one_iteration_stops_on_the_budget(twin, capsys):
    case, path = twin
    init = dataclasses.replace(case.params, viscosity=case.params.viscosity * 3)
    res = jaxsph.fit_reference(case, path, init=init, names=("viscosity",), segment_steps=K,
                     start_frames=TURNING, check_horizon=False, iterations=1)
    assert res.stop_reason == "iterations" and len(res.loss) == 2
    assert res.stop_message.startswith("iterations exhausted: 1 Gauss–Newton step "
                                       "(iterations=1)")
    assert last_line(capsys).startswith(f"fit: {res.stop_message} (")


def test_adam_stops_on_the_budget_or_the_tolerance(capsys):
    case = jaxsph.dambreak(dim=2, dx=0.1, viscosity=1e-3)
    true = dataclasses.replace(case.params, viscosity=jnp.asarray(2e-2))
    n = 10
    _, obs = jaxsph.rollout(case, true, n, checkpoint=False)
    targets = {"kinetic_energy": obs.kinetic_energy}
    init = dataclasses.replace(true, viscosity=true.viscosity * 3.0)
    res = jaxsph.fit(case, targets, n, init=init, names=("viscosity",), iterations=1)
    assert res.stop_reason == "iterations" and res.evaluations == 1
    assert res.stop_message.startswith("iterations exhausted: all 1 optimiser steps taken")
    assert res.rejected_seconds == 0.0 and res.rejected == 0
    line = last_line(capsys)
    assert line.startswith(f"fit: {res.stop_message} (") and "rejected" not in line
    # a tolerance above the start loss: met at once, the same compiled loss
    res = jaxsph.fit(case, targets, n, init=init, names=("viscosity",), iterations=5,
                     tolerance=1e9)
    assert res.stop_reason == "tolerance" and len(res.loss) == 1
    assert res.stop_message.endswith("<= tolerance 1e+09 at iteration 0 of 5")
    assert last_line(capsys).startswith(f"fit: {res.stop_message} (")
    assert "stopped: tolerance" in repr(res)


def test_no_damped_step_when_the_residuals_ignore_the_parameter(twin, capsys):
    """The wheel's friction torque c_f·ω is 0 until the wheel turns: on segments that end
    before it does, the residuals do not depend on c_f at all (an exactly zero Jacobian),
    so every damped step is the zero step, none lowers the loss, and the fit says so
    instead of reporting convergence. Scored on the velocities alone: ω is 0 over these
    segments, which the fit refuses to score."""
    case, path = twin
    init = dataclasses.replace(case.params, wheel_friction=case.params.wheel_friction * 2)
    res = jaxsph.fit_reference(case, path, init=init, names=("wheel_friction",),
                     quantities=["velocity"], segment_steps=K, start_frames=AT_REST,
                     check_horizon=False)
    assert res.stop_reason == "no_damped_step"
    assert res.stop_message.startswith("no damped step lowered the loss")
    assert f"all {GN_TRIALS} trials were rejected" in res.stop_message
    assert "do not depend on wheel_friction" in res.stop_message
    assert res.rejected == GN_TRIALS and res.evaluations == GN_TRIALS + 1
    assert 0.0 < res.rejected_seconds <= res.wall_time_s
    assert float(res.params.wheel_friction) == float(init.wheel_friction)
    line = last_line(capsys)
    assert line.startswith(f"fit: {res.stop_message} (")
    assert f"s of it on {GN_TRIALS} rejected steps)" in line
