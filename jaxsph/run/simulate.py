"""``simulate``: the long-run driver — jitted chunks, overflow re-runs, NaN stops, frames."""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import os
import signal
import threading
import time as _time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from ..core.config import positive_float
from ..errors import SimulationError
from ..core.rigid import has_body
from ..neighbours.system import run_with_regrow
from .rollout import compiled_rollout
from ..core.state import validate_params
from ..io.h5md import TrajectoryWriter, observables_of, read_trajectory
from ..io.restart import load_case
from ..filesafety import (Busy, WriteLock, busy_message, check_output_path, check_room,
                         disk_full, lock_holder, partial_path)


#: The last step a run can reach: ``State.step`` is an int32.
MAX_STEP = 2**31 - 1


@dataclasses.dataclass
class RunResult:
    """What ``simulate`` returns.

    Attributes:
        state: final ``State``.
        observables: name → (S, ...) numpy array per step (plus 'step' and 'time'): (S,)
            scalars, (S, D) wheel force, (S, P)/(S, Q, D)/(S, G) probe readings.
        summary: particles, steps, wall time, throughput, density errors, rebuilds …
        path: the trajectory file, or None.
        neighbours: the neighbour list that goes with ``state`` (grown if the run needed
            it; ``case.neighbours`` is left as it was).
    """

    state: object
    observables: dict
    summary: dict
    path: object
    neighbours: object = None


def _frame_interval(n_chunks: int, chunk: int, frame_every: int | None,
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
            f"(frames are written between jitted chunks): use {chunk * max(1, round(frame_every / chunk))}"
        )
    return int(frame_every)


def _load_history(writer, logs, logged) -> None:
    """Put the observables already in a continued file in front of ``logs``."""
    steps = writer.observables[logged[0]][0][()]
    if not steps.size:
        return
    logs["step"].append(steps)
    logs["time"].append(writer.observables[logged[0]][1][()])
    for name in logged:
        logs[name].append(writer.observables[name][2][()])


def _holds(path) -> str:
    """What an existing file holds, in words (for the refusal to overwrite it)."""
    try:
        t = read_trajectory(path)
        return f"a jaxsph trajectory of {t.n_frames} frames (run {t.status})"
    except Exception:  # noqa: BLE001 - any unreadable file: say so, still refuse
        return f"{os.path.getsize(path)} bytes that are not a readable jaxsph trajectory"


def _exists(path) -> FileExistsError:
    return FileExistsError(f"{path} exists and holds {_holds(path)}: pass --overwrite "
                           "(overwrite=True) or choose another --out")


def check_out(out, overwrite: bool = False) -> Path:
    """Check now what ``simulate(..., out=out, overwrite=overwrite)`` checks before it runs:
    ``out`` is a possible trajectory file name (not a folder, ``.h5``, a writable folder),
    no other run writes it, and it does not exist unless ``overwrite``. Returns the Path."""
    path = check_output_path(out)
    holder = lock_holder(path)
    if holder is not None:
        raise Busy(busy_message(path, holder))
    if not overwrite and path.exists() and path.stat().st_size > 0:
        raise _exists(path)
    return path


class _Output:
    """The files a run writes, locked for the run (see ``simulate``'s ``overwrite``).

    ``target``: the trajectory asked for; ``path``: the file frames go to — ``target``, or
    with ``aside`` its ``<stem>.partial.h5``, moved onto ``target`` when the run completes.
    """

    def __init__(self, out, overwrite: bool, continue_from=None):
        self.target = check_output_path(out)
        # The lock opens the file itself, before the writer exists: make its folder first
        # (``runs/`` on a fresh clone; check_output_path said it can be made).
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self.locks = []
        try:
            self._claim(overwrite, continue_from)
        except BaseException:
            self.release()
            raise

    def _claim(self, overwrite, continue_from):
        target = self.target
        self.staging = partial_path(target)
        source = None if continue_from is None else Path(continue_from[0])
        same = source is not None and target.exists() and os.path.samefile(source, target)
        if source is not None:  # no run may write the source while it is copied
            self.locks.append(WriteLock(source, write=same))
        if same:
            n, frame = read_trajectory(source).n_frames, continue_from[1]
            last = frame in (-1, n - 1)
            if not last and not overwrite:
                raise ValueError(
                    f"resuming {source} in place from frame {frame} would drop its frames "
                    f"{frame % n + 1}…{n - 1}: pass --out NEW.h5 to write the continued run "
                    f"to a new file, or --overwrite to replace {source} once the run completes")
            self.aside = not last
        elif target.exists() and target.stat().st_size > 0:
            if not overwrite:
                check_out(target)  # Busy if a run writes it, else FileExistsError
            self.locks.append(WriteLock(target))
            self.aside = True
        else:
            try:
                self.locks.append(WriteLock(target, create="exclusive" if not target.exists()
                                            else True))
            except FileExistsError:  # another run has just created it
                holder = lock_holder(target)
                raise (Busy(busy_message(target, holder)) if holder else _exists(target)) from None
            self.aside = False
        if self.aside or source is not None:
            self.locks.append(WriteLock(self.staging, create=True))
        self.path = self.staging if self.aside else target

    def complete(self) -> None:
        if self.aside:
            os.replace(self.path, self.target)
            self.path = self.target

    def release(self) -> None:
        for lock in self.locks:
            lock.release()
        self.locks = []


