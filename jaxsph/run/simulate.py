"""``simulate``: the long-run driver — jitted chunks, overflow re-runs, NaN stops, frames."""
from __future__ import annotations

import dataclasses
import math
import time as _time
from pathlib import Path

import jax
import numpy as np
from tqdm.auto import tqdm

from ..core.config import positive_float
from ..errors import SimulationError
from ..core.rigid import has_body
from ..neighbours.system import run_with_regrow
from .rollout import compiled_rollout
from ..core.state import Observables, validate_params
from ..io.h5md import TrajectoryWriter, observables_of, read_trajectory
from ..io.restart import load_case


@dataclasses.dataclass
class RunResult:
    """What ``simulate`` returns.

    Attributes:
        state: final ``State``.
        observables: name → (S,) numpy array per step (plus 'step' and 'time').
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


def _frame_interval(n_chunks: int, chunk: int, frame_every: int | None) -> int:
    if frame_every is None:
        return chunk * max(1, round(n_chunks / 50))  # ~50 frames per run
    if int(frame_every) != frame_every or frame_every < 1:
        raise ValueError(f"frame_every={frame_every!r} must be a positive number of steps")
    if frame_every % chunk:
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


def simulate(case, t_end: float, out=None, *, frame_every: int | None = None, params=None,
             state=None, progress: bool = True, extra_metadata: dict | None = None,
             frame_origin: int | None = None, continue_from=None) -> RunResult:
    """Run ``case`` to time ``t_end`` (s) in jitted chunks, writing an H5MD trajectory.

    After each chunk of ``case.config.chunk_length`` steps: if the neighbour list overflowed
    it is re-allocated larger and the chunk re-run from its saved start state (no pair is
    ever dropped); if any position or velocity is NaN/inf the run stops with a
    ``SimulationError`` naming the step, after writing everything computed before it.

    Args:
        case: from a scenario builder.
        t_end: simulated end time, s (rounded up to whole chunks).
        out: path of the ``.h5`` trajectory, or None to keep results in memory only.
        frame_every: steps between frames (a multiple of the chunk length; default ≈ 50
            frames per run). The initial state is frame 0.
        params: ``Params`` (default ``case.params``).
        state: start state (default ``case.state``).
        progress: show a tqdm progress bar.
        extra_metadata: more JSON-able metadata for the file's ``/parameters``.
        frame_origin: frames go at steps ``frame_origin + k·frame_every`` (default: the
            start step).
        continue_from: ``(file, frame)``: append to that trajectory after that frame
            instead of starting a new file (what ``restart.resume`` does; ``state`` and
            ``case.neighbours`` must be that frame's).
    """
    t_end = positive_float("t_end", t_end, "the simulated end time in seconds")
    params = case.params if params is None else params
    validate_params(params, case.config.dim)
    state = case.state if state is None else state
    config = case.config
    chunk = config.chunk_length
    start_step = int(state.step)
    t_start = start_step * config.dt  # time is step·dt (fixed dt), as the step computes it
    if t_end <= t_start:
        raise ValueError(f"t_end={t_end:g} s is not after the start state's time {t_start:g} s")
    n_chunks = max(1, math.ceil(round((t_end - t_start) / config.dt, 6) / chunk))
    n_steps = n_chunks * chunk
    every = _frame_interval(n_chunks, chunk, frame_every)
    origin = start_step if frame_origin is None else int(frame_origin)

    writer = None
    # The list goes with the state from chunk to chunk (grown when a chunk overflows it);
    # the case's own list is not touched.
    nbrs = case.neighbours
    logged = tuple(observables_of(case))
    logs = {name: [] for name in ("step", "time", *logged)}
    if out is not None:
        extra = {"t_end": t_end, "frame_every": every, "frame_origin": origin,
                 **(extra_metadata or {})}
        if continue_from is None:
            writer = TrajectoryWriter(out, case, params, extra=extra)
            writer.write_frame(state, nbrs)
        else:
            source, frame = continue_from
            writer = TrajectoryWriter.continue_from(source, out, frame, extra=extra)
            _load_history(writer, logs, logged)
    last_frame = start_step if writer is not None else None
    previous = sum(len(v) for v in logs["step"])
    t_wall0 = _time.perf_counter()
    compile_time = None
    io_time = 0.0  # seconds spent writing frames and observables (the run waits for it)
    reallocations = 0
    bar = tqdm(total=n_steps, unit="step", disable=not progress, desc=case.scenario.get("name", "run"))
    fn = compiled_rollout(config, case.neighbour_system, chunk)  # one jit; retraces per capacity

    def run_chunk(start, nb):
        nonlocal compile_time
        t0 = _time.perf_counter()
        new_state, new_nbrs, obs = fn(start, nb, params)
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

    try:
        for c in range(n_chunks):
            # On overflow the chunk is re-run from its saved start with a bigger list.
            (new_state, new_nbrs, obs), _, grown = run_with_regrow(
                lambda nb: run_chunk(state, nb), case.neighbour_system, nbrs, state,
                accept=blew_up, where=f"in chunk starting at step {int(state.step)}")
            reallocations += grown
            healthy = np.asarray(obs.finite) & np.asarray(obs.in_domain)
            obs_np = {f.name: np.asarray(getattr(obs, f.name)) for f in dataclasses.fields(Observables)}
            steps = int(state.step) + 1 + np.arange(chunk)
            n_ok = chunk if healthy.all() else int(np.argmin(healthy))
            logs["step"].append(steps[:n_ok])
            logs["time"].append(obs_np["time"][:n_ok])
            for name in logged:
                logs[name].append(obs_np[name][:n_ok].astype(np.float64))
            if writer is not None:
                t_io = _time.perf_counter()
                writer.write_observables(steps[:n_ok], obs_np["time"][:n_ok],
                                         {k: obs_np[k][:n_ok] for k in logged})
                io_time += _time.perf_counter() - t_io
            if n_ok < chunk:
                bad = int(steps[n_ok])
                t_bad = float(obs_np["time"][n_ok])
                what = ("non-finite positions or velocities" if not obs_np["finite"][n_ok]
                        else "fluid particles left the domain (through a wall)")
                raise SimulationError(
                    f"{what} at step {bad} (t = {t_bad:.4g} s): the run is unstable. "
                    f"Lower dt (now {config.dt:.3g} s), lower the stiffness, "
                    f"or raise the pressure iterations/viscosity"
                    + (" or the wheel inertia. " if has_body(case.state) else ". ")
                    + (f"Frames up to step {last_frame} are in {out}." if out else ""),
                    step=bad, time=t_bad)
            state, nbrs = new_state, new_nbrs
            # Frames every `every` steps, and always the final state.
            if writer is not None and ((int(state.step) - origin) % every == 0
                                       or c == n_chunks - 1):
                t_io = _time.perf_counter()
                writer.write_frame(state, nbrs)
                io_time += _time.perf_counter() - t_io
                last_frame = int(state.step)
            bar.update(chunk)
            if progress:
                bar.set_postfix(t=f"{float(state.time):.3f}s",
                                rho_err=f"{float(obs_np['density_error_mean'].mean()):.2%}")
    finally:
        bar.close()
        wall = _time.perf_counter() - t_wall0
        observables = {k: (np.concatenate(v) if v else np.zeros(0)) for k, v in logs.items()}
        done = int(observables["step"].size)
        run_now = done - previous  # steps computed by this call (the rest came from the file)
        summary = {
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
        if writer is not None:
            writer.finish(summary)
    return RunResult(state=state, observables=observables, summary=summary,
                     path=None if out is None else str(out), neighbours=nbrs)


def resume(path, frame: int = -1, t_end: float | None = None, out=None, *,
           progress: bool = True):
    """Continue the run stored in ``path`` from its frame ``frame`` (default: the last).

    Frames, observables and restart records after that frame are dropped and the run goes
    on to ``t_end`` (default: the run's own end time) with the same frame interval, so a
    run killed mid-way and resumed gives the file an uninterrupted run would have written.

    Args:
        path: trajectory written by ``simulate`` (also one whose run was killed).
        frame: index of the frame to continue from (negative: from the end).
        t_end: simulated end time, s (default: the stored t_end).
        out: write the continued trajectory here (default: ``path`` itself, rewritten).
        progress: show a progress bar.

    Returns:
        the ``RunResult`` of the continued part; its observables cover the whole run.
    """
    path = Path(path)
    traj = read_trajectory(path)
    extra = traj.extra
    if t_end is None:
        if "t_end" not in extra:
            raise ValueError(f"{path} does not record its end time: pass t_end")
        t_end = float(extra["t_end"])
    case = load_case(path, frame)
    return simulate(case, t_end=t_end, out=path if out is None else out,
                    frame_every=extra.get("frame_every"), progress=progress,
                    extra_metadata={k: v for k, v in extra.items()
                                    if k not in ("t_end", "frame_every", "frame_origin")},
                    frame_origin=extra.get("frame_origin", 0), continue_from=(path, frame))
