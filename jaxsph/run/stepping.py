"""Fixed vs adaptive stepping for ``simulate``: ``FixedStep(dt)`` / ``AdaptiveStep(dt_max)``,
built once from a case's config (``stepping_of``), answer every question the driver asks
that depends on it — start time, whether the run ends, the chunk and frame schedule, the
progress bar, the blow-up message's dt, the summary's extras — and a ``Schedule`` holds
the numbers of one run."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..core.config import positive_float

#: The last step a run can reach: ``State.step`` is an int32.
MAX_STEP = 2**31 - 1

#: A request of ``Schedule.requests``: write a frame of the state now.
FRAME = "frame"


@dataclasses.dataclass(frozen=True)
class Schedule:
    """The numbers of one run (times in s, steps as ints).

    Attributes:
        stepping: ``FixedStep`` or ``AdaptiveStep``.
        start_step: the start state's step.
        n_steps: fixed: steps to run (to the step nearest ``t_end``); adaptive: the fewest
            the run can take (each step is at most dt_max).
        chunk: steps per jitted chunk (``Config.chunk_length``).
        every: steps between frames (adaptive: frames every ``every·dt_max`` s).
        origin: frames go at steps ``origin + k·every`` (fixed).
        t_start, t_end: the start and end time.
        t_origin: adaptive: frames go at ``t_origin + k·every·dt_max``.
        time_dtype: the state's time dtype (adaptive steps land on frame times of it).
    """

    stepping: object
    start_step: int
    n_steps: int
    chunk: int
    every: int
    origin: int
    t_start: float
    t_end: float
    t_origin: float
    time_dtype: object

    def requests(self, now):
        """What to do, in order: ``(length, t_stop)`` (run a chunk of ``length`` steps, to
        ``t_stop`` s at most: adaptive; None: fixed) or ``FRAME``; ``now()`` is the current
        state's time (s)."""
        return self.stepping.requests(self, now)

    @property
    def t_last(self) -> float:
        """The time the run ends at, as the state's time dtype has it (s)."""
        return float(np.asarray(self.t_end, self.time_dtype))

    @property
    def metadata(self) -> dict:
        """The schedule's part of the file's ``/parameters`` 'extra' (what ``resume`` reads)."""
        return {"t_end": self.t_end, "frame_every": self.every, "frame_origin": self.origin,
                **self.stepping.metadata(self)}


def schedule(stepping, config, state, t_end, frame_every=None, frame_origin=None,
             frame_origin_time=None) -> Schedule:
    """The ``Schedule`` of a run of ``state`` to ``t_end`` (s), checked: ValueError if
    ``t_end`` is not after the start or passes the int32 step counter, or for a bad
    ``frame_every`` (see ``simulate``)."""
    t_end = positive_float("t_end", t_end, "the simulated end time in seconds")
    start_step, chunk = int(state.step), config.chunk_length
    t_start = stepping.start_time(state)
    if not stepping.ends(t_end, t_start, state.time.dtype):
        raise ValueError(f"t_end={t_end:g} s is not after the start state's time {t_start:g} s")
    # Adaptive runs take at least this many steps (each at most dt): the guards use it.
    n_steps = max(1, int(round((t_end - t_start) / config.dt)))  # the step nearest t_end
    if start_step + n_steps > MAX_STEP:
        raise ValueError(f"t_end={t_end:g} s at dt={config.dt:.3g} s is {n_steps:.3g} steps, "
                         f"beyond the step counter's {MAX_STEP} (int32): lower t_end or raise dt")
    every = frame_interval(math.ceil(n_steps / chunk), chunk, frame_every,
                           whole_chunks=stepping.whole_chunks)
    return Schedule(
        stepping=stepping, start_step=start_step, n_steps=n_steps, chunk=chunk, every=every,
        origin=start_step if frame_origin is None else int(frame_origin), t_start=t_start,
        t_end=t_end, t_origin=t_start if frame_origin_time is None else float(frame_origin_time),
        time_dtype=state.time.dtype)


@dataclasses.dataclass(frozen=True)
class FixedStep:
    """Every step is ``dt`` (s): time = step·dt, chunks of ``chunk_length`` steps, frames
    every ``every`` steps (between chunks) and at the end; the bar counts steps."""

    dt: float
    whole_chunks = True  # frames go between chunks: ``every`` is a multiple of the chunk

    def start_time(self, state) -> float:
        return int(state.step) * self.dt  # time is step·dt, as the step computes it

    def ends(self, t_end: float, t_start: float, time_dtype) -> bool:
        return t_end > t_start

    def metadata(self, schedule: Schedule) -> dict:
        return {}

    def requests(self, schedule: Schedule, now):
        s = schedule
        lengths = chunk_lengths(s.start_step, s.origin, s.n_steps, s.chunk)
        step = s.start_step
        for c, length in enumerate(lengths):
            yield length, None
            step += length  # a chunk takes all its steps (or the run stops)
            if (step - s.origin) % s.every == 0 or c == len(lengths) - 1:
                yield FRAME  # every `every` steps, and always the final state

    def bar_options(self, schedule: Schedule) -> dict:
        return {"total": schedule.n_steps, "unit": "step"}

    def advance(self, bar, schedule: Schedule, taken: int, now: float) -> None:
        bar.update(taken)

    def trim(self, obs: dict, length: int):
        """``(obs, steps taken)`` of a chunk: all of them; ``obs`` gains 'time_step' (dt)."""
        obs["time_step"] = np.full(length, self.dt)
        return obs, length

    def dt_note(self, obs: dict, i: int) -> str:
        """The blow-up message's words after 'Lower dt (now … s' for the step ``i``."""
        return "), "

    def summary(self, observables, previous: int) -> dict:
        return {}


