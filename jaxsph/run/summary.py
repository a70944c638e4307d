"""The summary of a long run (``RunResult.summary``, the file's ``/summary``): particles,
steps, times, throughput, density errors, neighbour-list work, and the wheel's motion."""
from __future__ import annotations

import numpy as np

from ..core.rigid import has_body


def run_summary(case, stepping, observables, *, status: str, reason, previous: int,
                wall: float, compile_time, io_time: float, reallocations: int, state,
                neighbours, resumed_from: int | None = None) -> dict:
    """The summary of a run of ``case`` that ended with ``status`` ('completed',
    'interrupted', 'failed' for ``reason``).

    Args:
        stepping: ``FixedStep``/``AdaptiveStep`` (adds its extras: the adaptive dt).
        observables: name → (steps, ...) array of the whole run (a continued file's first).
        previous: the steps that came from the continued file (0: a new run).
        wall, compile_time, io_time: seconds of the run, of its first chunk (compile
            included; None if none ran), of writing.
        reallocations: times the neighbour list grew.
        state, neighbours: the final state and its list.
        resumed_from: the step a continued run started from (None: a new run).
    """
    done = int(observables["step"].size)
    run_now = done - previous  # steps computed by this call (the rest came from the file)
    nan = float("nan")
    summary = {
        "status": status,
        **({"reason": reason} if reason else {}),
        "scenario": case.scenario.get("name", "custom"),
        "fluid_particles": case.n_fluid,
        "boundary_particles": case.n_boundary,
        "steps": done,
        "dt_s": case.config.dt,
        "simulated_time_s": float(observables["time"][-1]) if done else float(state.time),
        "wall_time_s": wall,
        "first_chunk_incl_compile_s": compile_time,
        "write_time_s": io_time,
        "particle_steps_per_s": case.n_fluid * run_now / wall if wall > 0 else nan,
        "density_error_max": float(np.max(observables["density_error_max"])) if done else nan,
        "density_error_mean": (float(np.mean(observables["density_error_mean"])) if done
                               else nan),
        "neighbour_rebuilds": int(np.sum(observables["neighbour_rebuilt"])) if done else 0,
        "neighbour_reallocations": reallocations,
        "neighbour_capacity": int(neighbours.max_occupancy),
    }
    summary.update(stepping.summary(observables, previous))
    if resumed_from is not None:
        summary["resumed_from_step"] = resumed_from
        summary["steps_this_run"] = run_now
    if has_body(case.state) and done:
        summary.update(wheel_summary(case, observables))
    return summary


def wheel_summary(case, observables) -> dict:
    """The wheel's part of the summary: its angle at the end (rad), its peak and final
    angular velocity (rad/s, the peak's time in s) and its peak |torque|."""
    omega = observables["wheel_angular_velocity"]
    k = int(np.argmax(np.abs(omega)))
    return {
        "wheel_samples": case.state.wheel_body.n_samples,
        "wheel_angle_final_rad": float(observables["wheel_angle"][-1]),
        "wheel_omega_peak_rad_s": float(omega[k]),
        "wheel_omega_peak_time_s": float(observables["time"][k]),
        "wheel_omega_final_rad_s": float(omega[-1]),
        "wheel_torque_peak": float(np.max(np.abs(observables["wheel_torque"]))),
    }
