"""Multiple shooting from a reference trajectory: short segments restarted from its stored
frames and scored on its following frames.

Free-surface impacts are chaotic: the derivative of a long run w.r.t. a parameter grows
like e^{λt} and is useless past a horizon of a few dozen steps after the surge hits the
wheel (``jaxsph.sensitivity``). Multiple shooting keeps every gradient inside that horizon
and still uses the whole event: the reference (an H5MD file written by ``simulate``, or
its ``Trajectory``) is cut into segments of K steps; segment b starts from the reference's
stored state at its start frame (fluid x, v, ρ, p; wheel θ, ω from the frame's restart
record), runs K steps with the trial parameters, and is compared with the reference over
those K steps. All segments run as one ``vmap``-ed batch (one compiled program; each
member has its own start state and neighbour list). Where the frames are sparser than the
segments can be long (``simulate``'s default writes one every 50 steps), a segment of K
steps starts at every frame and is scored on the per-step observables alone
(``default_segment_steps``, ``make_segments``); with none of those to score the fit
refuses up front, naming the frame interval it needs.

Quantities compared (``quantities``: name → weight):

* any per-step observable the trajectory stores (``Observables`` field names, e.g.
  ``wheel_angular_velocity``, ``wheel_torque``, ``kinetic_energy``,
  ``density_error_mean``, probe readings): every one of the K steps;
* ``position``, ``velocity``: every fluid particle's, at the reference frames inside the
  segment (K must then be a multiple of the frame interval; shorter segments have none).

The loss is Σ_q w_q · mean((pred_q − ref_q)²) / s_q², the mean over every compared entry
of every segment; s_q² is mean(ref_q²) over those entries, except for ``position``, where
it is the mean squared displacement since the segment's start (positions themselves are
~1 m and would hide any error). ``residuals`` returns the vector r with Σ r² = loss, so
Gauss–Newton and Adam work on the same function.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..core.settings import positive_int
from ..core.rigid import WheelState, has_body, moving_positions
from ..core.state import FluidState
from ..io.h5md import Trajectory, observables_of, read_trajectory
from ..neighbours.system import Capacities, MAX_REALLOCATIONS, Overflow
from ..errors import NeighbourOverflowError
from .rollout import NoCheckpoint, StepCheckpoint, compiled_rollout
from .sensitivity import DEFAULT_GROWTH_FACTOR, _horizon, sensitivity
from .param_names import with_params

__all__ = ["DEFAULT_QUANTITIES", "DEFAULT_SEGMENT_GROWTH", "FRAME_SEGMENT_GROWTH",
           "MAX_DEFAULT_SEGMENT_STEPS",
           "PARTICLE_QUANTITIES", "Segments", "default_segment_steps", "denser_frames_text",
           "loss_functions", "make_segments", "read_reference", "segment_length",
           "segment_predictions", "trustworthy_steps"]

#: Particle fields compared at the reference's frames (the rest are per-step observables).
PARTICLE_QUANTITIES = ("position", "velocity")
#: ``quantities`` when none are given: with a wheel its ω, and the particles' velocities
#: (they carry ν and k where the wheel does not); without one, velocities. Not the torque:
#: during an impact it is a train of pressure spikes whose misfit is rough in the
#: parameters. On the tiny twin of tests/test_shooting.py (dx 0.1, from 3ν*, 0.5k*)
#: Gauss–Newton stalled at 2.4ν* with the torque in the loss and reached ν* to 1e-11
#: without it. Ask for ``wheel_torque`` explicitly where it is smooth enough.
DEFAULT_QUANTITIES = {"wheel_angular_velocity": 1.0, "velocity": 1.0}
#: The longest default segment, steps (and how far past the impact the default's
#: sensitivity probe runs).
MAX_DEFAULT_SEGMENT_STEPS = 100
#: Default segments end where the state's derivative has grown this many times since the
#: surge hit the wheel — far inside the 1e3× horizon that marks where gradients stop
#: agreeing with finite differences. Gauss–Newton needs the residuals nearly linear in
#: log p over its steps (a factor 3 in ν), not only a correct derivative. Fits of (ν, k)
#: from 3ν*, 0.5k* (float64, experiments/shooting_defaults.py), scored on ω alone (frames
#: every 50 steps): the 2D waterwheel at dx 0.04, ν* = 0.005 m²/s (2× growth after 19
#: steps, 3× after 29, 10× after 46) recovered both to 1e-13 with segments of 10 and 19
#: steps and stalled at 2.5ν* with 29 and 3.2ν* with 46; the dx 0.1 twin of
#: tests/test_shooting.py (2× after 7, 3× after 12, 10× after 30) recovered them with 5, 7
#: and 10 steps and stalled with 12, 15, 20 and 30. With frames every 5 steps (velocities
#: compared too) 15 steps converged there and 30 stalled at 1.5ν*. (The earlier 10× rule
#: converged only where rounding down to frames every 10 steps cut it short.)
DEFAULT_SEGMENT_GROWTH = 2.0
#: A default segment may still be one frame interval F long, past the 2× length, while the
#: derivative grows at most this much within those F steps: one frame inside, so the
#: particles' velocities are compared too. Every twin measured with frames every 10 steps
#: converged so (tests/test_shooting.py, notebooks/fit_viscosity.ipynb: 10 steps where the
#: derivative grew 2× within 2; experiments/twin_fit.py).
FRAME_SEGMENT_GROWTH = 10.0


@dataclasses.dataclass
class Segments:
    """The shooting segments of a reference (what ``make_segments`` returns).

    B segments of K steps; m = K // F reference frames inside each (F: frame interval; m = 0
    when K < F: the reference's frames are sparser than the segments, which are then scored
    on per-step observables only).

    Attributes:
        start_frames: (B,) reference frame index each segment starts from.
        start_steps: (B,) its step number.
        steps: K, steps per segment.
        frame_interval: F, steps between the reference's frames.
        states: the B start ``State``s, stacked (leading axis B).
        neighbours: their neighbour lists, stacked (one common capacity).
        quantities: name → weight of each compared quantity.
        reference: name → the reference values the segments are scored on: observables
            (B, K, ...) at steps start + 1 … start + K; ``position``/``velocity``
            (B, m, N, D) at the frames start + F … start + K (none when m = 0).
        scale: name → s_q (see the module doc), in the quantity's unit.
        time: (B, K) the time of each compared step, s.
        dropped: default quantities left out because no frame lies inside a segment
            (K < F: ``position``/``velocity`` cannot be compared), e.g. ('velocity',).
    """

    start_frames: np.ndarray
    start_steps: np.ndarray
    steps: int
    frame_interval: int
    states: object
    neighbours: object
    quantities: dict
    reference: dict
    scale: dict
    time: np.ndarray
    dropped: tuple = ()

    @property
    def n_segments(self) -> int:
        return int(self.start_frames.size)

    def state(self, b: int):
        """The start ``State`` of segment ``b`` (unstacked)."""
        return jax.tree_util.tree_map(lambda a: a[b], self.states)

    def neighbour_list(self, b: int):
        """The neighbour list of segment ``b`` (unstacked)."""
        return jax.tree_util.tree_map(lambda a: a[b], self.neighbours)


# ------------------------------------------------------------------ the reference
def read_reference(case, reference) -> Trajectory:
    """``reference`` (an H5MD path or a ``Trajectory``) opened and checked against ``case``:
    same scenario, particle counts, walls, wheel and time step, fixed steps. ValueError
    naming what differs otherwise."""
    if isinstance(reference, (str, Path)):
        traj = read_trajectory(reference)
    elif isinstance(reference, Trajectory):
        traj = reference
    else:
        raise ValueError(f"reference={reference!r} must be an H5MD trajectory file (path) or a "
                         "jaxsph.Trajectory (jaxsph.read_trajectory(path)); write one with "
                         "jaxsph.simulate(case, t_end, out='ref.h5')")
    where = f"reference {traj.path}"
    name, case_name = traj.scenario.get("name"), case.scenario.get("name")
    if name != case_name:
        raise ValueError(f"{where} is a {name!r} run but the case is a {case_name!r}: fit a "
                         f"case built like the reference (e.g. jaxsph.load_case(path, 0))")
    if traj.dim != case.config.dim or traj.n_fluid != case.n_fluid:
        raise ValueError(f"{where} holds {traj.n_fluid} fluid particles in {traj.dim}D, the case "
                         f"{case.n_fluid} in {case.config.dim}D: build the case with the "
                         f"reference's dx={traj.config.get('dx')} (or jaxsph.load_case(path, 0))")
    xb = np.asarray(case.state.boundary.x)
    if traj.boundary_position.shape != xb.shape or not np.allclose(
            traj.boundary_position, xb, rtol=0, atol=1e-6 * max(case.config.dx, 1e-30)):
        raise ValueError(f"{where} has other walls ({traj.boundary_position.shape[0]} samples, "
                         f"the case {xb.shape[0]}): build the case with the reference's "
                         f"geometry (scenario {traj.scenario})")
    n_wheel = case.state.wheel_body.n_samples if has_body(case.state) else 0
    if traj.has_wheel != (n_wheel > 0) or traj.n_wheel != n_wheel:
        raise ValueError(f"{where} has a wheel of {traj.n_wheel} samples, the case one of "
                         f"{n_wheel}: build the case with the reference's wheel")
    n_bodies = 0 if case.state.bodies is None else case.state.bodies.n_bodies
    if traj.n_bodies != n_bodies:
        raise ValueError(f"{where} has {traj.n_bodies} free bodies, the case {n_bodies}: build "
                         "the case with the reference's bodies")
    dt = traj.config.get("dt")
    if dt is None or not math.isclose(float(dt), case.config.dt, rel_tol=1e-12):
        raise ValueError(f"{where} was run with dt={dt} s, the case has dt={case.config.dt} s: "
                         f"segments are compared step by step, so build the case with "
                         f"dt={dt}")
    if traj.config.get("time_step", "fixed") != "fixed" or case.config.adaptive:
        raise ValueError(f"{where}: shooting needs fixed time steps in the reference and the "
                         "case (time_step='fixed'): adaptive runs are forward-only")
    if traj.n_frames < 2:
        raise ValueError(f"{where} holds {traj.n_frames} frame(s): a segment needs a start "
                         "frame and a later one; write the reference with more frames "
                         "(simulate(..., frame_every=...))")
    return traj


def frame_grid(traj: Trajectory) -> tuple:
    """(F, frames): the steps F between the reference's frames and the (T',) indices of the
    frames on that grid (steps s0, s0 + F, s0 + 2F, …). A last frame off the grid (a run's
    end between two frame steps) is left out; frames must otherwise be evenly spaced."""
    steps = np.asarray(traj.steps, np.int64)
    gaps = np.diff(steps)
    if gaps.size == 0 or np.any(gaps <= 0):
        raise ValueError(f"reference {traj.path} needs at least two frames at increasing steps "
                         f"(steps {steps.tolist()[:8]})")
    f = int(gaps[0])
    on = np.flatnonzero((steps - steps[0]) % f == 0)
    if not np.array_equal(steps[on], steps[0] + f * np.arange(on.size)) or (
            on.size < steps.size - 1 or (on.size == steps.size - 1 and on[-1] != steps.size - 2)):
        raise ValueError(f"reference {traj.path} has unevenly spaced frames (steps "
                         f"{steps.tolist()[:8]}…): shooting needs a constant frame interval; "
                         "rewrite it with one simulate(..., frame_every=F) run")
    return f, on


def _check_quantities(case, traj, quantities) -> dict:
    stored = observables_of(case)
    valid = sorted(set(stored) | set(PARTICLE_QUANTITIES))
    if quantities is None:
        quantities = {k: w for k, w in DEFAULT_QUANTITIES.items()
                      if k in PARTICLE_QUANTITIES or k in stored}
    elif isinstance(quantities, str):
        quantities = {quantities: 1.0}
    elif not isinstance(quantities, dict):
        try:
            quantities = {q: 1.0 for q in quantities}
        except TypeError:
            raise ValueError(f"quantities={quantities!r} must be a dict name → weight or a list "
                             f"of names from {valid}") from None
    if not quantities:
        raise ValueError(f"quantities is empty: give what to compare, e.g. "
                         f"{{'wheel_angular_velocity': 1.0, 'velocity': 1.0}} (from {valid})")
    have = set(traj.observable_names)
    for q, w in quantities.items():
        if q not in valid:
            raise ValueError(f"quantity {q!r} is not something a segment can be scored on: "
                             f"choose from {valid}")
        if q in stored and stored[q] not in have:
            raise ValueError(f"reference {traj.path} does not store the observable {q!r} "
                             f"(/observables/{stored[q]}): choose from "
                             f"{sorted(k for k, p in stored.items() if p in have)} or "
                             f"{list(PARTICLE_QUANTITIES)}")
        if not (isinstance(w, (int, float, np.floating)) and not isinstance(w, bool)
                and math.isfinite(w) and w >= 0):
            raise ValueError(f"quantities[{q!r}]={w!r}: a weight must be a finite number >= 0")
    if not any(w > 0 for w in quantities.values()):
        raise ValueError("every quantity has weight 0: give at least one a positive weight")
    return {q: float(w) for q, w in quantities.items()}


def _start_state(case, traj, frame: int, dtype):
    """The ``State`` at reference frame ``frame``: fluid from the frame, wheel (θ, ω) from
    its restart record (or, without one, from the wheel observables of that step)."""
    fr = traj.frame(frame, parked=True)  # the state's every row
    wheel = WheelState.zero(dtype)
    if traj.has_wheel:
        try:
            angle, omega = traj.restart_record(frame)["wheel_state"]
        except KeyError:
            angle, omega = _observable_at(traj, "wheel/angle", fr["step"]), _observable_at(
                traj, "wheel/angular_velocity", fr["step"])
        wheel = WheelState(angle=jnp.asarray(angle, dtype),
                           angular_velocity=jnp.asarray(omega, dtype))
    s = case.state
    bodies = s.bodies
    if bodies is not None:  # their pose and motion at the frame (the density is the fit's)
        bodies = dataclasses.replace(bodies, **_body_motion(traj, frame, fr["step"], dtype))
    return dataclasses.replace(
        s, fluid=FluidState(x=jnp.asarray(fr["position"], dtype), v=jnp.asarray(fr["velocity"], dtype),
                            rho=jnp.asarray(fr["density"], dtype),
                            p=jnp.asarray(fr["pressure"], dtype)),
        time=jnp.asarray(fr["time"], dtype), step=jnp.asarray(fr["step"], jnp.int32),
        wheel=wheel, time_residual=jnp.zeros((), dtype), bodies=bodies)


def _body_motion(traj, frame: int, step: int, dtype) -> dict:
    """The free bodies' position, velocity, orientation and angular velocity at reference
    frame ``frame`` (of step ``step``): from its restart record, else from the body
    observables of that step."""
    names = ("position", "velocity", "orientation", "angular_velocity")
    try:
        record = traj.restart_record(frame)
        return {n: jnp.asarray(record[f"body_{n}"], dtype) for n in names}
    except KeyError:
        return {n: jnp.asarray(_observable_at(traj, f"bodies/{n}", step), dtype) for n in names}


def _observable_at(traj, path, step):
    steps, _, values = traj.observable(path)
    hit = np.flatnonzero(steps == step)
    if step == 0 and not hit.size:
        return 0.0  # the initial state: the builder's (θ, ω) = (0, 0) unless set otherwise
    if not hit.size:
        raise ValueError(f"reference {traj.path}: frame at step {step} has neither a restart "
                         f"record nor the observable {path} of that step")
    return float(values[hit[-1]])


# ------------------------------------------------------------------ segments
def make_segments(case, reference, segment_steps: int, *, quantities=None, start_frames=None,
                  minimum: Capacities | None = None) -> Segments:
    """Cut ``reference`` into segments of ``segment_steps`` steps (see the module doc).

    Args:
        case: the case the segments run with (config, walls, wheel body, neighbour system).
        reference: H5MD path or ``Trajectory`` (checked by ``read_reference``).
        segment_steps: K, at most the reference's length, and either a multiple of the
            reference's frame interval F (segments end on frames) or shorter than F: then
            each segment starts at a frame and is scored on the K per-step observables after
            it, with no frame inside it, so ``position``/``velocity`` cannot be compared —
            the default quantities leave them out (``Segments.dropped``), named ones raise.
            A reference with too sparse frames for the trustworthy length takes this way:
            its observables are stored every step even where its frames are not.
        quantities: name → weight (or a list of names: weight 1; default
            ``DEFAULT_QUANTITIES`` that the reference has).
        start_frames: the frames segments start from (default every K/F-th frame from the
            first, as many as fit: consecutive segments covering the reference; with K < F
            every frame).
        minimum: least neighbour-list capacities (e.g. a grown list's).
    """
    traj = read_reference(case, reference)
    named = quantities is not None
    quantities = _check_quantities(case, traj, quantities)
    f, grid = frame_grid(traj)
    first, last = int(traj.steps[grid[0]]), int(traj.steps[grid[-1]])
    length = last - first
    k = positive_int("segment_steps", segment_steps, "steps per shooting segment")
    if k > length:
        raise ValueError(f"segment_steps={k} is longer than the reference ({length} steps from "
                         f"step {first} to {last}, frames every {f}): use at most {length}, or "
                         "a longer reference")
    if k > f and k % f:
        lo = max(f, k // f * f)
        raise ValueError(f"segment_steps={k} is not a multiple of the reference's frame interval "
                         f"({f} steps): segments start and end on frames; use {lo} or {lo + f} "
                         f"(or fewer than {f}: scored on per-step observables only)")
    m = k // f  # reference frames inside a segment (after its start)
    dropped = ()
    if m == 0:
        parts = [q for q in quantities if q in PARTICLE_QUANTITIES]
        if parts and named:
            raise ValueError(
                f"quantities {parts} are compared at the reference's frames, every {f} steps, "
                f"but segments of {k} steps see none after their start: leave them out (score "
                f"on per-step observables such as 'wheel_angular_velocity'), or "
                + denser_frames_text(case, traj, k))
        dropped = tuple(parts)
        quantities = {q: w for q, w in quantities.items() if q not in PARTICLE_QUANTITIES}
        if not any(w > 0 for w in quantities.values()):
            raise ValueError(
                f"reference {traj.path} has frames every {f} steps, so segments of {k} steps "
                f"see no frame to compare the particles' "
                f"{'/'.join(parts)} with, and the default quantities have no per-step "
                f"observable of this case (without a wheel there is no ω): "
                + denser_frames_text(case, traj, k)
                + "; or name per-step observables, e.g. quantities=['kinetic_energy']")
    per = max(1, m)
    # the last step a segment may reach: the last frame on the grid when it compares frames,
    # else the last stored step (the observables run to the end of the reference)
    end = last if m else int(traj.steps[-1])
    usable = grid[traj.steps[grid] + k <= end]  # frames a whole segment can start from
    if start_frames is None:
        starts = usable[::per]
    else:
        starts = np.asarray(start_frames)
        if starts.ndim != 1 or starts.size == 0 or not np.issubdtype(starts.dtype, np.integer):
            raise ValueError(f"start_frames={start_frames!r} must be a non-empty list of frame "
                             "indices")
        starts = np.where(starts < 0, starts + traj.n_frames, starts).astype(np.int64)
        bad = [int(s) for s in starts if s not in usable]
        if bad:
            raise ValueError(f"start_frames {bad}: a segment of {k} steps must start at one of "
                             f"the frames {usable.tolist()[:6]}{'…' if usable.size > 6 else ''} "
                             f"(frames every {f} steps; it must end by step {end})")
    position = {int(i): j for j, i in enumerate(grid)}  # frame index → place on the grid
    dtype = jnp.result_type(case.state.fluid.x)
    states = [_start_state(case, traj, int(s), dtype) for s in starts]
    start_steps = np.asarray([int(traj.steps[s]) for s in starts], np.int64)
    ref, scale = {}, {}
    frames = {}
    for q in quantities:
        if q in PARTICLE_QUANTITIES:
            at = [[int(grid[position[int(s)] + j]) for j in range(m + 1)] for s in starts]
            for i in {i for row in at for i in row} - set(frames):
                frames[i] = traj.frame(i, parked=True)  # row for row as the state
            field = "position" if q == "position" else "velocity"
            vals = np.stack([[frames[i][field] for i in row[1:]] for row in at])
            if q == "position":
                x0 = np.stack([frames[row[0]]["position"] for row in at])[:, None]
                s2 = float(np.mean((vals - x0) ** 2))
            else:
                s2 = float(np.mean(vals.astype(float) ** 2))
            ref[q] = vals
        else:
            steps, _, values = traj.observable(observables_of(case)[q])
            pos = np.searchsorted(steps, start_steps[:, None] + np.arange(1, k + 1))
            pos = np.minimum(pos, len(steps) - 1)
            if not np.all(steps[pos] == start_steps[:, None] + np.arange(1, k + 1)):
                raise ValueError(f"reference {traj.path} lacks the observable {q!r} at some steps "
                                 "of the segments (a cut-short file?): choose start_frames "
                                 "inside what it holds")
            vals = values[pos]
            s2 = float(np.mean(np.asarray(vals, float) ** 2))
            ref[q] = vals
        if not (s2 > 0 and math.isfinite(s2)):
            if dropped and math.isfinite(s2) and all(
                    not np.any(np.asarray(v, float)) for v in ref.values()):
                raise ValueError(
                    f"quantity {q!r} is zero over every segment ({starts.size} of {k} steps, "
                    f"one per frame, frames every {f} steps) and the particles' "
                    f"{'/'.join(dropped)} need a frame inside a segment: nothing is left to "
                    "fit; " + denser_frames_text(case, traj, k))
            raise ValueError(f"quantity {q!r} is {'not finite' if not math.isfinite(s2) else 'zero'} "
                             f"over every segment of the reference, so its relative misfit is "
                             f"undefined: leave it out of quantities (or start the segments where "
                             f"it is non-zero, start_frames=...)")
        scale[q] = math.sqrt(s2)
    nsys = case.neighbour_system
    nbrs = common_lists(nsys, states, minimum)
    stack = lambda xs: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
    time = (start_steps[:, None] + np.arange(1, k + 1)) * case.config.dt
    return Segments(start_frames=starts, start_steps=start_steps, steps=k, frame_interval=f,
                    states=stack(states), neighbours=stack(nbrs), quantities=quantities,
                    reference={q: jnp.asarray(v, dtype) for q, v in ref.items()}, scale=scale,
                    time=time, dropped=dropped)


def denser_frames_text(case, traj, k: int) -> str:
    """How to write a reference whose frames are close enough for segments of ``k`` steps:
    frames every F' ≤ k steps (F' a multiple of the chunk length, which may be lowered),
    as a ``simulate`` call."""
    chunk = int(case.config.chunk_length)
    t_end = traj.extra.get("t_end") if traj.path is not None else None
    t_end = float(traj.times[-1]) if t_end is None else float(t_end)
    where = Path(str(traj.path)) if traj.path is not None else Path("reference.h5")
    if k >= chunk:
        every, run = k // chunk * chunk, "case"
    else:
        every = k
        run = ("dataclasses.replace(case, config=dataclasses.replace(case.config, "
               f"chunk_length={k}))")
    return (f"write the reference with frames every {every} steps (at most the {k}-step "
            f"segments), e.g. jaxsph.simulate({run}, t_end={t_end:.10g}, "
            f"out='{where.with_name(f'{where.stem}_every{every}.h5')}', frame_every={every}) "
            "(frames go between chunks of "
            f"chunk_length steps); measured data: states every <= {k} steps")


def common_lists(nsys, states, minimum: Capacities | None = None) -> list:
    """One neighbour list per start state, all with the same capacities (the largest any
    of them needs, at least ``minimum``): they are stacked into one batch."""
    def alloc(s, least):
        return nsys.allocate(s.fluid.x, s.boundary.x, x_moving=moving_positions(s), minimum=least)

    lists = [alloc(s, minimum) for s in states]
    caps = [nb.capacities for nb in lists]
    top = Capacities(*(max(getattr(c, name) for c in caps) for name in Capacities.ORDER))
    return [nb if nb.capacities == top else alloc(s, top) for nb, s in zip(lists, states)]


def grow_lists(nsys, segments: Segments, overflow) -> Segments:
    """``segments`` with every list grown for the parts that ``overflow`` (flags with a
    leading (B,) axis) says ran out of room."""
    flags = Overflow(*(np.asarray(a) for a in overflow.flags())).host()
    nb0 = segments.neighbour_list(0)
    st0 = segments.state(0)
    grown = nsys.grow(nb0, st0.fluid.x, st0.boundary.x, overflow=flags,
                      x_moving=moving_positions(st0))
    states = [segments.state(b) for b in range(segments.n_segments)]
    lists = common_lists(nsys, states, grown.capacities)
    stack = lambda xs: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
    return dataclasses.replace(segments, neighbours=stack(lists))


# ------------------------------------------------------------------ running the segments
@functools.lru_cache(maxsize=16)
def _segment_fn(config, neighbour_system, k: int, f: int, observed: tuple, particles: tuple,
                checkpoint):
    """``run(state, nbrs, params) -> (pred dict, overflow)``: one segment of k steps in
    k/f blocks of f (the particle fields are read at each block's end); one block of k
    when k < f (no frame inside the segment: no particle fields)."""
    if k < f:
        if particles:
            raise ValueError(f"{particles} are compared at frames every {f} steps: a segment "
                             f"of {k} steps has none inside it")
        f = k
    run = compiled_rollout(config, neighbour_system, f, checkpoint)

    def segment(state, nbrs, params):
        def block(carry, _):
            s, nb = carry
            s, nb, obs = run(s, nb, params)
            fields = {"position": s.fluid.x, "velocity": s.fluid.v}
            return (s, nb), ({q: getattr(obs, q) for q in observed},
                             {q: fields[q] for q in particles})

        (_, nb), (obs, parts) = lax.scan(block, (state, nbrs), None, length=k // f)
        pred = {q: v.reshape((k,) + v.shape[2:]) for q, v in obs.items()}
        pred.update(parts)  # (m, N, D)
        return pred, nb.overflow

    return segment


@functools.lru_cache(maxsize=16)
def _residuals(config, neighbour_system, k: int, f: int, quantities: tuple, names: tuple,
               checkpoint):
    observed = tuple(q for q, _ in quantities if q not in PARTICLE_QUANTITIES)
    particles = tuple(q for q, _ in quantities if q in PARTICLE_QUANTITIES)
    segment = _segment_fn(config, neighbour_system, k, f, observed, particles, checkpoint)
    batched = jax.vmap(segment, in_axes=(0, 0, None))

    def residuals(theta, base, states, nbrs, reference, scale):
        params = with_params(base, {n: jnp.exp(theta[n]) for n in names})
        pred, overflow = batched(states, nbrs, params)
        parts = []
        for q, w in quantities:
            diff = (pred[q] - reference[q]) / scale[q]
            parts.append(jnp.sqrt(w / diff.size) * diff.ravel())
        return jnp.concatenate(parts), overflow

    return residuals


@functools.lru_cache(maxsize=16)
def loss_functions(config, neighbour_system, k: int, f: int, quantities: tuple, names: tuple,
                   method: str):
    """The jitted function a fit of a batch of segments evaluates, and its trace counter.

    Arguments of the function: ``(theta, base, states, nbrs, reference, scale)``:
    ``theta`` name → log of each fitted ``Params`` field, ``base`` the other params,
    the segments' stacked start states and lists (vmapped over their leading axis), the
    reference values and scales s_q (``Segments``). ``quantities`` is ((name, weight),
    ...) (static). The residual vector r has Σ r² = the loss of the module doc.

    ``method`` 'gauss-newton': returns ``((r, J), overflow)`` with J name → ∂r/∂θ_name
    (forward mode: one tangent per fitted name, no stored history); 'adam': returns
    ``((loss, grad), overflow)`` (reverse mode through step-checkpointed segments).
    """
    traces = [0]
    if method == "gauss-newton":
        residuals = _residuals(config, neighbour_system, k, f, quantities, names,
                               NoCheckpoint())

        def fn(theta, *args):
            traces[0] += 1  # Python side effect: once per trace

            def with_value(th):
                r, overflow = residuals(th, *args)
                return r, (r, overflow)

            jac, (r, overflow) = jax.jacfwd(with_value, has_aux=True)(theta)
            return (r, jac), overflow
    else:
        residuals = _residuals(config, neighbour_system, k, f, quantities, names,
                               StepCheckpoint())

        def loss(theta, *args):
            traces[0] += 1
            r, overflow = residuals(theta, *args)
            return jnp.sum(r * r), overflow

        def fn(theta, *args):
            (value, overflow), grad = jax.value_and_grad(loss, has_aux=True)(theta, *args)
            return (value, grad), overflow

    return jax.jit(fn), traces


def segment_predictions(case, params, segments: Segments, *, batched: bool = True) -> dict:
    """What each segment predicts with ``params``: name → array shaped like
    ``segments.reference[name]``.

    ``batched=True`` runs every segment in one vmapped call (what the fit does); False runs
    them one by one with ``rollout``-style calls (the check that the batch changes nothing).
    """
    observed = tuple(q for q in segments.quantities if q not in PARTICLE_QUANTITIES)
    particles = tuple(q for q in segments.quantities if q in PARTICLE_QUANTITIES)
    run = _prediction_fn(case.config, case.neighbour_system, segments.steps,
                         segments.frame_interval, observed, particles, batched)
    if batched:
        pred, overflow = run(segments.states, segments.neighbours, params)
        _raise_overflow(overflow)
        return {q: np.asarray(v) for q, v in pred.items()}
    out = []
    for b in range(segments.n_segments):
        pred, overflow = run(segments.state(b), segments.neighbour_list(b), params)
        _raise_overflow(overflow)
        out.append(pred)
    return {q: np.stack([np.asarray(p[q]) for p in out]) for q in out[0]}


@functools.lru_cache(maxsize=16)
def _prediction_fn(config, neighbour_system, k, f, observed, particles, batched):
    seg = _segment_fn(config, neighbour_system, k, f, observed, particles, NoCheckpoint())
    return jax.jit(jax.vmap(seg, in_axes=(0, 0, None)) if batched else seg)


def _raise_overflow(overflow):
    if overflow.host().any():
        raise NeighbourOverflowError(
            "a segment's neighbour list overflowed: grow it (shooting.grow_lists) or build the "
            "segments with a larger minimum capacity")


def evaluate(fn, segments: Segments, nsys, *args):
    """``fn(*args, states, nbrs, reference, scale)`` → (outputs, segments): on overflow the
    segments' lists are grown and the batch re-run (at most ``MAX_REALLOCATIONS`` times);
    the segments returned hold the lists that worked."""
    for _ in range(MAX_REALLOCATIONS + 1):
        out, overflow = fn(*args, segments.states, segments.neighbours, segments.reference,
                           segments.scale)
        if not overflow.host().any():
            return out, segments
        segments = grow_lists(nsys, segments, overflow)
    raise NeighbourOverflowError(f"the segments' neighbour lists still overflow after "
                                 f"{MAX_REALLOCATIONS} re-allocations")


# ------------------------------------------------------------------ the default length
def default_segment_steps(case, reference, params, names, *,
                          growth_factor: float = DEFAULT_SEGMENT_GROWTH,
                          cap: int = MAX_DEFAULT_SEGMENT_STEPS, explain: bool = False):
    """K for segments well inside the trustworthy window, and the ``Sensitivity`` it came
    from (measured with the 1e3× ``DEFAULT_GROWTH_FACTOR``, so ``horizon_text`` can warn);
    with ``explain`` also a short text saying why K (what ``fit`` prints).

    ``jaxsph.sensitivity`` (forward mode, w.r.t. ``names`` at ``params``) is run from the
    reference's last frame before the wheel first turns (frame 0 without a wheel) for up to
    ``cap`` steps past that turn; the steps h after the impact until the state's derivative
    has grown ``growth_factor``× (default 2×, see ``DEFAULT_SEGMENT_GROWTH``) are taken at
    the most violent part of the event, so every segment of h steps is at least as linear.
    h is at most ``cap`` and the reference's length (the probed steps after the impact when
    the growth is not reached within them). Names whose tangent is still zero just before
    the impact (the wheel's friction: ω = 0 there) are left out of h unless all are
    (``informative_names``). With the reference's frame interval F:

    * h ≥ F: K = h rounded down to whole frames;
    * h < F, but the derivative grows at most ``FRAME_SEGMENT_GROWTH`` (10×) within F
      steps: K = F (one frame inside a segment: the velocities are compared too);
    * frames sparser than that (``simulate``'s default writes one every chunk, 50 steps):
      K = h, one segment starting at each frame and scored on the per-step observables of
      its first h steps (``make_segments``; the observables are stored every step).
      Rounding up to F instead — the earlier rule — made the fit crawl: on the 2D
      waterwheel at dx 0.04 (ν* = 0.005 m²/s, from 3ν*, 0.5k*) segments of 50 steps moved
      ν from 0.015 to 0.0143 in 7 iterations; K = h = 19 recovers ν and k to 1e-13 in 9.
    """
    traj = read_reference(case, reference)
    f, grid = frame_grid(traj)
    length = int(traj.steps[grid[-1]] - traj.steps[grid[0]])
    start, first_turn = 0, None
    if traj.has_wheel:
        steps, _, omega = traj.observable("wheel/angular_velocity")
        turning = np.flatnonzero(np.asarray(omega) != 0)
        if turning.size:
            first_turn = int(steps[turning[0]])
            before = grid[traj.steps[grid] < first_turn]
            start = int(before[-1]) if before.size else int(grid[0])
    offset = int(traj.steps[start])
    lead = 0 if first_turn is None else first_turn - offset  # steps before the impact
    n = max(1, min(int(traj.steps[-1]) - offset, lead + cap + 1))
    state = _start_state(case, traj, start, jnp.result_type(case.state.fluid.x))
    nbrs = common_lists(case.neighbour_system, [state])[0]
    # growth alone sets the segment length (the secant check would triple the probe's cost
    # and a segment 2× inside the growth horizon is far inside the rough step as well)
    sens = sensitivity(case, params, n, wrt=names, growth_factor=DEFAULT_GROWTH_FACTOR,
                       secant_steps=(), state=state, neighbours=nbrs)
    # not reached: as long as the probe ran past the impact (cap, or less where the
    # reference ends sooner), which is what is known to be inside the window
    k, why = segment_length(sens, f, max(n - lead, 1), min(cap, length), growth_factor)
    return (k, sens, why) if explain else (k, sens)


def segment_length(sens, f: int, probed: int, longest: int,
                   growth_factor: float = DEFAULT_SEGMENT_GROWTH) -> tuple:
    """(K, why): the rule of ``default_segment_steps`` for a measured ``sens``, frames every
    ``f`` steps, ``probed`` steps after the impact (what a growth not reached stands for)
    and segments at most ``longest`` steps."""
    h, name = trustworthy_steps(sens, growth_factor)
    grown = (f"the derivative w.r.t. {name} grows {growth_factor:g}× within {h} steps of the "
             "impact" if h is not None else
             f"the derivative grows less than {growth_factor:g}× within the {probed} steps "
             "probed after the impact")
    h = max(1, min(probed if h is None else h, longest))
    wide, _ = trustworthy_steps(sens, FRAME_SEGMENT_GROWTH)
    wide = probed if wide is None else wide
    if h >= f:
        k = h // f * f
        return k, grown + ("" if k == h else f", rounded down to whole frames (every {f} steps)")
    if f <= min(wide, longest):
        return f, (f"one frame interval: {grown}, but at most {FRAME_SEGMENT_GROWTH:g}× "
                   f"within the {f} steps to the next frame")
    return h, f"{grown}; the frames, every {f} steps, are sparser: one segment per frame"


def trustworthy_steps(sens, growth_factor: float = DEFAULT_SEGMENT_GROWTH) -> tuple:
    """(h, name): the fewest steps after the impact in which the tangent of one of the
    informative names of ``sens`` (``informative_names``) grows ``growth_factor``×, and
    that name; (None, None) when none does within the probe."""
    reached = [(h, n) for h, n in ((grown_after_impact(sens, n, growth_factor), n)
                                   for n in informative_names(sens)) if h is not None]
    return min(reached) if reached else (None, None)


def segment_plan_text(segments: Segments, why: str | None = None) -> str:
    """One line on the segments a fit runs: how many, how long and why, what is compared."""
    k, f, b = segments.steps, segments.frame_interval, segments.n_segments
    why = why or f"segment_steps given; frames every {f} steps"
    text = f"fit: {b} segments of {k} steps ({why}); scored on {', '.join(segments.quantities)}"
    if segments.dropped:
        text += f" (not {', '.join(segments.dropped)}: no frame inside a segment)"
    return text


def long_segment_text(k: int, default: int, why: str, sens=None) -> str | None:
    """A warning text when given segments of ``k`` steps are longer than the ``default``
    length (``default_segment_steps``; ``why`` its reason)."""
    if k <= default:
        return None
    far = [] if sens is None else [sens.horizon[n] for n in informative_names(sens)
                                   if sens.horizon[n] is not None]
    past = (f"; they even run past the {sens.growth_factor:g}× horizon of {min(far)} steps "
            "where gradients stop matching finite differences") if far and k > min(far) else ""
    return (f"segment_steps={k} is longer than the default of {default} steps ({why}){past}: "
            "Gauss–Newton needs residuals nearly linear in log p over its steps and may "
            f"crawl or stall; use segment_steps <= {default} (or leave it out)")


def informative_names(sens) -> list:
    """The names of ``sens`` whose tangent is non-zero the step before the impact (all of
    them if none is, or if the impact is the first step). A parameter whose tangent is
    still 0 there — the wheel's friction: its torque c_f·ω is 0 until the wheel turns —
    starts from round-off-small values at the impact, and "grown 10×" would measure that
    start, not the chaos."""
    ref = sens.reference_step
    if ref == 0:
        return list(sens.wrt)
    return [n for n in sens.wrt if sens.norm[n][ref - 1] > 0] or list(sens.wrt)


def grown_after_impact(sens, name: str, factor: float) -> int | None:
    """Steps after the impact until the tangent norm of ``name`` has grown ``factor``×
    (None: not within the probe run)."""
    return _horizon(sens.norm[name], sens.reference_step, factor)


def horizon_text(k: int, sens, growth_factor: float) -> str | None:
    """A warning text when segments of ``k`` steps run past the measured horizon (of the
    informative names, see ``informative_names``)."""
    reached = {n: sens.horizon[n] for n in informative_names(sens)
               if sens.horizon[n] is not None}
    if not reached:
        return None
    h, name = min((h, n) for n, h in reached.items())
    if k <= h:
        return None
    return (f"segments of {k} steps are longer than the trustworthy horizon of {h} steps (the "
            f"state's derivative w.r.t. {name} grows {growth_factor:g}× within {h} steps of the "
            "surge hitting the wheel): the gradient of the later steps describes the chaos of "
            f"the impact more than the parameters; use segment_steps <= {h} (or leave it out "
            "for the measured default)")


def warn_horizon(k, sens, growth_factor=DEFAULT_GROWTH_FACTOR, stacklevel=3):
    text = horizon_text(k, sens, growth_factor)
    if text is not None:
        warnings.warn("fit: " + text, RuntimeWarning, stacklevel=stacklevel)


def warn_segment_length(k, default, why, sens=None, stacklevel=3):
    """Warn (``RuntimeWarning``) when given segments are longer than the default length
    (``long_segment_text``)."""
    text = long_segment_text(k, default, why, sens)
    if text is not None:
        warnings.warn("fit: " + text, RuntimeWarning, stacklevel=stacklevel)
