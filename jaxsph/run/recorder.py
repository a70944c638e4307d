"""What a long run records: ``Recorder`` owns the trajectory file (``outputs.Output``) and
its writer, the observables logged in memory, the frames, the progress bar and how the
run ended; every write goes through ``Recorder.write``, which turns a full disk or a
failed write into an ``OSError`` naming the frames that are intact."""
from __future__ import annotations

import time as _time

import numpy as np
from tqdm.auto import tqdm

from ..core.state import ObservableDict
from ..filesafety import check_room, disk_full
from ..io.h5md import TrajectoryWriter, observables_of
from .outputs import STAGED_FOR, Output, frames_note
from .summary import run_summary


class Recorder:
    """The recording of one run of ``case`` (``schedule``: a ``stepping.Schedule``).

    ``out``: the ``.h5`` file (None: in memory only), locked from here on (see
    ``simulate``'s ``overwrite`` and ``continue_from``). ``status`` ('failed' until the
    driver says otherwise: 'completed', 'interrupted') and ``reason`` go to the summary.
    ``logs``: name → list of (steps,) arrays, the run's observables ('step', 'time' and
    ``observables_of(case)``), those of a continued file first.
    """

    def __init__(self, case, schedule, out=None, overwrite: bool = False, continue_from=None):
        self.case, self.schedule, self.continue_from = case, schedule, continue_from
        self.output = None if out is None else Output(out, overwrite, continue_from)
        self.writer = None
        self.logged = tuple(observables_of(case))
        self.logs = {name: [] for name in ("step", "time", *self.logged)}
        self.frames_written = 0
        self.last_frame = None  # the step of the last frame written
        self.broken = False  # a write failed half-way: the file is left as its last flush left it
        self.io_time = 0.0  # seconds spent writing frames and observables (the run waits for it)
        self.previous = 0  # steps that came from the continued file
        self.bar, self.progress = None, False
        self.status, self.reason = "failed", None
        self.t_wall0 = _time.perf_counter()

    @property
    def path(self):
        """Where the completed run's file is (a str), or None: in memory only."""
        return None if self.output is None else str(self.output.final)

    def start(self, params, state, nbrs, extra_metadata=None, progress: bool = True) -> None:
        """Open the file (frame 0: ``state``; or the continued file, its history logged)
        and the progress bar."""
        config, case = self.case.config, self.case
        itemsize = np.dtype(np.asarray(state.fluid.x).dtype).itemsize
        n_listed = case.n_fluid + case.neighbour_system.n_moving
        self.frame_bytes = itemsize * (case.n_fluid * (2 * config.dim + 2)
                                       + 2 * n_listed * config.dim)
        if self.output is not None:
            self._open(params, state, nbrs, extra_metadata)
        self.last_frame = self.schedule.start_step if self.writer is not None else None
        self.previous = sum(len(v) for v in self.logs["step"])
        self.progress = progress
        self.bar = tqdm(**self.schedule.stepping.bar_options(self.schedule),
                        disable=not progress, desc=case.scenario.get("name", "run"))

    def _open(self, params, state, nbrs, extra_metadata) -> None:
        output = self.output
        extra = {**self.schedule.metadata, **(extra_metadata or {})}
        extra.pop(STAGED_FOR, None)
        if output.staged is not None:  # where `resume` moves the file when it completes
            extra[STAGED_FOR] = output.staged
        if self.continue_from is None:
            self.write(lambda: None, nbytes=2 * self.frame_bytes)  # room for file and frame 0?
            self.writer = TrajectoryWriter(output.path, self.case, params, extra=extra)
            self.write(self.writer.write_frame, state, nbrs, nbytes=self.frame_bytes)
            self.frames_written = 1
            return
        source, frame = self.continue_from
        self.writer = TrajectoryWriter.continue_from(
            source, output.path, frame, extra=extra,
            staging=output.path if output.aside else output.staging)
        # a file written before an observable existed goes on without it
        self.logged = tuple(n for n in self.logged if n in self.writer.observables)
        self.logs = {name: [] for name in ("step", "time", *self.logged)}
        self._load_history()
        self.frames_written = self.writer.n_frames

    def _load_history(self) -> None:
        """Put the observables already in the continued file in front of ``logs``."""
        written, logged = self.writer.observables, self.logged
        steps = written[logged[0]][0][()]
        if not steps.size:
            return
        self.logs["step"].append(steps)
        self.logs["time"].append(written[logged[0]][1][()])
        for name in logged:
            self.logs[name].append(written[name][2][()])

    def write(self, what, *args, nbytes: int = 0) -> None:
        """``what(*args)``, a write of ``nbytes`` to the file. A full disk stops the run with
        a message naming the frames that are intact: seen coming (``check_room``), with the
        summary still written; hit in HDF5, with the file left as after a killed run (every
        frame before is intact)."""
        t_io = _time.perf_counter()
        try:
            check_room(self.output.path, nbytes)
            try:
                what(*args)
            except Exception as e:
                if disk_full(e):  # HDF5 holds metadata it cannot write: leave the file be
                    self.broken = True
                    self.writer.abandon()
                raise
        except Exception as e:  # noqa: BLE001 - h5py raises OSError or RuntimeError
            raise self._write_error(e) from None
        self.io_time += _time.perf_counter() - t_io

    def _write_error(self, e) -> OSError:
        """The ``OSError`` of a failed write ``e``: what is intact, and what to do."""
        output, last = self.output, self.frames_written - 1
        # (a file without frames is removed when the run stops: nothing to resume)
        where = (f"frames 0…{last} are intact in {output.path}" if self.frames_written
                 else "no frame was written")
        after = f"after frame {last}" if self.frames_written else "before frame 0"
        unchanged = f" ({output.final} is unchanged)" if output.elsewhere else ""
        if disk_full(e):
            then = (f"continue with jaxsph run --resume {output.path}" if self.frames_written
                    else "run it again")
            return OSError(f"disk full {after}; {where}{unchanged}: free some space, then "
                           f"{then}")
        return OSError(f"writing {output.path} failed {after} ({e}); {where}{unchanged}")

    def record(self, chunk) -> None:
        """Log and write a ``chunks.Chunk``'s healthy steps; move the bar if all were."""
        n, steps, obs = chunk.n_ok, chunk.steps, chunk.obs
        self.logs["step"].append(steps[:n])
        self.logs["time"].append(obs["time"][:n])
        for name in self.logged:
            self.logs[name].append(obs[name][:n].astype(np.float64))
        if self.writer is not None:
            self.write(self.writer.write_observables, steps[:n], obs["time"][:n],
                       {k: obs[k][:n] for k in self.logged},
                       nbytes=8 * n * (sum(obs[k][0].size for k in self.logged) + 2)
                       if n else 0)
        if not chunk.healthy:
            return
        now = float(chunk.state.time)
        self.schedule.stepping.advance(self.bar, self.schedule, chunk.taken, now)
        if self.progress and chunk.taken:
            self.bar.set_postfix(t=f"{now:.3f}s",
                                 rho_err=f"{float(obs['density_error_mean'].mean()):.2%}")

    def frame(self, state, nbrs) -> None:
        """Write a frame of ``state`` and its list (nothing in memory-only runs)."""
        if self.writer is not None:
            self.write(self.writer.write_frame, state, nbrs, nbytes=self.frame_bytes)
            self.frames_written += 1
            self.last_frame = int(state.step)

    def blowup_note(self) -> str:
        """The last words of a blow-up's message: where the frames before it are."""
        output = self.output
        if output is None:
            return ""
        return (f"Frames up to step {self.last_frame} are in {output.path}"
                + (f" ({output.final} is unchanged)." if output.elsewhere else "."))

    def interrupted(self) -> str | None:
        """Mark the run 'interrupted' (Ctrl-C); where its frames are, or None without a
        file."""
        self.status, self.reason = "interrupted", "KeyboardInterrupt"
        if self.writer is None:
            return None
        return frames_note(self.output, self.frames_written)

    def finish(self, chunks):
        """Close the bar, sum up the run (``summary.run_summary``), write the summary,
        move a completed file into place and release the file. Returns
        ``(observables, summary)``: name → (steps, ...) array of the whole run."""
        if self.bar is not None:
            self.bar.close()
        wall = _time.perf_counter() - self.t_wall0
        observables = ObservableDict({k: (np.concatenate(v) if v else np.zeros(0))
                                      for k, v in self.logs.items()})
        summary = run_summary(
            self.case, self.schedule.stepping, observables, status=self.status,
            reason=self.reason, previous=self.previous, wall=wall,
            compile_time=chunks.compile_time, io_time=self.io_time,
            reallocations=chunks.reallocations, state=chunks.state, neighbours=chunks.nbrs,
            resumed_from=None if self.continue_from is None else self.schedule.start_step)
        try:
            self._close(summary)
        finally:
            self._release()
        return observables, summary

    def _close(self, summary) -> None:
        if self.writer is not None and not self.broken:
            try:
                self.writer.finish(summary)
            except Exception as e:  # noqa: BLE001 - a full disk, most likely
                # the frames stay as written; without its summary the file reads 'killed'
                self.writer.abandon()
                if self.status == "completed":
                    raise OSError(f"the run completed, but writing its summary to "
                                  f"{self.output.path} failed ({e}); every frame is intact"
                                  ) from None
        if self.output is not None and self.status == "completed":
            self.output.complete()

    def _release(self) -> None:
        output = self.output
        if output is None:
            return
        if (self.status != "completed" and self.continue_from is None
                and not self.frames_written and output.path.exists()):
            # created for this run (empty for its lock, or without a frame when the run
            # stopped before frame 0): nothing in it to resume
            output.path.unlink()
        output.release()
