"""Fit physical parameters to target observables, or to a reference trajectory by multiple
shooting (``run.shooting``).

Parameters are optimised in log space (``θ = log p``), so they stay positive and one
learning rate suits values of any magnitude (ν ~ 1e-3 m²/s next to k ~ 1e5 Pa). Two
optimisers: Adam (optax, reverse-mode gradients) and Gauss–Newton with Levenberg–Marquardt
damping (forward-mode Jacobian of the residuals: one tangent per fitted parameter, so for
2–3 parameters it costs about as much as one reverse pass and converges in ~10 iterations
where Adam takes ~100).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
import typing
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import optax
from tqdm.auto import tqdm

from ..core.config import positive_float, positive_int
from ..core.state import observable_name, observable_names, validate_params
from .param_names import check_name, param_value, parse_name, with_params
from ..neighbours.system import run_with_regrow
from .rollout import AutoCheckpoint, check_steps, checkpoint_scheme, compiled_rollout
from . import shooting
from .sensitivity import horizon_warning

#: ``fit`` warns (once) when the loss grows beyond this factor of its first value.
LOSS_GROWTH_WARNING = 1e3
#: Optimisers of ``fit(method=...)``.
METHODS = ("adam", "gauss-newton")
#: Gauss–Newton stops once no fitted log-parameter moves more than this in a step.
GN_STEP_TOLERANCE = 1e-6
#: Gauss–Newton's largest step in log space (a factor e ≈ 2.7 per iteration at most).
GN_MAX_STEP = 1.0
#: Gauss–Newton's damped trials per iteration before it gives up (λ grows 4× per trial).
GN_TRIALS = 12
#: Why ``fit`` stopped (``FitResult.stop_reason``): see ``FitResult``.
STOP_REASONS = ("converged", "no_damped_step", "tolerance", "iterations")


@dataclasses.dataclass
class FitResult:
    """What ``fit`` returns.

    Attributes:
        params: the fitted ``Params`` (the best iterate seen).
        loss: (iterations,) loss before each update.
        values: name → (iterations,) parameter value before each update (SI units).
        best_iteration: index of the best loss.
        wall_time_s: total wall time, s.
        neighbours: the neighbour list the last iteration ran with (grown if the fit
            needed it; ``case.neighbours`` is left as it was): pass it to a later ``fit``,
            ``rollout`` or ``ensemble`` from the same state as ``neighbours=``.
        regrowths: how often the list had to grow during the fit.
        traces: how often this fit traced (and compiled) its loss: once per new neighbour
            list shape; 0 when an earlier fit of the same setup had compiled it already.
        sensitivity: the ``Sensitivity`` of ``fit(check_horizon=True)`` (else None); of a
            reference fit, the one its default segment length was measured with.
        method: the optimiser used ('adam' or 'gauss-newton').
        evaluations: loss evaluations (Gauss–Newton: trial steps, rejected ones included;
            Adam: one per iteration).
        segments: the ``shooting.Segments`` of a reference fit (else None): start frames,
            segment length, the reference values; ``shooting.segment_predictions(case,
            result.params, result.segments)`` gives what the fitted params predict.
        stop_reason: why the fit stopped, one of ``STOP_REASONS``:

            * 'converged' (Gauss–Newton): an accepted step moved no log-parameter more
              than ``GN_STEP_TOLERANCE`` (1e-6, a relative change of the parameter);
            * 'no_damped_step' (Gauss–Newton): none of the ``GN_TRIALS`` damped steps of
              an iteration lowered the loss — at a minimum to round-off, where the
              residuals are too far from linear in log p over even a small step, or for
              a parameter the residuals do not depend on at all (``stop_message`` gives
              the last trial's step size and names such parameters); the best iterate
              is returned;
            * 'tolerance': the loss reached ``fit(tolerance=...)``;
            * 'iterations': the ``iterations`` budget ran out first (Adam has no
              convergence test: it stops here unless ``tolerance`` is met).
        stop_message: one sentence on the stop with its numbers (the loss, the step, the
            tolerance, the iterations), e.g. "converged: the last step moved no
            log-parameter more than 3.1e-09 (< 1e-06) after 9 Gauss–Newton steps, loss
            2.4e-21"; with ``progress`` it is the last line printed.
        rejected_seconds: wall time spent evaluating Gauss–Newton trial steps that were
            rejected (they did not lower the loss), s; part of ``wall_time_s``; 0.0 for
            Adam, which rejects nothing.
        rejected: how many trial steps were rejected (``evaluations`` counts them too).
    """

    params: object
    loss: np.ndarray
    values: dict
    best_iteration: int
    wall_time_s: float
    neighbours: object = None
    regrowths: int = 0
    traces: int = 0
    sensitivity: object = None
    method: str = "adam"
    evaluations: int = 0
    segments: object = None
    stop_reason: str = ""
    stop_message: str = ""
    rejected_seconds: float = 0.0
    rejected: int = 0

    def __repr__(self) -> str:
        """A few lines (the default repr prints every array and the segments' states): the
        optimiser, why it stopped, the loss and the fitted values."""
        loss = np.asarray(self.loss)
        i = self.best_iteration
        best = (f"loss {loss[0]:.4g} → {loss[i]:.4g} (the best: loss[{i}] of {loss.size})"
                if loss.size else "no loss")
        spent = f"{self.wall_time_s:.1f} s"
        if self.rejected:
            spent += (f", {self.rejected_seconds:.1f} s of it on {self.rejected} rejected "
                      f"step{'' if self.rejected == 1 else 's'}")
        fitted = ", ".join(f"{n} = {float(getattr(self.params, n, math.nan)):.6g}"
                           for n in self.values)
        return "\n".join([
            f"FitResult: {self.method}, stopped: {self.stop_reason or '?'}; {best}",
            f"  {fitted}",
            f"  {self.stop_message}",
            f"  {self.evaluations} evaluations, {self.traces} traces, {self.regrowths} "
            f"regrowths, {spent}"])


@functools.lru_cache(maxsize=16)
def _loss_and_grad(config, neighbour_system, n_steps: int, checkpoint, names: tuple,
                   weights: tuple):
    """One jitted ``(theta, base, targets, state, nbrs) -> ((loss, overflow), grad)`` per
    fit setup, and its trace counter (a one-entry list).

    Everything that changes between iterations or fits — θ, the fixed params, the target
    values, the start state and the neighbour list — is an argument, not a closure: a
    grown list is a new input shape (one new compile of the same function), never a new
    function. ``weights`` is ((name, weight), ...) of the targets (static: it fixes which
    observables the loss reads).
    """
    run = compiled_rollout(config, neighbour_system, n_steps, checkpoint)
    traces = [0]

    def loss_fn(theta, base, targets, state, nbrs):
        traces[0] += 1  # Python side effect: runs once per trace, not per call
        params = with_params(base, {n: jnp.exp(theta[n]) for n in names})
        _, final_nbrs, obs = run(state, nbrs, params)
        return target_loss(obs, targets, weights), final_nbrs.overflow

    return jax.jit(jax.value_and_grad(loss_fn, has_aux=True)), traces


def target_loss(obs, targets: dict, weights) -> jax.Array:
    """The fit's loss of a run's observables: Σ_k w_k mean((obs_k[-T_k:] − t_k)²)/mean(t_k²)
    over the targets (each compared with the last T_k steps); ``weights`` is ((name, w), …)."""
    total = 0.0
    for k, w in weights:
        t = targets[k]
        pred = getattr(obs, k)[-t.shape[0]:]
        total = total + w * jnp.mean((pred - t) ** 2) / (jnp.mean(t**2) + 1e-30)
    return total


def _renamed(given: dict, what: str) -> dict:
    """``given`` with old observable names (``gauge_height``) replaced by the new ones; the
    same series named both ways is a ValueError, not one of them dropped."""
    out = {}
    for k, v in given.items():
        new = observable_name(k, stacklevel=4)
        if new in out:
            raise ValueError(f"{what} name {new!r} twice ({k!r} is its old name): give it once")
        out[new] = v
    return out


def _check_names(case, names, init):
    """(names as a tuple, the start Params) after checking both (ValueError naming the value)."""
    if isinstance(names, str):
        names = (names,)
    names = tuple(names)
    if not names:
        raise ValueError("names is empty: give the Params fields to fit, e.g. ('viscosity',)")
    if len(set(names)) != len(names):
        raise ValueError(f"names={names} lists a field twice: give each once")
    base = case.params if init is None else init
    validate_params(base, case.config)
    for n in names:
        check_name(base, n)
        if not float(param_value(base, n)) > 0:
            raise ValueError(f"{n}={float(param_value(base, n))!r} must start > 0 (fitted as a "
                             f"log): start it at a positive guess (init=dataclasses.replace("
                             f"params, {parse_name(n)[0]}=...))")
    return names, base


def fit(case, targets: dict | None = None, n_steps: int | None = None, *, reference=None,
        quantities=None, segment_steps: int | None = None, start_frames=None,
        method: str | None = None, names=("viscosity", "stiffness"), init=None,
        iterations: int | None = None, learning_rate: float = 0.2, optimizer=None,
        weights: dict | None = None, checkpoint=AutoCheckpoint(), progress: bool = True,
        tolerance: float | None = None, neighbours=None,
        check_horizon: bool | None = None) -> FitResult:
    """Recover ``names`` of ``Params`` so that a rollout's observables match ``targets``.

    The loss is Σ_name w · mean((obs[-W:] − target)²) / mean(target²) over the last W steps
    of a ``rollout`` of ``n_steps`` (W = the target's length), e.g. the wheel's ω(t) over an
    interval: ``targets={"wheel_angular_velocity": omega_star[-50:]}``. Adam (optax) on
    the log-parameters. To fit a reference *trajectory* over a whole event, use
    ``fit_reference`` (multiple shooting); ``fit(case, reference=...)`` still calls it,
    with a DeprecationWarning.

    Args:
        case: the scenario (config, start state, neighbour system).
        targets: ``Observables`` field name → (W,) target series (the last W steps), or
            (W, P) probe series such as ``probe_pressure`` or ``probe_gauge`` of a case
            built with ``with_probes``.
        n_steps: rollout length (static).
        names: the ``Params`` fields to fit (positive ones: optimised as logarithms).
        init: start ``Params`` (default ``case.params``); other fields stay fixed.
        method: 'adam' (the only one for targets; Gauss–Newton is ``fit_reference``'s).
        iterations: optimiser steps (default 100; ``FitResult.stop_reason`` and
            ``stop_message`` say which stop ended the fit).
        learning_rate: Adam's initial rate (in log space: 0.2 ≈ 20 % per step), decayed to
            2 % of it over the iterations by a cosine schedule (a constant rate keeps
            circling the minimum of these rough losses).
        optimizer: an optax ``GradientTransformation`` instead of Adam.
        weights: targets: name → weight of that target (default 1); for a reference give
            the weights in ``quantities``.
        checkpoint: as in ``rollout`` (default ``AutoCheckpoint()``; True).
        progress: show a tqdm progress bar and end with one line: why the fit stopped
            (``FitResult.stop_message``) and its wall time.
        tolerance: stop once the loss is at or below this (stop_reason 'tolerance').
        neighbours: the neighbour list to start from (default ``case.neighbours``).
            When it overflows, it is grown and the iteration redone (the one regrow rule,
            ``neighbours.system.run_with_regrow``); the case's own list is not touched.
        check_horizon: before fitting, measure how fast the run's derivative w.r.t. each
            of ``names`` grows (``jaxsph.sensitivity`` at ``init``: one forward-mode pass
            per name, about as much as two fit iterations plus one compile) and warn
            (``RuntimeWarning``, with the growth and the horizon) when ``n_steps`` runs
            past the trustworthy horizon — there the gradient describes the chaos of the
            impact more than the parameters, and the fit may stall or wander. The
            ``Sensitivity`` is kept as ``FitResult.sensitivity``.
        reference: deprecated: ``fit_reference(case, reference, ...)``, which takes
            ``quantities``, ``segment_steps`` and ``start_frames`` too.
        quantities: deprecated, with ``reference``.
        segment_steps: deprecated, with ``reference``.
        start_frames: deprecated, with ``reference``.
    """
    if method is not None and method not in METHODS:
        raise ValueError(f"method={method!r}: choose one of {list(METHODS)}")
    if reference is not None:
        warnings.warn("fit(case, reference=...) is jaxsph.fit_reference(case, reference, ...) "
                      "now: call that (the same arguments, reference second)",
                      DeprecationWarning, stacklevel=2)
        if targets is not None or n_steps is not None:
            raise ValueError("give either targets and n_steps (fit to target series) or "
                             "reference=... (multiple shooting from a trajectory), not both")
        if weights is not None:
            raise ValueError("weights are for targets: with a reference give the weights in "
                             "quantities, e.g. quantities={'wheel_angular_velocity': 1.0, "
                             "'velocity': 0.5}")
        if neighbours is not None:
            raise ValueError("neighbours is for target fits: each shooting segment gets its "
                             "own list from its start frame")
        if checkpoint_scheme(checkpoint) != AutoCheckpoint():
            raise ValueError("checkpoint is for target fits: segments are short, Adam "
                             "checkpoints each step and Gauss–Newton runs forward mode")
        return _fit_reference(case, reference, quantities=quantities,
                              segment_steps=segment_steps, start_frames=start_frames,
                              method=method or "gauss-newton", names=names, init=init,
                              iterations=iterations, learning_rate=learning_rate,
                              optimizer=optimizer, progress=progress, tolerance=tolerance,
                              check_horizon=check_horizon)
    for arg, value in (("quantities", quantities), ("segment_steps", segment_steps),
                       ("start_frames", start_frames)):
        if value is not None:
            raise ValueError(f"{arg} is for reference fits: call jaxsph.fit_reference(case, "
                             "reference, ...) with an H5MD trajectory, or leave it out")
    if targets is None or n_steps is None:
        raise ValueError("fit needs targets and n_steps (fit(case, {'wheel_angular_velocity': "
                         "omega[-50:]}, n_steps)); a reference trajectory is "
                         "jaxsph.fit_reference(case, 'ref.h5')")
    if method == "gauss-newton":
        raise ValueError("method='gauss-newton' is offered for reference fits "
                         "(jaxsph.fit_reference); fit targets with method='adam'")
    iterations = 100 if iterations is None else iterations
    n_steps = check_steps(n_steps)
    iterations = positive_int("iterations", iterations, "the number of optimiser steps", 10**7)
    if optimizer is None:
        learning_rate = positive_float("learning_rate", learning_rate,
                                       "the Adam step in log space, e.g. 0.2")
    if tolerance is not None and not (isinstance(tolerance, (int, float, np.floating))
                                      and math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance={tolerance!r} must be a finite loss >= 0 (or None)")
    fields = set(observable_names(case.config))
    if not isinstance(targets, dict) or not targets:
        raise ValueError("targets must be a non-empty dict: observable name → (W,) series, e.g. "
                         "{'wheel_angular_velocity': omega[-50:]}")
    # old spellings (gauge_height) name the same series: one name per quantity from here on
    targets = _renamed(targets, "targets")
    weights = _renamed(weights, "weights") if weights else weights
    for k, v in targets.items():
        if k not in fields:
            raise ValueError(f"target {k!r} is not an observable: choose from {sorted(fields)}")
        try:
            arr = np.asarray(v, float)
        except (TypeError, ValueError):
            raise ValueError(f"target {k!r} must be a series of numbers") from None
        if arr.ndim < 1 or len(arr) < 1 or len(arr) > n_steps:
            raise ValueError(f"target {k!r} must be a series of 1..n_steps={n_steps} values")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"target {k!r} holds non-finite values: give a finite series")
    names, base = _check_names(case, names, init)
    for k, v in targets.items():
        if not np.any(np.asarray(v, float) != 0):
            raise ValueError(
                f"target {k!r} is all zeros: the loss mean((obs − target)²)/mean(target²) is "
                "relative to the target's size, which is 0 here; fit a non-zero series (e.g. "
                "another observable), or shift this one")
    unknown = sorted(set(weights or {}) - set(targets))
    if unknown:
        raise ValueError(f"weights for {unknown} have no target: weight the targets "
                         f"{sorted(targets)}")
    for k, w in (weights or {}).items():
        if not (isinstance(w, (int, float, np.floating)) and math.isfinite(w) and w >= 0):
            raise ValueError(f"weights[{k!r}]={w!r} must be a finite number >= 0")
    weights = {k: 1.0 for k in targets} | (weights or {})
    tgt = {k: jnp.asarray(v, base.stiffness.dtype) for k, v in targets.items()}

    def to_params(theta):
        return with_params(base, {n: jnp.exp(theta[n]) for n in names})

    weight_items = tuple((k, float(weights[k])) for k in sorted(tgt))
    value_and_grad, traces = _loss_and_grad(
        case.config, case.neighbour_system, int(n_steps), checkpoint_scheme(checkpoint),
        tuple(names), weight_items)
    traces_before = traces[0]
    state, nbrs = case.state, case.neighbours if neighbours is None else neighbours
    sens = None
    if check_horizon:
        window = max(len(np.asarray(v)) for v in targets.values())
        sens, text = horizon_warning(case, base, n_steps, window, names, state=state,
                                     neighbours=nbrs,
                                     loss=lambda obs: target_loss(obs, tgt, weight_items))
        if text is not None:
            warnings.warn("fit: " + text, RuntimeWarning, stacklevel=2)
    # Strongly typed from the start: a weak-typed θ (from Python-float params) would turn
    # strong after the first update and trace the loss a second time.
    theta = {n: jnp.asarray(jnp.log(param_value(base, n)),
                            jnp.result_type(param_value(base, n))) for n in names}
    grown = {"list": nbrs, "times": 0}
    t0 = time.perf_counter()

    def evaluate(th):
        def attempt(nb):
            (loss, overflow), grad = value_and_grad(th, base, tgt, state, nb)
            return (loss, grad), overflow

        # Too small a list for these parameters: grow it and redo this iteration.
        (loss, grad), grown["list"], k = run_with_regrow(attempt, case.neighbour_system,
                                                         grown["list"], state)
        grown["times"] += k
        return loss, grad

    best_theta, losses, values, evaluations, stop = _adam(
        evaluate, theta, names, iterations, tolerance, progress, learning_rate=learning_rate,
        optimizer=optimizer, stacklevel=3)
    result = FitResult(params=to_params(best_theta), loss=np.asarray(losses),
                       values={n: np.asarray(v) for n, v in values.items()},
                       best_iteration=int(np.argmin(losses)),
                       wall_time_s=time.perf_counter() - t0, neighbours=grown["list"],
                       regrowths=grown["times"], traces=traces[0] - traces_before,
                       sensitivity=sens, evaluations=evaluations, **stop._asdict())
    _report(result, progress)
    return result


def fit_reference(case, reference, *, quantities=None, segment_steps: int | None = None,
                  start_frames=None, method: str = "gauss-newton",
                  names=("viscosity", "stiffness"), init=None, iterations: int | None = None,
                  learning_rate: float = 0.2, optimizer=None, progress: bool = True,
                  tolerance: float | None = None,
                  check_horizon: bool | None = None) -> FitResult:
    """Recover ``names`` of ``Params`` from a reference trajectory by multiple shooting.

    The reference (an H5MD file written by ``simulate``, with frames every F steps, or its
    ``Trajectory``) is cut into segments of ``segment_steps`` steps; each starts from the
    reference's stored state at its start frame (fluid x, v; wheel θ, ω) and is scored on
    the reference's following steps and frames: Σ_q w_q · mean((pred − ref)²)/s_q² over
    ``quantities`` (observables every step, particle ``position``/``velocity`` at the
    frames; s_q² = mean(ref²), for positions the mean squared displacement since the
    segment's start). All segments run as one vmapped batch (see ``run.shooting``). Every
    gradient then spans one segment only — inside the trustworthy horizon — while the fit
    still sees the whole event.

    Args:
        case: a case built like the reference (same scenario, particles, walls, wheel, dt).
        reference: an H5MD trajectory path or ``Trajectory``.
        quantities: what segments are scored on, name → weight (or a
            list of names, weight 1): observables the file stores (``wheel_angular_velocity``,
            ``wheel_torque``, ``kinetic_energy``, probe readings …) and ``position``,
            ``velocity`` (every fluid particle at the frames). Default
            ``shooting.DEFAULT_QUANTITIES`` (ω and velocities; without a wheel the
            velocities; the impact's spiky torque makes the loss rough).
        segment_steps: steps per segment, a multiple of the frame interval
            F or fewer than F steps. Default (``shooting.default_segment_steps``): the
            steps h after the surge hits the wheel until the state's derivative has grown
            2× (``shooting.DEFAULT_SEGMENT_GROWTH``), measured with ``jaxsph.sensitivity``
            at ``init`` from the frame before the wheel first turns (one forward-mode pass
            per name), at most ``shooting.MAX_DEFAULT_SEGMENT_STEPS``; rounded down to
            whole frames when h ≥ F, else F while the derivative grows at most 10× in F
            steps (a frame inside: the velocities are compared), else h. Not the 1e3×
            horizon where gradients stop matching finite differences, nor 10×: Gauss–Newton
            needs the residuals nearly linear in log p over its steps, and on the dx 0.04
            waterwheel segments of the 10× length (46 steps) stalled where 19 fit. When the
            frames are sparser than that (``simulate``'s default: a frame every chunk, 50
            steps), one segment of h steps starts at each frame and is scored on the
            per-step observables (the wheel's ω) only: no frame lies inside it for the
            particle velocities. Where nothing per-step is left to score (no wheel), the fit
            refuses before iterating, naming the frame interval needed and the ``simulate``
            call that writes it. With ``progress`` the segments and why they are that long
            are printed first; given segments longer than the default draw a warning.
        start_frames: the frames segments start from (default every
            segment_steps/F-th frame from frame 0: consecutive segments over the whole
            reference).
        method: 'gauss-newton' (the default: Levenberg–Marquardt on the residuals with a
            forward-mode Jacobian, steps at most a factor e) or 'adam'.
        names: the ``Params`` fields to fit (positive ones: optimised as logarithms).
        init: start ``Params`` (default ``case.params``); other fields stay fixed.
        iterations: optimiser steps (default 30 for Gauss–Newton, which stops earlier once
            no log-parameter moves by more than 1e-6 or no damped step lowers the loss; 100
            for Adam); ``FitResult.stop_reason`` says which stop ended the fit.
        learning_rate: Adam's initial rate in log space (as in ``fit``).
        optimizer: an optax ``GradientTransformation`` instead of Adam (method='adam').
        progress: print the segments and why they are that long, show a progress bar and
            end with one line: why the fit stopped, its wall time and, when Gauss–Newton
            rejected trial steps, the time they took.
        tolerance: stop once the loss is at or below this (stop_reason 'tolerance').
        check_horizon: the default (None) measures the default segment length whether or
            not ``segment_steps`` is given, and warns when given segments are longer;
            False skips that measurement (and the warning) when ``segment_steps`` is given.

    Returns:
        a ``FitResult`` (``segments`` holds the shooting segments).
    """
    if method not in METHODS:
        raise ValueError(f"method={method!r}: choose one of {list(METHODS)}")
    return _fit_reference(case, reference, quantities=quantities,
                          segment_steps=segment_steps, start_frames=start_frames,
                          method=method, names=names, init=init, iterations=iterations,
                          learning_rate=learning_rate, optimizer=optimizer,
                          progress=progress, tolerance=tolerance, check_horizon=check_horizon)


def _fit_reference(case, reference, *, quantities, segment_steps, start_frames, method, names,
                   init, iterations, learning_rate, optimizer, progress, tolerance,
                   check_horizon) -> FitResult:
    """``fit_reference``'s work (``fit(case, reference=...)`` comes here too)."""
    if iterations is None:
        iterations = 100 if method == "adam" else 30
    iterations = positive_int("iterations", iterations, "the number of optimiser steps", 10**7)
    if method == "gauss-newton" and optimizer is not None:
        raise ValueError("optimizer is an optax transformation for method='adam'; "
                         "Gauss–Newton has none: leave it out, or pass method='adam'")
    if method == "adam" and optimizer is None:
        learning_rate = positive_float("learning_rate", learning_rate,
                                       "the Adam step in log space, e.g. 0.2")
    _check_tolerance(tolerance)
    names, base = _check_names(case, names, init)
    traj = shooting.read_reference(case, reference)
    sens = None
    t0 = time.perf_counter()
    given = segment_steps is not None
    if given:  # bad segments fail before the sensitivity probe is paid for
        segments = shooting.make_segments(case, traj, segment_steps, quantities=quantities,
                                          start_frames=start_frames)
    why = None
    if not given or check_horizon is not False:
        k, sens, default_why = shooting.default_segment_steps(case, traj, base, names,
                                                              explain=True)
        if given:
            shooting.warn_segment_length(segments.steps, k, default_why, sens, stacklevel=4)
        else:
            why = "default: " + default_why
            segments = shooting.make_segments(case, traj, k, quantities=quantities,
                                              start_frames=start_frames)
    if progress:
        tqdm.write(shooting.segment_plan_text(segments, why))
    spec = tuple((q, w) for q, w in segments.quantities.items())
    fn, traces = shooting.loss_functions(case.config, case.neighbour_system, segments.steps,
                                         segments.frame_interval, spec, names, method)
    traces_before = traces[0]
    dtype = jnp.result_type(base.stiffness)
    theta = {n: jnp.asarray(jnp.log(param_value(base, n)), dtype) for n in names}
    nsys = case.neighbour_system
    regrowths = [0]

    def evaluate(th):
        nonlocal segments
        before = segments.neighbours
        out, segments = shooting.evaluate(fn, segments, nsys, th, base)
        regrowths[0] += segments.neighbours is not before
        return out

    loop = _gauss_newton if method == "gauss-newton" else _adam
    best_theta, losses, values, evaluations, stop = loop(
        evaluate, theta, names, iterations, tolerance, progress,
        learning_rate=learning_rate, optimizer=optimizer)
    params = with_params(base, {n: jnp.exp(best_theta[n]) for n in names})
    result = FitResult(params=params, loss=np.asarray(losses),
                       values={n: np.asarray(v) for n, v in values.items()},
                       best_iteration=int(np.argmin(losses)),
                       wall_time_s=time.perf_counter() - t0, neighbours=None,
                       regrowths=regrowths[0], traces=traces[0] - traces_before,
                       sensitivity=sens, method=method, evaluations=evaluations,
                       segments=segments, **stop._asdict())
    _report(result, progress)
    return result


class _Stop(typing.NamedTuple):
    """Why a loop stopped: the ``FitResult`` fields of the same names."""
    stop_reason: str
    stop_message: str
    rejected_seconds: float = 0.0
    rejected: int = 0


def _report(result: FitResult, progress: bool):
    """With ``progress``, the fit's last line: why it stopped (``stop_message``), the wall
    time and, when trial steps were rejected, the time they took — a fit that spends most
    of its time on rejected steps is stepping where the residuals are far from linear."""
    if not progress:
        return
    spent = f"{result.wall_time_s:.1f} s"
    if result.rejected_seconds > 0:
        spent += (f", {result.rejected_seconds:.1f} s of it on {result.rejected} rejected "
                  f"step{'s' if result.rejected != 1 else ''}")
    tqdm.write(f"fit: {result.stop_message} ({spent})")


def _check_tolerance(tolerance):
    if tolerance is not None and not (isinstance(tolerance, (int, float, np.floating))
                                      and math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance={tolerance!r} must be a finite loss >= 0 (or None)")


def _finite(loss, theta, names):
    if not np.isfinite(loss):
        raise FloatingPointError(
            f"the loss became {loss} at {({n: float(jnp.exp(theta[n])) for n in names})}: "
            "lower the learning rate or start closer")


def _gauss_newton(evaluate, theta, names, iterations, tolerance, progress, **_):
    """Levenberg's damped Gauss–Newton in log space on ``evaluate(theta) -> (r, J)``.

    Step δ solves (JᵀJ + λ·I) δ = −Jᵀr, λ raised until no log-parameter moves more than
    ``GN_MAX_STEP``; a step that does not lower Σ r² is rejected and λ raised 4×, an
    accepted one lowers λ 3×. The damping is isotropic in log space (a relative change is
    a relative change, whatever the parameter) rather than Marquardt's diag(JᵀJ): a
    parameter the loss hardly sees (a weak friction over short segments) has a tiny
    diagonal, and Marquardt's large-λ step would move it by the whole trust region while
    the well-determined ones stand still. Returns (best θ, losses, values, evaluations,
    ``_Stop``): loss and values before each accepted step, as Adam's loop records them, and
    why it stopped (with the wall time of the rejected trials, s).
    """
    (r, jac), evaluations = evaluate(theta), 1
    loss = float(jnp.sum(r * r))
    _finite(loss, theta, names)
    lam = None
    losses, values = [], {n: [] for n in names}
    steps, rejected, rejected_s, stop = 0, 0, 0.0, None
    bar = tqdm(range(int(iterations)), desc="fit (Gauss-Newton)", disable=not progress)
    for _ in bar:
        losses.append(loss)
        for n in names:
            values[n].append(float(jnp.exp(theta[n])))
        bar.set_postfix(loss=f"{loss:.3e}", **{n: f"{values[n][-1]:.4g}" for n in names})
        if tolerance is not None and loss <= tolerance:
            stop = ("tolerance", f"loss {loss:.3g} <= tolerance {tolerance:g} after "
                                 f"{_gn_steps(steps)}")
            break
        J = np.stack([np.asarray(jac[n], float) for n in names], axis=1)  # (R, P)
        rv = np.asarray(r, float)
        a, g = J.T @ J, J.T @ rv
        top = max(float(np.max(np.diag(a))), 1e-300)
        # Converged before the next evaluation: the undamped step (never shorter than a
        # damped one) moves no log-parameter more than the tolerance, so this iterate is
        # within it already (Gauss–Newton converges quadratically here: the twin fit's
        # last steps moved 1e-4, then 2e-8). Evaluating that step would cost a whole
        # residual-and-Jacobian pass (~3 forward runs) to move by less than the tolerance.
        # (Not where a parameter's Jacobian column is all zero: that step is zero because
        # the residuals do not see it, which the rejected trials below report.)
        proposed = float(np.max(np.abs(_damped_step(a, g, 1e-12 * top))))
        if proposed < GN_STEP_TOLERANCE and np.all(np.any(J != 0, axis=0)):
            stop = ("converged", f"converged: the next step would move no log-parameter "
                                 f"more than {proposed:.2g} (< {GN_STEP_TOLERANCE:g}) after "
                                 f"{_gn_steps(steps)}, loss {loss:.3g}")
            break
        lam = 1e-3 * top if lam is None else max(lam, 1e-12 * top)
        accepted = False
        for _try in range(GN_TRIALS):
            delta = _damped_step(a, g, lam)
            # a trust region of GN_MAX_STEP: raise the damping until the step fits (scaling
            # the step instead would let one badly determined parameter freeze the others)
            while float(np.max(np.abs(delta))) > GN_MAX_STEP:
                lam *= 4.0
                delta = _damped_step(a, g, lam)
            trial = {n: theta[n] + jnp.asarray(d, theta[n].dtype) for n, d in zip(names, delta)}
            # timed up to the host loss: evaluate returns before the device is done
            t_trial = time.perf_counter()
            (r_t, jac_t), evaluations = evaluate(trial), evaluations + 1
            loss_t = float(jnp.sum(r_t * r_t))
            if np.isfinite(loss_t) and loss_t < loss:
                theta, r, jac, loss, accepted = trial, r_t, jac_t, loss_t, True
                lam /= 3.0
                steps += 1
                break
            rejected, rejected_s = rejected + 1, rejected_s + time.perf_counter() - t_trial
            lam *= 4.0
        moved = float(np.max(np.abs(delta)))
        if not accepted:
            # a parameter the residuals do not depend on at all (a wheel friction on segments
            # before the wheel turns) gets no step: name it, it is the likely cause
            blind = [n for n, col in zip(names, J.T) if not np.any(col)]
            why = (f"; the residuals do not depend on {', '.join(blind)} here (a zero "
                   "Jacobian column)" if blind else "")
            stop = ("no_damped_step",
                    f"no damped step lowered the loss {loss:.3g} after {_gn_steps(steps)}: "
                    f"all {GN_TRIALS} trials were rejected, the last moving a log-parameter "
                    f"by at most {moved:.2g}{why}; the best iterate is returned")
            break
        if moved < GN_STEP_TOLERANCE:
            losses.append(loss)  # record where the last step landed
            for n in names:
                values[n].append(float(jnp.exp(theta[n])))
            stop = ("converged", f"converged: the last step moved no log-parameter more than "
                                 f"{moved:.2g} (< {GN_STEP_TOLERANCE:g}) after "
                                 f"{_gn_steps(steps)}, loss {loss:.3g}")
            break
    else:
        losses.append(loss)
        for n in names:
            values[n].append(float(jnp.exp(theta[n])))
        # the budget's last step may have reached the tolerance: the better reason to give
        stop = (("tolerance", f"loss {loss:.3g} <= tolerance {tolerance:g} after "
                              f"{_gn_steps(steps)}")
                if tolerance is not None and loss <= tolerance else
                ("iterations", f"iterations exhausted: {_gn_steps(steps)} (iterations="
                               f"{int(iterations)}), loss {losses[0]:.3g} → {loss:.3g}, the "
                               f"last still moving a log-parameter by {moved:.2g} "
                               f"(>= {GN_STEP_TOLERANCE:g})"))
    bar.close()
    best = int(np.argmin(losses))
    best_theta = {n: jnp.log(jnp.asarray(values[n][best], theta[n].dtype)) for n in names}
    return best_theta, losses, values, evaluations, _Stop(*stop, rejected_s, rejected)


def _gn_steps(n: int) -> str:
    return f"{n} Gauss–Newton step{'' if n == 1 else 's'}"


def _damped_step(a, g, lam):
    """The damped Gauss–Newton step −(A + λ·I)⁻¹ g (least squares if singular)."""
    m = a + lam * np.eye(len(g))
    try:
        return np.linalg.solve(m, -g)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(m, -g, rcond=None)[0]


def _adam(evaluate, theta, names, iterations, tolerance, progress, *, learning_rate, optimizer,
          stacklevel=4):
    """Adam (or ``optimizer``, default with a cosine-decayed ``learning_rate``) on log
    parameters ``theta`` with ``evaluate(theta) -> (loss, grad)``, warning once if the loss
    grows past ``LOSS_GROWTH_WARNING``× its start (``stacklevel`` points the warning at the
    user's call). Returns (best θ, losses, values per name, iterations, ``_Stop``): Adam
    has no convergence test, it stops at ``tolerance`` or after ``iterations``."""
    opt = optimizer or optax.adam(optax.cosine_decay_schedule(learning_rate, int(iterations),
                                                              alpha=0.02))
    opt_state = opt.init(theta)
    losses, values = [], {n: [] for n in names}
    best, best_theta, warned = np.inf, theta, False
    bar = tqdm(range(int(iterations)), desc="fit", disable=not progress)
    for _ in bar:
        loss, grad = evaluate(theta)
        loss = float(loss)
        _finite(loss, theta, names)
        if losses and loss > LOSS_GROWTH_WARNING * losses[0] and not warned:
            warned = True
            warnings.warn(
                f"fit: the loss grew from {losses[0]:.3g} to {loss:.3g} (iteration "
                f"{len(losses)}): the fit is diverging; lower learning_rate or start closer "
                "(the best iterate is returned)", RuntimeWarning, stacklevel=stacklevel)
        losses.append(loss)
        for n in names:
            values[n].append(float(jnp.exp(theta[n])))
        if loss < best:
            best, best_theta = loss, theta
        bar.set_postfix(loss=f"{loss:.3e}", **{n: f"{values[n][-1]:.4g}" for n in names})
        if tolerance is not None and loss <= tolerance:
            stop = _Stop("tolerance", f"loss {loss:.3g} <= tolerance {tolerance:g} at "
                                      f"iteration {len(losses) - 1} of {int(iterations)}")
            break
        updates, opt_state = opt.update(grad, opt_state, theta)
        theta = optax.apply_updates(theta, updates)
    else:
        i = int(np.argmin(losses))
        stop = _Stop("iterations", f"iterations exhausted: all {int(iterations)} optimiser "
                                   f"steps taken, loss {losses[0]:.3g} → best {losses[i]:.3g} "
                                   f"at iteration {i}")
    bar.close()
    return best_theta, losses, values, len(losses), stop
