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
from ..core.state import ObservableDict, validate_params
from ..io.h5md import TrajectoryWriter, observables_of, read_trajectory
from ..io.restart import load_case
from ..filesafety import (Busy, WriteLock, busy_message, check_output_path, check_room,
                         disk_full, lock_holder, partial_path)


#: The last step a run can reach: ``State.step`` is an int32.
MAX_STEP = 2**31 - 1


@dataclasses.dataclass(repr=False)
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

    def __repr__(self) -> str:
        """A few lines (the arrays are thousands): steps, file, state and what was recorded."""
        s, obs = self.summary or {}, self.observables or {}
        x = getattr(getattr(self.state, "fluid", None), "x", None)
        named = sorted(k for k in obs if k not in ("step", "time"))
        shown = ", ".join(f"{k} {np.shape(obs[k])}" for k in named[:8])
        more = f", … (+{len(named) - 8}: .observables)" if len(named) > 8 else ""
        return "\n".join([
            f"RunResult: {s.get('status', '?')}, {s.get('steps', '?')} steps to t = "
            f"{float(s.get('simulated_time_s', math.nan)):.4g} s in "
            f"{float(s.get('wall_time_s', math.nan)):.1f} s wall",
            f"  path: {self.path}",
            f"  state: {np.shape(x)[0] if x is not None else 0} fluid particles, "
            f"{getattr(x, 'dtype', None)}",
            f"  observables ({len(obs.get('step', ()))} steps): {shown}{more}",
            f"  summary: {', '.join(sorted(s))}"])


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
            f"(frames are written between jitted chunks): use frame_every="
            f"{chunk * max(1, round(frame_every / chunk))}, or keep frames every "
            f"{frame_every} steps with chunks as long, chunk_length={int(frame_every)} (a builder "
            f"keyword or --chunk-length; a fit from this trajectory wants frames that close)")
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


#: ``/parameters`` 'extra' key of a file written aside (``<stem>.partial.h5``) to replace
#: another: ``{"name": the file it is moved onto when its run completes, "replaces": that
#: file's [size, mtime_ns] when the run began (None: there was none)}``. ``resume`` of the
#: file in place honours it: the completed run is moved there, as ``--overwrite`` promised.
STAGED_FOR = "staged_for"