@dataclasses.dataclass(frozen=True)
class AdaptiveStep:
    """Each step's dt (s) from the state, at most ``dt_max``: chunks of ``chunk_length``
    steps run until each frame time (``frame_times``: where a fixed-step run has its
    frames, and ``t_end``), the step that would pass it landing on it exactly; the bar
    counts simulated seconds."""

    dt_max: float
    whole_chunks = False  # frames go at times, not steps

    def start_time(self, state) -> float:
        return float(state.time)

    def ends(self, t_end: float, t_start: float, time_dtype) -> bool:
        return float(np.asarray(t_end, time_dtype)) > t_start

    def metadata(self, schedule: Schedule) -> dict:
        return {"frame_origin_time": schedule.t_origin}

    def requests(self, schedule: Schedule, now):
        s = schedule
        for t_stop in frame_times(now(), s.t_origin, s.every * self.dt_max, s.t_end,
                                  self.dt_max, s.time_dtype):
            while now() != t_stop:
                before = now()
                yield s.chunk, t_stop
                if now() == before:  # pragma: no cover - a bug, not a run
                    raise RuntimeError(f"no step was taken towards t = {t_stop!r} s from "
                                       f"t = {before!r} s")
            yield FRAME

    def bar_options(self, schedule: Schedule) -> dict:
        # The steps are not known in advance: the bar counts simulated seconds.
        return {"total": round(schedule.t_end - schedule.t_start, 9), "unit": "s",
                "bar_format": "{l_bar}{bar}| {n:.4g}/{total:.4g} s [{elapsed}<{remaining}, "
                              "{rate_fmt}{postfix}]"}

    def advance(self, bar, schedule: Schedule, taken: int, now: float) -> None:
        # the simulated seconds so far, never past the total: float32 times land a little
        # beyond t_end, and tqdm warns about a bar over 100 %
        total = round(schedule.t_end - schedule.t_start, 9)
        bar.n = total if now >= schedule.t_last else min(total, round(now - schedule.t_start, 9))
        bar.update(0)

    def trim(self, obs: dict, length: int):
        """``(obs, steps taken)`` of a chunk: the steps after ``t_stop`` did nothing
        (``time_step`` 0) and are dropped."""
        taken = int(np.count_nonzero(obs["time_step"] > 0))
        return {k: v[:taken] for k, v in obs.items()}, taken

    def dt_note(self, obs: dict, i: int) -> str:
        return f", adaptive: {float(obs['time_step'][i]):.3g} s at this step), "

    def summary(self, observables, previous: int) -> dict:
        done = int(observables["step"].size)
        dts = observables["time_step"][previous:] if done > previous else np.zeros(1)
        return {"time_step": "adaptive", "dt_min_s": float(np.min(dts)),
                "dt_mean_s": float(np.mean(dts))}


def stepping_of(config) -> FixedStep | AdaptiveStep:
    """The stepping of ``config``: ``AdaptiveStep(config.dt)`` with
    ``time_step='adaptive'`` (dt is the largest step), else ``FixedStep(config.dt)``."""
    return AdaptiveStep(config.dt) if config.adaptive else FixedStep(config.dt)


def frame_interval(n_chunks: int, chunk: int, frame_every: int | None,
                   whole_chunks: bool = True) -> int:
    """Steps between frames: ``frame_every``, or ≈ 50 frames in ``n_chunks`` chunks.
    ``whole_chunks``: it must be a multiple of ``chunk`` (fixed steps: frames go between
    chunks; adaptive runs put frames at times, not steps)."""
    if frame_every is None:
        return chunk * max(1, round(n_chunks / 50))  # ~50 frames per run
    if int(frame_every) != frame_every or frame_every < 1:
        raise ValueError(f"frame_every={frame_every!r} must be a positive number of steps")
    if whole_chunks and frame_every % chunk:
        raise ValueError(
            f"frame_every={frame_every} must be a multiple of the chunk length {chunk} "
            f"(frames are written between jitted chunks): use frame_every="
            f"{chunk * max(1, round(frame_every / chunk))}, or keep frames every "
            f"{frame_every} steps with chunks as long, chunk_length={int(frame_every)} (a builder "
            f"keyword or --chunk-length; a fit from this trajectory wants frames that close)")
    return int(frame_every)


def chunk_lengths(start: int, origin: int, n_steps: int, chunk: int) -> list[int]:
    """Lengths of the chunks from step ``start`` for ``n_steps`` steps: chunk boundaries at
    ``origin + k·chunk`` (so a resumed run repeats the uninterrupted one's), a shorter last
    chunk to end exactly at the last step."""
    lengths, done = [], 0
    lead = (origin - start) % chunk
    if lead:
        lengths.append(min(lead, n_steps))
        done = lengths[0]
    full, rest = divmod(n_steps - done, chunk)
    return lengths + [chunk] * full + ([rest] if rest else [])


def frame_times(t_start: float, t_origin: float, interval: float, t_end: float,
                dt_max: float, dtype):
    """The frame times of an adaptive run after ``t_start`` (s), as floats of ``dtype``
    (the state's time dtype, so that a step can land on them exactly):
    ``t_origin + k·interval`` (computed afresh from k each time, so a run resumed from any
    frame gets the same ones), then ``t_end``; a grid time within dt_max/2 before
    ``t_end`` is left out (no sliver of a last segment)."""
    def cast(t):
        return float(np.asarray(t, dtype))

    k = max(0, math.floor((t_start - t_origin) / interval))
    while k > 0 and cast(t_origin + (k - 1) * interval) > t_start:
        k -= 1
    while cast(t_origin + k * interval) <= t_start:
        k += 1
    end = cast(t_end)
    while True:
        t = cast(t_origin + k * interval)
        if t > end - 0.5 * dt_max:
            yield end
            return
        yield t
        k += 1
