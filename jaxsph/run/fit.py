"""Fit physical parameters to target observables by gradient descent (optax).

Parameters are optimised in log space (``θ = log p``), so they stay positive and one
learning rate suits values of any magnitude (ν ~ 1e-3 m²/s next to k ~ 1e5 Pa).
"""
from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from tqdm.auto import tqdm

from .rollout import rollout
from ..core.state import Observables, validate_params


@dataclasses.dataclass
class FitResult:
    """What ``fit`` returns.

    Attributes:
        params: the fitted ``Params`` (the best iterate seen).
        loss: (iterations,) loss before each update.
        values: name → (iterations,) parameter value before each update (SI units).
        best_iteration: index of the best loss.
        wall_time_s: total wall time, s.
    """

    params: object
    loss: np.ndarray
    values: dict
    best_iteration: int
    wall_time_s: float


def fit(case, targets: dict, n_steps: int, *, names=("viscosity", "stiffness"), init=None,
        iterations: int = 100, learning_rate: float = 0.2, optimizer=None,
        weights: dict | None = None, checkpoint=True, progress: bool = True,
        tolerance: float | None = None) -> FitResult:
    """Recover ``names`` of ``Params`` so the run's observables match ``targets``.

    The loss is Σ_name w · mean((obs[-W:] − target)²) / mean(target²) over the last W steps
    of a ``rollout`` of ``n_steps`` (W = the target's length), e.g. the wheel's ω(t) over an
    interval: ``targets={"wheel_angular_velocity": omega_star[-50:]}``.

    Args:
        case: the scenario; its neighbour list is sized by a forward run first.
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
        tolerance: stop once the loss is below this.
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

    def loss_fn(theta):
        _, obs = rollout(case, to_params(theta), n_steps, checkpoint=checkpoint)
        total = 0.0
        for k, t in tgt.items():
            pred = getattr(obs, k)[-t.shape[0]:]
            total = total + weights[k] * jnp.mean((pred - t) ** 2) / (jnp.mean(t**2) + 1e-30)
        return total, jnp.any(obs.neighbour_overflow)

    rollout(case, base, n_steps, checkpoint=False)  # eager: sizes the neighbour list
    value_and_grad = jax.jit(jax.value_and_grad(loss_fn, has_aux=True))
    opt = optimizer or optax.adam(optax.cosine_decay_schedule(learning_rate, int(iterations),
                                                              alpha=0.02))
    theta = {n: jnp.log(getattr(base, n)) for n in names}
    opt_state = opt.init(theta)
    losses, values = [], {n: [] for n in names}
    best, best_theta = np.inf, theta
    t0 = time.perf_counter()
    bar = tqdm(range(int(iterations)), desc="fit", disable=not progress)
    for _ in bar:
        (loss, overflow), grad = value_and_grad(theta)
        if bool(overflow):  # the list is too small for these parameters: grow, redo
            rollout(case, to_params(theta), n_steps, checkpoint=False)
            value_and_grad = jax.jit(jax.value_and_grad(loss_fn, has_aux=True))
            (loss, overflow), grad = value_and_grad(theta)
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
                     best_iteration=int(np.argmin(losses)), wall_time_s=time.perf_counter() - t0)
