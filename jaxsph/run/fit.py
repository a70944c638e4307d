"""Fit physical parameters to target observables by gradient descent (optax).

Parameters are optimised in log space (``θ = log p``), so they stay positive and one
learning rate suits values of any magnitude (ν ~ 1e-3 m²/s next to k ~ 1e5 Pa).
"""
from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from tqdm.auto import tqdm

from ..core.state import Observables, validate_params
from ..neighbours.system import run_with_regrow
from .rollout import compiled_rollout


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
    """

    params: object
    loss: np.ndarray
    values: dict
    best_iteration: int
    wall_time_s: float
    neighbours: object = None
    regrowths: int = 0
    traces: int = 0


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
        tolerance: float | None = None, neighbours=None) -> FitResult:
    """Recover ``names`` of ``Params`` so the run's observables match ``targets``.

    The loss is Σ_name w · mean((obs[-W:] − target)²) / mean(target²) over the last W steps
    of a ``rollout`` of ``n_steps`` (W = the target's length), e.g. the wheel's ω(t) over an
    interval: ``targets={"wheel_angular_velocity": omega_star[-50:]}``.

    Args:
        case: the scenario (config, start state, neighbour system).
        targets: ``Observables`` field name → (W,) target series (the last W steps).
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
    """
    fields = {f.name for f in dataclasses.fields(Observables)}
    for k, v in targets.items():
        if k not in fields:
            raise ValueError(f"target {k!r} is not an observable: choose from {sorted(fields)}")
        if np.ndim(v) < 1 or len(v) < 1 or len(v) > n_steps:
            raise ValueError(f"target {k!r} must be a series of 1..n_steps={n_steps} values")
    base = case.params if init is None else init
    validate_params(base, case.config.dim)
    param_fields = {f.name for f in dataclasses.fields(base)}
    for n in names:
        if n not in param_fields:
            raise ValueError(f"{n!r} is not a Params field: choose from {sorted(param_fields)}")
        if not float(getattr(base, n)) > 0:
            raise ValueError(f"{n}={float(getattr(base, n))!r} must start > 0 (fitted as a log)")
    weights = {k: 1.0 for k in targets} | (weights or {})
    tgt = {k: jnp.asarray(v, base.stiffness.dtype) for k, v in targets.items()}

    def to_params(theta):
        return dataclasses.replace(base, **{n: jnp.exp(theta[n]) for n in names})

    value_and_grad, traces = _loss_and_grad(
        case.config, case.neighbour_system, int(n_steps), checkpoint, tuple(names),
        tuple((k, float(weights[k])) for k in sorted(tgt)))
    traces_before = traces[0]
    state, nbrs = case.state, case.neighbours if neighbours is None else neighbours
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
                     neighbours=nbrs, regrowths=regrowths, traces=traces[0] - traces_before)
