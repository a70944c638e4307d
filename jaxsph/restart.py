"""Continue a run from a stored frame: ``load_case`` (a Case at that frame) and ``resume``.

A frame holds the fluid state; its restart record (``/restart`` in the file) holds what the
state does not: the neighbour list's positions at its last rebuild and its capacities, and
the wheel's (θ, ω). With both, the resumed run repeats the uninterrupted one bit for bit:
the same rows in the same order, the same rebuild decisions, the same chunk boundaries.
"""
from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .config import Config
from .neighbours import make_neighbour_system
from .rigid import RigidBody, WheelState
from .scenarios import Case
from .state import BoundaryState, FluidState, Params, State
from .trajectory import _open, read_trajectory


def load_case(path, frame: int = -1) -> Case:
    """A ``Case`` whose state is frame ``frame`` of trajectory ``path`` (negative: from the
    end), with the neighbour list the run held at that frame.

    Works for any case the file came from (scenario builders or ``make_case`` with
    imported particles): it is rebuilt from the stored particles, volumes, wheel body,
    search box, config and params, not from the builder.
    """
    traj = read_trajectory(path)
    if traj.n_frames == 0:
        raise ValueError(f"{path} holds no complete frame to resume from")
    record = traj.restart_record(frame)
    if np.shape(record["neighbour_capacity"]) != (5,) or "neighbour_backend" not in traj.config:
        raise ValueError(f"{path} was written by an older jaxsph whose restart records this "
                         "version cannot replay bit for bit: rerun it, or start a new run from "
                         "its stored state with rebuild_case / read_points")
    fr = traj.frame(frame)
    config = Config.from_dict(traj.config)
    dim = config.dim
    with _open(path) as f:
        dtype = f["particles/fluid/position/value"].dtype
        xb = f["particles/boundary/position"][()]
        vol = f["particles/boundary/volume"][()]
        body = None
        if traj.has_wheel:
            w = f["particles/wheel"]
            body = RigidBody(samples=jnp.asarray(w["body_samples"][()]),
                             volume=jnp.asarray(w["volume"][()]), axle=jnp.asarray(w["axle"][()]))
    p = traj.params
    params = Params(**{k: jnp.asarray(np.asarray(v), dtype) for k, v in p.items()})
    wheel = None
    if body is not None:
        angle, omega = record["wheel_state"]
        wheel = WheelState(angle=jnp.asarray(angle), angular_velocity=jnp.asarray(omega))
    state = State(
        fluid=FluidState(x=jnp.asarray(fr["position"]), v=jnp.asarray(fr["velocity"]),
                         rho=jnp.asarray(fr["density"]), p=jnp.asarray(fr["pressure"])),
        boundary=BoundaryState(x=jnp.asarray(xb), v=jnp.zeros(xb.shape, dtype),
                               volume=jnp.asarray(vol)),
        time=jnp.asarray(fr["time"], dtype), step=jnp.asarray(fr["step"], jnp.int32),
        wheel=wheel, wheel_body=body)
    g = traj.geometry
    moving = None if body is None else np.zeros((body.samples.shape[0], dim))
    nsys = make_neighbour_system(np.asarray(fr["position"], float), np.asarray(xb, float),
                                 config.support_radius, config.skin, config.capacity_multiplier,
                                 x_moving=moving, origin=g["search_box_origin"],
                                 box=g["search_box"], backend=config.neighbour_backend)
    nbrs = nsys.restore(record["neighbour_reference"], record["neighbour_capacity"],
                        record["neighbour_error"], xb)
    return Case(state=state, params=params, config=config, geometry=g, neighbour_system=nsys,
                neighbours=nbrs, scenario=traj.scenario)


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
    from .driver import simulate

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
