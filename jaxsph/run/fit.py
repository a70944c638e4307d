"""Fit physical parameters to target observables by gradient descent (optax).

Parameters are optimised in log space (``θ = log p``), so they stay positive and one
learning rate suits values of any magnitude (ν ~ 1e-3 m²/s next to k ~ 1e5 Pa).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import optax
from tqdm.auto import tqdm

from ..core.config import positive_float, positive_int
from ..core.state import observables_class, validate_params
from ..neighbours.system import run_with_regrow
from .rollout import check_steps, compiled_rollout
from .sensitivity import horizon_warning

#: ``fit`` warns (once) when the loss grows beyond this factor of its first value.
LOSS_GROWTH_WARNING = 1e3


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
        sensitivity: the ``Sensitivity`` of ``fit(check_horizon=True)`` (else None).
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
        params = dataclasses.replace(base, **{n: jnp.exp(theta[n]) for n in names})
        _, final_nbrs, obs = run(state, nbrs, params)
        total = 0.0
        for k, w in weights:
            t = targets[k]
            pred = getattr(obs, k)[-t.shape[0]:]
            total = total + w * jnp.mean((pred - t) ** 2) / (jnp.mean(t**2) + 1e-30)
        return total, final_nbrs.overflow

    return jax.jit(jax.value_and_grad(loss_fn, has_aux=True)), traces


def fit(case, targets: dict, n_steps: int, *, names=("viscosity", "stiffness"), init=None,
        iterations: int = 100, learning_rate: float = 0.2, optimizer=None,
        weights: dict | None = None, checkpoint=True, progress: bool = True,
        tolerance: float | None = None, neighbours=None,
        check_horizon: bool = False) -> FitResult:
    """Recover ``names`` of ``Params`` so the run's observables match ``targets``.

    The loss is Σ_name w · mean((obs[-W:] − target)²) / mean(target²) over the last W steps
    of a ``rollout`` of ``n_steps`` (W = the target's length), e.g. the wheel's ω(t) over an
    interval: ``targets={"wheel_angular_velocity": omega_star[-50:]}``.

    Args:
        case: the scenario (config, start state, neighbour system).
        targets: ``Observables`` field name → (W,) target series (the last W steps), or
            (W, P) probe series such as ``probe_pressure`` or ``gauge_height`` of a case
            built with ``with_probes``.
        n_steps: rollout length (static).
        names: the ``Params`` fields to fit (positive ones: optimised as logarithms).
        init: start ``Params`` (default ``case.params``); other fields stay fixed.
        iterations, learning_rate: Adam steps and initial rate (in log space: 0.2 ≈ 20 %
            per step), decayed to 2 % of it over the iterations by a cosine schedule (a
            constant rate keeps circling the minimum of these rough losses).
        optimizer: an optax ``GradientTransformation`` instead.
        weights: name → weight of that target (default 1).
        checkpoint: as in ``rollout``.
        progress: show a tqdm progress bar.
        tolerance: stop once the loss is below this.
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
    """
    n_steps = check_steps(n_steps)
    iterations = positive_int("iterations", iterations, "the number of optimiser steps", 10**7)
    if optimizer is None:
        learning_rate = positive_float("learning_rate", learning_rate,
                                       "the Adam step in log space, e.g. 0.2")
    if tolerance is not None and not (isinstance(tolerance, (int, float, np.floating))
                                      and math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance={tolerance!r} must be a finite loss >= 0 (or None)")
    fields = {f.name for f in dataclasses.fields(observables_class(case.config))}
    if not isinstance(targets, dict) or not targets:
        raise ValueError("targets must be a non-empty dict: observable name → (W,) series, e.g. "
                         "{'wheel_angular_velocity': omega[-50:]}")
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
    if isinstance(names, str):
        names = (names,)
    names = tuple(names)
    if not names:
        raise ValueError("names is empty: give the Params fields to fit, e.g. ('viscosity',)")
    base = case.params if init is None else init
    validate_params(base, case.config)
    param_fields = {f.name for f in dataclasses.fields(base)}
    scalars = sorted(n for n in param_fields if np.ndim(getattr(base, n)) == 0)
    for n in names:
        if n not in param_fields:
            raise ValueError(f"{n!r} is not a Params field: choose from {sorted(param_fields)}")
        if np.ndim(getattr(base, n)) != 0:
            raise ValueError(f"{n!r} is a vector (shape {np.shape(getattr(base, n))}): fit scalar "
                             f"fields, one of {scalars}")
        if not float(getattr(base, n)) > 0:
            raise ValueError(f"{n}={float(getattr(base, n))!r} must start > 0 (fitted as a log)")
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
        return dataclasses.replace(base, **{n: jnp.exp(theta[n]) for n in names})

    value_and_grad, traces = _loss_and_grad(
        case.config, case.neighbour_system, int(n_steps), checkpoint, tuple(names),
        tuple((k, float(weights[k])) for k in sorted(tgt)))
    traces_before = traces[0]
    state, nbrs = case.state, case.neighbours if neighbours is None else neighbours
    sens = None
    if check_horizon:
        window = max(len(np.asarray(v)) for v in targets.values())
        sens, text = horizon_warning(case, base, n_steps, window, names, state=state,
                                     neighbours=nbrs)
        if text is not None:
            warnings.warn("fit: " + text, RuntimeWarning, stacklevel=2)
    regrowths = 0
    opt = optimizer or optax.adam(optax.cosine_decay_schedule(learning_rate, int(iterations),
                                                              alpha=0.02))
    # Strongly typed from the start: a weak-typed θ (from Python-float params) would turn
    # strong after the first update and trace the loss a second time.
    theta = {n: jnp.asarray(jnp.log(getattr(base, n)), jnp.result_type(getattr(base, n)))
             for n in names}
    opt_state = opt.init(theta)
    losses, values = [], {n: [] for n in names}
    best, best_theta = np.inf, theta
    warned = False
    t0 = time.perf_counter()
    bar = tqdm(range(int(iterations)), desc="fit", disable=not progress)

    def attempt(nb):
        (loss, overflow), grad = value_and_grad(theta, base, tgt, state, nb)
        return (loss, grad), overflow

    for _ in bar:
        # Too small a list for these parameters: grow it and redo this iteration.
        (loss, grad), nbrs, grown = run_with_regrow(attempt, case.neighbour_system, nbrs, state)
        regrowths += grown
        loss = float(loss)
        if not np.isfinite(loss):
            raise FloatingPointError(
                f"the loss became {loss} at {({n: float(jnp.exp(theta[n])) for n in names})}: "
                "lower the learning rate or start closer")
        if losses and loss > LOSS_GROWTH_WARNING * losses[0] and not warned:
            warned = True
            warnings.warn(
                f"fit: the loss grew from {losses[0]:.3g} to {loss:.3g} (iteration "
                f"{len(losses)}): the fit is diverging; lower learning_rate or start closer "
                "(the best iterate is returned)", RuntimeWarning, stacklevel=2)
        losses.append(loss)
        for n in names:
            values[n].append(float(jnp.exp(theta[n])))
        if loss < best:
            best, best_theta = loss, theta
        bar.set_postfix(loss=f"{loss:.3e}", **{n: f"{values[n][-1]:.4g}" for n in names})
        if tolerance is not None and loss <= tolerance:
            break
        updates, opt_state = opt.update(grad, opt_state, theta)
        theta = optax.apply_updates(theta, updates)
    bar.close()
    return FitResult(params=to_params(best_theta), loss=np.asarray(losses),
                     values={n: np.asarray(v) for n, v in values.items()},
                     best_iteration=int(np.argmin(losses)), wall_time_s=time.perf_counter() - t0,
                     neighbours=nbrs, regrowths=regrowths, traces=traces[0] - traces_before,
                     sensitivity=sens)