def _frames_note(output, n_frames: int) -> str:
    """Where the frames of a stopped run are, for its error message."""
    if output is None:
        return ""
    where = (f"Frames 0…{n_frames - 1} are in {output.path}" if n_frames
             else f"No frame was written to {output.path}")
    if output.aside:
        where += (f" ({output.target} is unchanged; resume with jaxsph run --resume "
                  f"{output.path})")
    return where + "."


@contextlib.contextmanager
def _interrupts_between_chunks():
    """Ctrl-C (SIGINT) while a chunk computes takes effect when it is done: raised inside
    XLA (a neighbour-search callback) it would leave the runtime broken and the program
    crashing at exit. A second Ctrl-C interrupts at once. Yields ``check()``, which raises
    the pending ``KeyboardInterrupt``."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield lambda: None
        return
    pending = []

    def handler(signum, frame):
        if pending:
            raise KeyboardInterrupt
        pending.append(signum)

    def check():
        if pending:
            raise KeyboardInterrupt

    old = signal.signal(signal.SIGINT, handler)
    try:
        yield check
    finally:
        signal.signal(signal.SIGINT, old)


def _chunk_lengths(start: int, origin: int, n_steps: int, chunk: int) -> list[int]:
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


def simulate(case, t_end: float, out=None, *, frame_every: int | None = None, params=None,
             state=None, progress: bool = True, extra_metadata: dict | None = None,
             frame_origin: int | None = None, continue_from=None,
             overwrite: bool = False, frame_origin_time: float | None = None) -> RunResult:
    """Run ``case`` to time ``t_end`` (s) in jitted chunks, writing an H5MD trajectory.

    After each chunk of ``case.config.chunk_length`` steps: if the neighbour list overflowed
    it is re-allocated larger and the chunk re-run from its saved start state (no pair is
    ever dropped); if any position or velocity is NaN/inf the run stops with a
    ``SimulationError`` naming the step, after writing everything computed before it.

    The output file is locked for the run (a second run on it stops at once, naming this
    one's pid), and an existing file is never destroyed without ``overwrite``; the summary
    records how the run ended ('completed', 'interrupted', 'failed' with the reason). A full
    disk stops the run with an ``OSError`` naming the frames that are intact.

    With ``case.config.time_step='adaptive'`` the number of steps is not known in advance:
    chunks of ``chunk_length`` steps run until t_end, which the last step lands on exactly
    (the steps of the last chunk after it do nothing and are not recorded); frames go at
    the times a fixed-step run has them (every ``frame_every·dt`` seconds), each reached
    exactly the same way, and a run resumed from any frame repeats the uninterrupted one bit
    for bit. Each step's dt is the ``time_step`` observable.

    Args:
        case: from a scenario builder.
        t_end: simulated end time, s (fixed steps: the run ends at the step nearest to it;
            adaptive: exactly at it).
        out: path of the ``.h5`` trajectory, or None to keep results in memory only.
        frame_every: steps between frames (a multiple of the chunk length; default ≈ 50
            frames per run); adaptive: frames every ``frame_every·dt`` seconds, any whole
            number. The initial state is frame 0.
        params: ``Params`` (default ``case.params``).
        state: start state (default ``case.state``).
        progress: show a tqdm progress bar.
        extra_metadata: more JSON-able metadata for the file's ``/parameters``.
        frame_origin: frames go at steps ``frame_origin + k·frame_every`` (default: the
            start step).
        frame_origin_time: adaptive: frames go at times ``frame_origin_time +
            k·frame_every·dt`` (s; default: the start time).
        continue_from: ``(file, frame)``: append to that trajectory after that frame
            instead of starting a new file (what ``restart.resume`` does; ``state`` and
            ``case.neighbours`` must be that frame's).
        overwrite: if ``out`` exists (and is not the file continued in place), the run is
            written aside to ``<stem>.partial.h5`` and moved onto ``out`` only when it
            completes; if it fails, ``out`` is untouched. Without it an existing ``out``
            raises ``FileExistsError`` before anything is done.
    """
    from .checks import run_inputs
    params, state = run_inputs(case, params, state)  # types, particle counts, dtypes
    t_end = positive_float("t_end", t_end, "the simulated end time in seconds")
    params = case.params if params is None else params
    validate_params(params, case.config.dim)
    state = case.state if state is None else state
    config = case.config
    chunk = config.chunk_length
    start_step = int(state.step)
    if config.adaptive:
        t_start = float(state.time)
        ends = float(np.asarray(t_end, state.time.dtype)) > t_start
    else:
        t_start = start_step * config.dt  # time is step·dt (fixed dt), as the step computes it
        ends = t_end > t_start
    if not ends:
        raise ValueError(f"t_end={t_end:g} s is not after the start state's time {t_start:g} s")
    # Adaptive runs take at least this many steps (each at most dt): the guards use it.
    n_steps = max(1, int(round((t_end - t_start) / config.dt)))  # the step nearest t_end
    if start_step + n_steps > MAX_STEP:
        raise ValueError(f"t_end={t_end:g} s at dt={config.dt:.3g} s is {n_steps:.3g} steps, beyond "
                         f"the step counter's {MAX_STEP} (int32): lower t_end or raise dt")
    n_chunks = math.ceil(n_steps / chunk)
    every = _frame_interval(n_chunks, chunk, frame_every, whole_chunks=not config.adaptive)
    origin = start_step if frame_origin is None else int(frame_origin)
    lengths = _chunk_lengths(start_step, origin, n_steps, chunk)
    t_origin = t_start if frame_origin_time is None else float(frame_origin_time)

    output = None if out is None else _Output(out, overwrite, continue_from)
    writer = None
    # The list goes with the state from chunk to chunk (grown when a chunk overflows it);
    # the case's own list is not touched.
    nbrs = case.neighbours
    logged = tuple(observables_of(case))
    logs = {name: [] for name in ("step", "time", *logged)}
    frames_written = 0
    broken = False  # a write failed half-way: the file is left as its last flush left it
    itemsize = np.dtype(np.asarray(state.fluid.x).dtype).itemsize
    n_listed = case.n_fluid + case.state.wheel_body.n_samples
    frame_bytes = itemsize * (case.n_fluid * (2 * config.dim + 2) + 2 * n_listed * config.dim)

    def write(what, *args, nbytes=0):
        """A write to the file. A full disk stops the run with a message naming the frames
        that are intact: seen coming (``check_room``), with the summary still written;
        hit in HDF5, with the file left as after a killed run (every frame before is intact)."""
        nonlocal io_time, broken
        t_io = _time.perf_counter()
        try:
            check_room(output.path, nbytes)
            try:
                what(*args)
            except Exception as e:
                if disk_full(e):  # HDF5 holds metadata it cannot write: leave the file be
                    broken = True
                    writer.abandon()
                raise
        except Exception as e:  # noqa: BLE001 - h5py raises OSError or RuntimeError
            last = frames_written - 1
            where = (f"frames 0…{last} are intact in {output.path}" if frames_written
                     else f"nothing was written to {output.path}")
            after = f"after frame {last}" if frames_written else "before frame 0"
            unchanged = f" ({output.target} is unchanged)" if output.aside else ""
            if disk_full(e):
                raise OSError(f"disk full {after}; {where}{unchanged}: free some "
                              f"space, then continue with jaxsph run --resume {output.path}"
                              ) from None
            raise OSError(f"writing {output.path} failed {after} ({e}); "
                          f"{where}{unchanged}") from None
        io_time += _time.perf_counter() - t_io

    io_time = 0.0  # seconds spent writing frames and observables (the run waits for it)
    status, reason = "failed", None
    t_wall0 = _time.perf_counter()
    compile_time = None
    reallocations = 0
    previous = 0
    bar = None
    inflight = []  # the outputs of the chunk being computed
    stack = contextlib.ExitStack()
    try:
        interrupted = stack.enter_context(_interrupts_between_chunks())
        if output is not None:
            extra = {"t_end": t_end, "frame_every": every, "frame_origin": origin,
                     **({"frame_origin_time": t_origin} if config.adaptive else {}),
                     **(extra_metadata or {})}
            if continue_from is None:
                write(lambda: None, nbytes=2 * frame_bytes)  # room for the file and frame 0?
                writer = TrajectoryWriter(output.path, case, params, extra=extra)
                write(writer.write_frame, state, nbrs, nbytes=frame_bytes)
                frames_written = 1
            else:
                source, frame = continue_from
                writer = TrajectoryWriter.continue_from(
                    source, output.path, frame, extra=extra,
                    staging=output.path if output.aside else output.staging)
                # a file written before an observable existed goes on without it
                logged = tuple(n for n in logged if n in writer.observables)
                logs = {name: [] for name in ("step", "time", *logged)}
                _load_history(writer, logs, logged)
                frames_written = writer.n_frames
        last_frame = start_step if writer is not None else None
        previous = sum(len(v) for v in logs["step"])
        # adaptive: the steps are not known in advance, the bar counts simulated seconds
        bar = tqdm(total=round(t_end - t_start, 9) if config.adaptive else n_steps,
                   unit="s" if config.adaptive else "step", disable=not progress,
                   desc=case.scenario.get("name", "run"))

        def run_chunk(start, nb, fn):
            nonlocal compile_time
            t0 = _time.perf_counter()
            new_state, new_nbrs, obs = fn(start, nb, params)
            inflight.append((new_state, new_nbrs, obs))
            del inflight[:-1]
            jax.block_until_ready(new_state)
            if compile_time is None:
                compile_time = _time.perf_counter() - t0
            return (new_state, new_nbrs, obs), new_nbrs.overflow

        def blew_up(outputs) -> bool:
            # A blow-up (NaN, escaped particles) overflows the list as a side effect: report
            # the blow-up, not the overflow (growing would not help).
            obs = outputs[2]
            overflow = np.asarray(obs.neighbour_overflow)
            healthy = np.asarray(obs.finite) & np.asarray(obs.in_domain)
            return not healthy.all() and np.argmin(healthy) <= np.argmax(overflow)

        def run_and_log(length, t_stop=None):
            """One chunk of ``length`` steps from ``state`` (to ``t_stop`` at most: adaptive),
            re-run on overflow, its observables logged and written; stops the run on a
            blow-up. Returns the number of steps taken."""
            nonlocal state, nbrs, reallocations
            if int(state.step) + length > MAX_STEP:
                raise ValueError(f"the run reached step {int(state.step)} at t = "
                                 f"{float(state.time):.4g} s: {length} more would pass the step "
                                 f"counter's {MAX_STEP} (int32): lower t_end")
            # one jit per chunk length (at most three); retraces per capacity
            fn = compiled_rollout(config, case.neighbour_system, length)
            if t_stop is not None:
                stop = jnp.asarray(t_stop, state.time.dtype)
                fn = functools.partial(lambda f, *a: f(*a, stop), fn)
            # On overflow the chunk is re-run from its saved start with a bigger list.
            (new_state, new_nbrs, obs), _, grown = run_with_regrow(
                lambda nb: run_chunk(state, nb, fn), case.neighbour_system, nbrs, state,
                accept=blew_up, where=f"in chunk starting at step {int(state.step)}")
            reallocations += grown
            interrupted()
            obs_np = {f.name: np.asarray(getattr(obs, f.name)) for f in dataclasses.fields(obs)}
            if "time_step" in obs_np:  # adaptive: the steps after t_stop did nothing
                taken = int(np.count_nonzero(obs_np["time_step"] > 0))
                obs_np = {k: v[:taken] for k, v in obs_np.items()}
            else:
                taken = length
                obs_np["time_step"] = np.full(length, config.dt)
            healthy = obs_np["finite"] & obs_np["in_domain"]
            steps = int(state.step) + 1 + np.arange(taken)
            n_ok = taken if healthy.all() else int(np.argmin(healthy))
            logs["step"].append(steps[:n_ok])
            logs["time"].append(obs_np["time"][:n_ok])
            for name in logged:
                logs[name].append(obs_np[name][:n_ok].astype(np.float64))
            if writer is not None:
                write(writer.write_observables, steps[:n_ok], obs_np["time"][:n_ok],
                      {k: obs_np[k][:n_ok] for k in logged},
                      nbytes=8 * n_ok * (sum(obs_np[k][0].size for k in logged) + 2)
                      if n_ok else 0)
            if n_ok < taken:
                bad = int(steps[n_ok])
                t_bad = float(obs_np["time"][n_ok])
                what = ("non-finite positions or velocities" if not obs_np["finite"][n_ok]
                        else "fluid particles left the domain (through a wall)")
                raise SimulationError(
                    f"{what} at step {bad} (t = {t_bad:.4g} s): the run is unstable. "
                    f"Lower dt (now {config.dt:.3g} s"
                    + (f", adaptive: {float(obs_np['time_step'][n_ok]):.3g} s at this step), "
                       if config.adaptive else "), ")
                    + "lower the stiffness, or raise the pressure iterations/viscosity"
                    + (" or the wheel inertia. " if has_body(case.state) else ". ")
                    + (f"Frames up to step {last_frame} are in {output.path}"
                       + (f" ({output.target} is unchanged)." if output.aside else ".")
                       if output else ""),
                    step=bad, time=t_bad)
            t_before = float(state.time)
            state, nbrs = new_state, new_nbrs
            bar.update(taken if t_stop is None else float(state.time) - t_before)
            if progress and taken:
                bar.set_postfix(t=f"{float(state.time):.3f}s",
                                rho_err=f"{float(obs_np['density_error_mean'].mean()):.2%}")
            return taken

        def frame() -> None:
            nonlocal frames_written, last_frame
            if writer is not None:
                write(writer.write_frame, state, nbrs, nbytes=frame_bytes)
                frames_written += 1
                last_frame = int(state.step)

        if not config.adaptive:
            for c, length in enumerate(lengths):
                run_and_log(length)
                # Frames every `every` steps, and always the final state.
                if (int(state.step) - origin) % every == 0 or c == len(lengths) - 1:
                    frame()
        else:
            # Frames at the times t_origin + k·every·dt (where a fixed-step run has them),
            # the last at t_end: chunks of `chunk` steps run to each frame time, the step
            # that would pass it landing on it exactly.
            for t_stop in frame_times(float(state.time), t_origin, every * config.dt, t_end,
                                      config.dt, state.time.dtype):
                while float(state.time) != t_stop:
                    if not run_and_log(chunk, t_stop):  # pragma: no cover - a bug, not a run
                        raise RuntimeError(f"no step was taken towards t = {t_stop!r} s from "
                                           f"t = {float(state.time)!r} s")
                frame()
        status = "completed"
    except KeyboardInterrupt:
        status, reason = "interrupted", "KeyboardInterrupt"
        try:  # let the chunk in flight finish: the program ending under it crashes
            jax.block_until_ready(inflight)
        except BaseException:  # noqa: BLE001 - a second Ctrl-C: go on stopping
            pass
        if output is not None and writer is not None:
            raise KeyboardInterrupt(_frames_note(output, frames_written)) from None
        raise
    except BaseException as e:
        reason = str(e) or type(e).__name__
        raise
    finally:
        stack.close()
        if bar is not None:
            bar.close()
        wall = _time.perf_counter() - t_wall0
        observables = {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in logs.items()}
        done = int(observables["step"].size)
        run_now = done - previous  # steps computed by this call (the rest came from the file)
        summary = {
            "status": status,
            **({"reason": reason} if reason else {}),
            "scenario": case.scenario.get("name", "custom"),
            "fluid_particles": case.n_fluid,
            "boundary_particles": case.n_boundary,
            "steps": done,
            "dt_s": config.dt,
            "simulated_time_s": float(observables["time"][-1]) if done else float(state.time),
            "wall_time_s": wall,
            "first_chunk_incl_compile_s": compile_time,
            "write_time_s": io_time,
            "particle_steps_per_s": case.n_fluid * run_now / wall if wall > 0 else float("nan"),
            "density_error_max": float(np.max(observables["density_error_max"])) if done else float("nan"),
            "density_error_mean": float(np.mean(observables["density_error_mean"])) if done else float("nan"),
            "neighbour_rebuilds": int(np.sum(observables["neighbour_rebuilt"])) if done else 0,
            "neighbour_reallocations": reallocations,
            "neighbour_capacity": int(nbrs.max_occupancy),
        }
        if config.adaptive:
            dts = observables["time_step"][previous:] if done > previous else np.zeros(1)
            summary.update({"time_step": "adaptive", "dt_min_s": float(np.min(dts)),
                            "dt_mean_s": float(np.mean(dts))})
        if continue_from is not None:
            summary["resumed_from_step"] = start_step
            summary["steps_this_run"] = run_now
        if has_body(case.state) and done:
            omega = observables["wheel_angular_velocity"]
            k = int(np.argmax(np.abs(omega)))
            summary.update({
                "wheel_samples": case.state.wheel_body.n_samples,
                "wheel_angle_final_rad": float(observables["wheel_angle"][-1]),
                "wheel_omega_peak_rad_s": float(omega[k]),
                "wheel_omega_peak_time_s": float(observables["time"][k]),
                "wheel_omega_final_rad_s": float(omega[-1]),
                "wheel_torque_peak": float(np.max(np.abs(observables["wheel_torque"]))),
            })
        try:
            if writer is not None and not broken:
                try:
                    writer.finish(summary)
                except Exception as e:  # noqa: BLE001 - a full disk, most likely
                    # the frames stay as written; without its summary the file reads 'killed'
                    writer.abandon()
                    if status == "completed":
                        raise OSError(f"the run completed, but writing its summary to "
                                      f"{output.path} failed ({e}); every frame is intact"
                                      ) from None
            if output is not None and status == "completed":
                output.complete()
        finally:
            if output is not None:
                if writer is None and output.path.exists() and not output.path.stat().st_size:
                    output.path.unlink()  # created empty for its lock, never written
                output.release()
    return RunResult(state=state, observables=observables, summary=summary,
                     path=None if out is None else str(output.target), neighbours=nbrs)


def resume(path, frame: int = -1, t_end: float | None = None, out=None, *,
           progress: bool = True, overwrite: bool = False):
    """Continue the run stored in ``path`` from its frame ``frame`` (default: the last).

    Frames, observables and restart records after that frame are dropped and the run goes
    on to ``t_end`` (default: the run's own end time) with the same frame interval, so a
    run killed mid-way and resumed gives the file an uninterrupted run would have written.

    Args:
        path: trajectory written by ``simulate`` (also one whose run was killed).
        frame: index of the frame to continue from (negative: from the end).
        t_end: simulated end time, s (default: the stored t_end).
        out: write the continued trajectory here (default: ``path`` itself, rewritten).
            Continuing ``path`` in place from a frame that is not its last needs
            ``overwrite`` (its later frames are dropped, once the run completes); an
            existing other ``out`` needs ``overwrite`` too.
        progress: show a progress bar.
        overwrite: see above.

    Returns:
        the ``RunResult`` of the continued part; its observables cover the whole run.
    """
    path = Path(path)
    target = path if out is None else check_output_path(out)
    holder = lock_holder(path)
    if holder is not None:
        raise Busy(busy_message(path, holder))
    traj = read_trajectory(path)
    n = traj.n_frames
    if n and not -n <= frame < n:
        raise IndexError(f"frame {frame} out of range: {path} holds {n} complete frames")
    same = target.exists() and os.path.samefile(path, target)
    if same and n and frame not in (-1, n - 1) and not overwrite:
        raise ValueError(
            f"resuming {path} in place from frame {frame} would drop its frames "
            f"{frame % n + 1}…{n - 1}: pass --out NEW.h5 to write the continued run to a new "
            f"file, or --overwrite to replace {path} once the run completes")
    if not same:
        check_out(target, overwrite)
    extra = traj.extra
    if t_end is None:
        if "t_end" not in extra:
            raise ValueError(f"{path} does not record its end time: pass t_end")
        t_end = float(extra["t_end"])
    case = load_case(path, frame)
    return simulate(case, t_end=t_end, out=target,
                    frame_every=extra.get("frame_every"), progress=progress,
                    extra_metadata={k: v for k, v in extra.items()
                                    if k not in ("t_end", "frame_every", "frame_origin",
                                                 "frame_origin_time")},
                    frame_origin=extra.get("frame_origin", 0), continue_from=(path, frame),
                    overwrite=overwrite, frame_origin_time=extra.get("frame_origin_time"))