def _identity(path):
    """[size, mtime_ns] of a non-empty file, else None (missing, or empty: a lock's file)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    return [st.st_size, st.st_mtime_ns] if st.st_size else None


def _same_path(a, b) -> bool:
    a, b = Path(a), Path(b)
    if a.exists() and b.exists():
        return os.path.samefile(a, b)
    return Path(os.path.abspath(a)) == Path(os.path.abspath(b))


def _precious(path):
    """What ``path`` (a staging file about to be written) holds when writing it would lose
    something — the frames of a run that a message told the user to resume, or a file that
    is not a jaxsph trajectory — in words; None when it is missing, empty, or a trajectory
    without frames. ``Busy`` when another run holds it."""
    path = Path(path)
    holder = lock_holder(path)
    if holder is not None:
        raise Busy(busy_message(path, holder))
    try:
        if not path.stat().st_size:
            return None
        if read_trajectory(path).n_frames == 0:
            return None
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001 - unreadable: not ours to destroy
        pass
    return _holds(path)


def _kept(staging, target, holds) -> FileExistsError:
    """The refusal to write a run to ``staging`` (``target``'s partial file) that holds
    something (see ``_precious``)."""
    try:
        status = read_trajectory(staging).status
    except Exception:  # noqa: BLE001
        status = None
    why = (f"the new run would be written to {staging} first (and moved onto {target} when "
           f"it completes), but {staging} holds {holds}")
    if status in ("killed", "failed", "interrupted"):
        return FileExistsError(
            f"{why}, left by a run of {target} that did not complete: continue that run with "
            f"jaxsph run --resume {staging} (it is moved onto {target} when it completes), "
            f"or move or delete {staging} yourself, then run this again")
    if status == "completed":
        return FileExistsError(
            f"{why}, a completed run that was never moved onto {target}: move it there "
            f"yourself (mv {staging} {target}) or delete it, then run this again")
    return FileExistsError(f"{why}: move or delete {staging} yourself, then run this again")


def _check_staging(staging, target) -> None:
    """``FileExistsError`` (or ``Busy``) if a run of ``target`` may not write ``staging``."""
    holds = _precious(staging)
    if holds is not None:
        raise _kept(staging, target, holds)


def _landing(source, extra, overwrite: bool = False):
    """The file ``source`` is moved onto when its resumed run completes: for a
    ``<stem>.partial.h5`` written aside to replace ``<stem>.h5`` (its ``STAGED_FOR``
    record), that file; else None. ``FileExistsError`` if that file has changed since the
    staged run began (another run wrote it), unless ``overwrite``."""
    record = (extra or {}).get(STAGED_FOR)
    if not isinstance(record, dict) or not isinstance(record.get("name"), str):
        return None
    source = Path(source)
    landing = source.with_name(Path(record["name"]).name)
    if landing.name == source.name or not source.name.startswith(landing.stem + ".partial"):
        return None  # a copy under another name: an ordinary file
    now = _identity(landing)
    if not overwrite and now is not None and now != record.get("replaces"):
        raise FileExistsError(
            f"{source} was written to replace {landing} (a run under --overwrite), but "
            f"{landing} has changed since (it now holds {_holds(landing)}): pass --out NEW.h5 "
            f"to continue the run into a new file, or --overwrite to replace {landing} with "
            "it when it completes")
    return landing


def check_out(out, overwrite: bool = False, source=None) -> Path:
    """Check now what ``simulate(..., out=out, overwrite=overwrite)`` checks before it runs:
    ``out`` is a possible trajectory file name (not a folder, ``.h5``, a writable folder),
    no other run writes it, and it does not exist unless ``overwrite`` — and then its
    ``<stem>.partial.h5``, where the run is written first, holds nothing a run could lose
    (the frames of an earlier run that did not complete: resume that, or move it away).
    ``source``: the file a resumed run continues (it may be that partial file). Returns the
    Path."""
    path = check_output_path(out)
    holder = lock_holder(path)
    if holder is not None:
        raise Busy(busy_message(path, holder))
    if path.exists() and path.stat().st_size > 0:
        if not overwrite:
            raise _exists(path)
        staging = partial_path(path)
        if source is None or not _same_path(staging, source):
            _check_staging(staging, path)
    return path


class _Output:
    """The files a run writes, locked for the run (see ``simulate``'s ``overwrite``).

    ``target``: the trajectory written (``out``); ``path``: the file frames go to —
    ``target``, or with ``aside`` its ``<stem>.partial.h5``, moved onto ``target`` when the
    run completes; ``final``: where the completed file ends up — ``target``, or for a
    ``<stem>.partial.h5`` resumed in place the ``<stem>.h5`` it was written to replace
    (``STAGED_FOR``). ``staged``: the ``STAGED_FOR`` record the file carries (None when
    ``path`` is ``final``). ``staging``: where a continued file is copied first.
    """

    def __init__(self, out, overwrite: bool, continue_from=None):
        self.target = check_output_path(out)
        # The lock opens the file itself, before the writer exists: make its folder first
        # (``runs/`` on a fresh clone; check_output_path said it can be made).
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self.locks = []
        self.created = []  # files made (empty) for their lock: removed if still empty
        self.completed = False
        try:
            self._claim(overwrite, continue_from)
        except BaseException:
            self.release()
            raise

    def _lock_new(self, path) -> None:
        """Lock ``path``, creating it; ``FileExistsError``/``Busy`` if it appears meanwhile."""
        existed = path.exists()
        try:
            self.locks.append(WriteLock(path, create=True if existed else "exclusive"))
        except FileExistsError:  # another run has just created it
            holder = lock_holder(path)
            raise (Busy(busy_message(path, holder)) if holder else _exists(path)) from None
        if not existed:
            self.created.append(path)

    def _claim(self, overwrite, continue_from):
        target = self.target
        self.staging = partial_path(target)
        self.final = target
        source = None if continue_from is None else Path(continue_from[0])
        same = source is not None and target.exists() and os.path.samefile(source, target)
        onto = None  # continuing X.partial.h5 with out=X.h5: in place, then moved there
        if source is not None and not same and _same_path(self.staging, source):
            if not overwrite:
                check_out(target)  # Busy if a run writes it, else FileExistsError
            onto, target = target, source
            self.target, self.staging, same = target, partial_path(target), True
        if source is not None:  # no run may write the source while it is copied
            self.locks.append(WriteLock(source, write=same))
        if same:
            traj = read_trajectory(source)
            n, frame = traj.n_frames, continue_from[1]
            last = frame in (-1, n - 1)
            if not last and not overwrite:
                raise ValueError(
                    f"resuming {source} in place from frame {frame} would drop its frames "
                    f"{frame % n + 1}…{n - 1}: pass --out NEW.h5 to write the continued run "
                    f"to a new file, or --overwrite to replace {source} once the run completes")
            self.aside = not last
            landing = onto or _landing(source, traj.extra, overwrite)
            if landing is not None:  # a staged run resumed: it ends up where it was meant to
                self.final = landing
                if landing.exists() and landing.stat().st_size > 0:
                    self.locks.append(WriteLock(landing))
                else:
                    self._lock_new(landing)
        elif target.exists() and target.stat().st_size > 0:
            if not overwrite:
                check_out(target)  # Busy if a run writes it, else FileExistsError
            self.locks.append(WriteLock(target))
            self.aside = True
        else:
            self._lock_new(target)
            self.aside = False
        if self.aside:  # the run's own file: never over one a message pointed to
            _check_staging(self.staging, target)
        elif source is not None and _precious(self.staging) is not None:
            # only a scratch copy, moved onto target at once: leave that file be
            self.staging = target.with_name(f"{target.stem}.partial-{os.getpid()}{target.suffix}")
        if self.aside or source is not None:
            self.locks.append(WriteLock(self.staging, create=True))
        self.path = self.staging if self.aside else target
        self.staged = None
        if self.path != self.final:
            self.staged = {"name": self.final.name, "replaces": _identity(self.final)}

    @property
    def elsewhere(self) -> bool:
        """The frames go to another file than the one the completed run ends up in."""
        return self.path != self.final

    def complete(self) -> None:
        if self.aside:
            os.replace(self.path, self.target)
        if self.final != self.target:
            os.replace(self.target, self.final)
        self.path = self.final
        self.completed = True

    def release(self) -> None:
        for lock in self.locks:
            lock.release()
        self.locks = []
        for path in self.created:
            if not self.completed or path != self.final:
                with contextlib.suppress(OSError):
                    if not path.stat().st_size:
                        path.unlink()
        self.created = []


def _frames_note(output, n_frames: int) -> str:
    """Where the frames of a stopped run are, for its error message."""
    if output is None:
        return ""
    where = (f"Frames 0…{n_frames - 1} are in {output.path}" if n_frames
             else f"No frame was written to {output.path}")
    if output.elsewhere and n_frames:
        where += (f" ({output.final} is unchanged; resume with jaxsph run --resume "
                  f"{output.path}, which moves it onto {output.final} when it completes)")
    elif output.elsewhere:
        where += f" ({output.final} is unchanged)"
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
            completes; if it fails, ``out`` is untouched and the partial file, resumable,
            records ``out`` (``STAGED_FOR``): ``resume`` of it in place moves the completed
            run onto ``out``. A partial file that holds frames already (an earlier run that
            did not complete, which the messages said to resume) is never written over:
            ``FileExistsError``. Without ``overwrite`` an existing ``out`` raises
            ``FileExistsError`` before anything is done.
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
            # (a file without frames is removed when the run stops: nothing to resume)
            where = (f"frames 0…{last} are intact in {output.path}" if frames_written
                     else "no frame was written")
            after = f"after frame {last}" if frames_written else "before frame 0"
            unchanged = f" ({output.final} is unchanged)" if output.elsewhere else ""
            if disk_full(e):
                then = (f"continue with jaxsph run --resume {output.path}" if frames_written
                        else "run it again")
                raise OSError(f"disk full {after}; {where}{unchanged}: free some "
                              f"space, then {then}") from None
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
            extra.pop(STAGED_FOR, None)
            if output.staged is not None:  # where `resume` moves the file when it completes
                extra[STAGED_FOR] = output.staged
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
        # (its count is set from the state's time, never past the total: float32 times
        # land a little beyond t_end, and tqdm warns about a bar over 100 %)
        total_s = round(t_end - t_start, 9)
        t_last = float(np.asarray(t_end, state.time.dtype))  # the time the run ends at
        bar = tqdm(total=total_s if config.adaptive else n_steps,
                   unit="s" if config.adaptive else "step", disable=not progress,
                   desc=case.scenario.get("name", "run"),
                   **({"bar_format": "{l_bar}{bar}| {n:.4g}/{total:.4g} s [{elapsed}<"
                                     "{remaining}, {rate_fmt}{postfix}]"}
                      if config.adaptive else {}))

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
                       + (f" ({output.final} is unchanged)." if output.elsewhere else ".")
                       if output else ""),
                    step=bad, time=t_bad)
            state, nbrs = new_state, new_nbrs
            if t_stop is None:
                bar.update(taken)
            else:  # adaptive: the simulated seconds so far
                now = float(state.time)
                bar.n = total_s if now >= t_last else min(total_s, round(now - t_start, 9))
                bar.update(0)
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
        observables = ObservableDict({k: (np.concatenate(v) if v else np.zeros(0))
                                      for k, v in logs.items()})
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
                if (status != "completed" and continue_from is None and not frames_written
                        and output.path.exists()):
                    # created for this run (empty for its lock, or without a frame when the
                    # run stopped before frame 0): nothing in it to resume
                    output.path.unlink()
                output.release()
    return RunResult(state=state, observables=observables, summary=summary,
                     path=None if out is None else str(output.final), neighbours=nbrs)


def resume_destination(path, out=None) -> Path:
    """The file ``resume(path, out=out)`` leaves the completed run in: ``out``, else
    ``path`` itself — or, for a ``<stem>.partial.h5`` left by a run under ``overwrite``,
    the ``<stem>.h5`` it is moved onto (its pictures go next to that). Reads only the
    file's metadata; ``resume`` itself checks the rest."""
    path = Path(path)
    if out is not None and not _same_path(out, path):
        return Path(out)
    try:
        extra = read_trajectory(path).extra
    except Exception:  # noqa: BLE001 - resume says what is wrong with it
        return path
    # (a changed <stem>.h5 is refused by resume without overwrite: then nothing moves)
    landing = _landing(path, extra, overwrite=True)
    return path if landing is None else landing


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
            existing other ``out`` needs ``overwrite`` too. A ``<stem>.partial.h5`` that a
            run under ``overwrite`` left (killed, or stopped by a full disk) is moved onto
            the ``<stem>.h5`` it was to replace once its run completes — in place, as the
            messages say, or with ``out`` that file — unless that file has changed since
            the run began (another run wrote it): then ``FileExistsError``, unless
            ``overwrite``.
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
    extra = traj.extra
    if same:
        _landing(path, extra, overwrite)  # FileExistsError now if its target has changed
    else:
        check_out(target, overwrite, source=path)
    if t_end is None:
        if "t_end" not in extra:
            raise ValueError(f"{path} does not record its end time: pass t_end")
        t_end = float(extra["t_end"])
    case = load_case(path, frame)
    return simulate(case, t_end=t_end, out=target,
                    frame_every=extra.get("frame_every"), progress=progress,
                    extra_metadata={k: v for k, v in extra.items()
                                    if k not in ("t_end", "frame_every", "frame_origin",
                                                 "frame_origin_time", STAGED_FOR)},
                    frame_origin=extra.get("frame_origin", 0), continue_from=(path, frame),
                    overwrite=overwrite, frame_origin_time=extra.get("frame_origin_time"))
