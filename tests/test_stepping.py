"""``run.stepping``: FixedStep/AdaptiveStep give the chunk and frame schedule ``simulate`` had
(written out here as the loops it ran), the checks of a schedule, and the stepping's
answers (bar, metadata, blow-up words, summary extras); no chunk is computed."""
import dataclasses

import numpy as np
import pytest

import jaxsph
from jaxsph.run.stepping import (FRAME, MAX_STEP, AdaptiveStep, FixedStep, chunk_lengths,
                                 frame_times, schedule, stepping_of)


@pytest.fixture(scope="module")
def fixed():
    return jaxsph.dambreak(dim=2, dx=0.1)


@pytest.fixture(scope="module")
def adaptive():
    return jaxsph.dambreak(dim=2, dx=0.1, time_step="adaptive")


def at(state, step, time=None):
    """``state`` at ``step`` (and ``time``, s)."""
    time = state.time if time is None else np.asarray(time, state.time.dtype)
    return dataclasses.replace(state, step=np.int32(step), time=time)


def fixed_loop(start, origin, n_steps, chunk, every):
    """The requests of the fixed-step loop simulate ran before the split."""
    out, step = [], start
    lengths = chunk_lengths(start, origin, n_steps, chunk)
    for c, length in enumerate(lengths):
        out.append((length, None))
        step += length
        if (step - origin) % every == 0 or c == len(lengths) - 1:
            out.append(FRAME)
    return out


def test_stepping_of_the_config(fixed, adaptive):
    assert stepping_of(fixed.config) == FixedStep(fixed.config.dt)
    assert stepping_of(adaptive.config) == AdaptiveStep(adaptive.config.dt)


@pytest.mark.parametrize("start, origin, t_steps, every", [
    (0, None, 47, 20), (0, None, 40, 10), (25, 0, 47, 20), (3, 1, 5, 10), (0, None, 2000, None)])
def test_fixed_requests_are_the_old_loop(fixed, start, origin, t_steps, every):
    config = dataclasses.replace(fixed.config, chunk_length=10)
    dt = config.dt
    plan = schedule(stepping_of(config), config, at(fixed.state, start), (start + t_steps) * dt,
                    frame_every=every, frame_origin=origin)
    assert plan.n_steps == t_steps and plan.start_step == start
    assert plan.every == (every or 10 * max(1, round(int(np.ceil(t_steps / 10)) / 50)))
    got = list(plan.requests(lambda: pytest.fail("a fixed schedule reads no time")))
    assert got == fixed_loop(start, plan.origin, t_steps, 10, plan.every)
    assert sum(r[0] for r in got if r != FRAME) == t_steps
    assert got[-1] == FRAME
    assert plan.metadata == {"t_end": (start + t_steps) * dt, "frame_every": plan.every,
                             "frame_origin": plan.origin}


def fake_run(plan, t0=0.0):
    """The frame times of ``plan``'s requests, with chunks of steps of dt_max/2 that land
    on their ``t_stop``; the number of chunks."""
    now, frames, chunks = [t0], [], 0
    for request in plan.requests(lambda: now[0]):
        if request == FRAME:
            frames.append(now[0])
            continue
        length, t_stop = request
        assert length == plan.chunk
        chunks += 1
        now[0] = min(t_stop, float(np.asarray(now[0] + length * 0.5 * plan.stepping.dt_max,
                                              plan.time_dtype)))
    return frames, chunks


def test_adaptive_requests_run_to_each_frame_time(adaptive):
    config = dataclasses.replace(adaptive.config, chunk_length=4)
    dt = config.dt
    plan = schedule(stepping_of(config), config, adaptive.state, 23.3 * dt, frame_every=5,
                    frame_origin_time=0.0)
    frames, chunks = fake_run(plan)
    assert frames == list(frame_times(0.0, 0.0, 5 * dt, 23.3 * dt, dt, plan.time_dtype))
    assert frames[-1] == plan.t_last and len(frames) == 5  # 5, 10, 15, 20 dt and t_end
    assert chunks == 3 + 3 + 3 + 3 + 2  # 2 dt per chunk: 3 to each 5 dt, 2 to the last 3.3
    assert plan.metadata["frame_origin_time"] == 0.0
    # resumed from a frame: the same frame times after it
    later = schedule(plan.stepping, config, at(adaptive.state, 100, frames[1]), 23.3 * dt,
                     frame_every=5, frame_origin_time=0.0)
    assert fake_run(later, frames[1])[0] == frames[2:]


def test_schedule_checks(fixed, adaptive):
    config, dt = fixed.config, fixed.config.dt
    with pytest.raises(ValueError, match="is not after the start state's time"):
        schedule(stepping_of(config), config, at(fixed.state, 10), 10 * dt)
    with pytest.raises(ValueError, match="beyond the step counter's"):
        schedule(stepping_of(config), config, fixed.state, (MAX_STEP + 5) * dt)
    with pytest.raises(ValueError, match="must be a multiple of the chunk length"):
        schedule(stepping_of(config), config, fixed.state, 100 * dt, frame_every=7)
    with pytest.raises(ValueError, match="must be a positive number of steps"):
        schedule(stepping_of(config), config, fixed.state, 100 * dt, frame_every=2.5)
    # adaptive frames go at times: any whole number of steps
    plan = schedule(stepping_of(adaptive.config), adaptive.config, adaptive.state,
                    100 * adaptive.config.dt, frame_every=7)
    assert plan.every == 7
    with pytest.raises(ValueError, match="t_end"):
        schedule(stepping_of(config), config, fixed.state, -1.0)


def test_the_answers_of_each_stepping(fixed):
    dt = fixed.config.dt
    plan = schedule(FixedStep(dt), fixed.config, fixed.state, 50 * dt)
    assert FixedStep(dt).bar_options(plan) == {"total": 50, "unit": "step"}
    obs, taken = FixedStep(0.01).trim({"time": np.arange(4.0)}, 4)
    assert taken == 4 and obs["time_step"].tolist() == [0.01] * 4
    assert FixedStep(0.01).dt_note(obs, 1) == "), "
    assert FixedStep(0.01).summary({"step": np.arange(3)}, 0) == {}

    step = AdaptiveStep(0.01)
    plan = dataclasses.replace(plan, stepping=step)
    bar = step.bar_options(plan)
    total = round(50 * dt, 9)
    assert bar["total"] == total and bar["unit"] == "s" and "{n:.4g}" in bar["bar_format"]
    obs, taken = step.trim({"time_step": np.array([0.01, 0.004, 0.0, 0.0]),
                            "time": np.arange(4.0)}, 4)
    assert taken == 2 and obs["time"].tolist() == [0.0, 1.0]
    assert step.dt_note(obs, 1) == ", adaptive: 0.004 s at this step), "
    observables = {"step": np.arange(5), "time_step": np.array([0.01, 0.01, 0.005, 0.002, 0.003])}
    assert step.summary(observables, 2) == {"time_step": "adaptive", "dt_min_s": 0.002,
                                            "dt_mean_s": pytest.approx(0.01 / 3)}
    assert step.summary({"step": np.arange(2), "time_step": np.ones(2)}, 2)["dt_min_s"] == 0.0

    class Bar:
        n = 0.0

        def update(self, k):
            assert k == 0

    b = Bar()
    step.advance(b, plan, 3, 20 * dt + 1e-12)
    assert b.n == round(20 * dt, 9)
    step.advance(b, plan, 3, plan.t_last + 1e-7)  # a float32 time a little past t_end
    assert b.n == total
