"""The chunks of a long run: ``Chunks`` runs a ``Schedule``'s requests as jitted chunks from
the current state, re-runs a chunk whose neighbour list overflowed with a bigger list (no
pair is ever dropped), and stops the run with a ``SimulationError`` at a blow-up (NaN/inf,
particles through a wall) once the steps before it are recorded; Ctrl-C takes effect
between chunks (``interrupts_between_chunks``)."""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import signal
import threading
import time as _time

import jax
import jax.numpy as jnp
import numpy as np

from ..core.rigid import has_body
from ..errors import SimulationError
from ..neighbours.system import run_with_regrow
from .rollout import compiled_rollout
from .stepping import FRAME, MAX_STEP


@dataclasses.dataclass(frozen=True)
class Chunk:
    """One chunk's outcome.

    Attributes:
        steps: (taken,) int, the step number after each step taken.
        obs: observable name → (taken, ...) numpy array ('time_step' too: fixed, dt).
        taken: steps taken (adaptive: the steps up to ``t_stop``; fixed: all).
        n_ok: the steps before the first unhealthy one (``taken`` when all are healthy):
            what is recorded.
        state, nbrs: the state and list after the chunk (the run goes on from them only
            when ``n_ok == taken``).
    """

    steps: np.ndarray
    obs: dict
    taken: int
    n_ok: int
    state: object
    nbrs: object

    @property
    def healthy(self) -> bool:
        return self.n_ok == self.taken


class Chunks:
    """Runs the chunks of ``case`` from ``state`` with ``params`` (``stepping``:
    ``FixedStep``/``AdaptiveStep``); ``state`` and ``nbrs`` are the current ones (the list
    goes with the state from chunk to chunk, grown when a chunk overflows it; the case's
    own list is not touched). ``note()``: the words that end a blow-up's message (where
    the frames are). Counts ``reallocations`` and the first chunk's ``compile_time`` (s)."""

    def __init__(self, case, params, state, stepping, note=lambda: ""):
        self.case, self.params, self.stepping, self.note = case, params, stepping, note
        self.state, self.nbrs = state, case.neighbours
        self.reallocations = 0
        self.compile_time = None
        self._inflight = []  # the outputs of the chunk being computed

    def follow(self, requests, interrupted=lambda: None):
        """Run ``requests`` (``Schedule.requests``): yields each ``Chunk`` (after
        ``interrupted()``, which raises a pending Ctrl-C) and ``FRAME`` where one is due.
        After yielding an unhealthy chunk it raises the ``SimulationError``."""
        for request in requests:
            if request == FRAME:
                yield FRAME
                continue
            chunk = self.run(*request)
            interrupted()
            yield chunk
            if not chunk.healthy:
                raise self.blow_up(chunk)
            self.state, self.nbrs = chunk.state, chunk.nbrs

    @property
    def time(self) -> float:
        """The current state's time, s."""
        return float(self.state.time)

    def run(self, length: int, t_stop: float | None = None) -> Chunk:
        """One chunk of ``length`` steps from the current state (to ``t_stop`` s at most:
        adaptive), re-run from its start with a bigger list on overflow."""
        state = self.state
        if int(state.step) + length > MAX_STEP:
            raise ValueError(f"the run reached step {int(state.step)} at t = "
                             f"{float(state.time):.4g} s: {length} more would pass the step "
                             f"counter's {MAX_STEP} (int32): lower t_end")
        # one jit per chunk length (at most three); retraces per capacity
        fn = compiled_rollout(self.case.config, self.case.neighbour_system, length)
        if t_stop is not None:
            stop = jnp.asarray(t_stop, state.time.dtype)
            fn = functools.partial(lambda f, *a: f(*a, stop), fn)
        (new_state, new_nbrs, obs), _, grown = run_with_regrow(
            lambda nb: self._call(state, nb, fn), self.case.neighbour_system, self.nbrs, state,
            accept=_blew_up, where=f"in chunk starting at step {int(state.step)}")
        self.reallocations += grown
        obs_np = {k: np.asarray(v) for k, v in obs.recorded().items()}
        obs_np, taken = self.stepping.trim(obs_np, length)
        healthy = obs_np["finite"] & obs_np["in_domain"]
        if "open_spare_exhausted" in obs_np:  # an inlet that lost a particle: stop there
            healthy = healthy & ~obs_np["open_spare_exhausted"]
        return Chunk(steps=int(state.step) + 1 + np.arange(taken), obs=obs_np, taken=taken,
                     n_ok=taken if healthy.all() else int(np.argmin(healthy)),
                     state=new_state, nbrs=new_nbrs)

    def _call(self, start, nb, fn):
        t0 = _time.perf_counter()
        new_state, new_nbrs, obs = fn(start, nb, self.params)
        self._inflight.append((new_state, new_nbrs, obs))
        del self._inflight[:-1]
        jax.block_until_ready(new_state)
        if self.compile_time is None:
            self.compile_time = _time.perf_counter() - t0
        return (new_state, new_nbrs, obs), new_nbrs.overflow

    def settle(self) -> None:
        """Wait for the chunk in flight (the program ending under it crashes); a second
        Ctrl-C meanwhile is ignored (the run is stopping)."""
        try:
            jax.block_until_ready(self._inflight)
        except BaseException:  # noqa: BLE001 - a second Ctrl-C: go on stopping
            pass

    def blow_up(self, chunk: Chunk) -> SimulationError:
        """The error that stops the run at ``chunk``'s first unhealthy step."""
        i, obs = chunk.n_ok, chunk.obs
        bad, t_bad = int(chunk.steps[i]), float(obs["time"][i])
        if obs.get("open_spare_exhausted", np.zeros(i + 1, bool))[i]:
            spare = self.case.scenario.get("spare")
            return SimulationError(
                f"the inlet found no parked particle to refill its buffer at step {bad} "
                f"(t = {t_bad:.4g} s): the case's capacity is too small for the stream. "
                "Build it with a larger spare fraction" + (f" (now spare={spare:g})" if spare
                                                           else "") + ". " + self.note(),
                step=bad, time=t_bad)
        what = ("non-finite positions or velocities" if not obs["finite"][i]
                else "fluid particles left the domain (through a wall)")
        return SimulationError(
            f"{what} at step {bad} (t = {t_bad:.4g} s): the run is unstable. "
            f"Lower dt (now {self.case.config.dt:.3g} s" + self.stepping.dt_note(obs, i)
            + "lower the stiffness, or raise the pressure iterations/viscosity"
            + (" or the wheel inertia. " if has_body(self.case.state) else ". ") + self.note(),
            step=bad, time=t_bad)


def _blew_up(outputs) -> bool:
    """A blow-up (NaN, escaped particles) overflows the list as a side effect: report the
    blow-up, not the overflow (growing would not help)."""
    obs = outputs[2]
    overflow = np.asarray(obs.neighbour_overflow)
    healthy = np.asarray(obs.finite) & np.asarray(obs.in_domain)
    return not healthy.all() and np.argmin(healthy) <= np.argmax(overflow)


@contextlib.contextmanager
def interrupts_between_chunks():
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
