"""Pure, differentiable rollouts: ``lax.scan`` over a checkpointed step."""
from __future__ import annotations

import dataclasses

import functools

import jax
import jax.numpy as jnp
from jax import lax

from ..core.checkpoints import (NESTED_MIN_STEPS, AutoCheckpoint, CheckpointScheme,
                                NestedCheckpoint, NoCheckpoint, StepCheckpoint,
                                checkpoint_scheme)
from ..core.config import INT32_MAX, positive_int
from ..core.state import validate_params
from ..core.step import make_step
from ..neighbours.system import MAX_REALLOCATIONS, run_with_regrow
from .checks import check_neighbours, run_inputs

__all__ = ["AutoCheckpoint", "CHECKPOINT_MODES", "CheckpointScheme", "MAX_REALLOCATIONS",
           "NESTED_MIN_STEPS", "NestedCheckpoint", "NoCheckpoint", "StepCheckpoint",
           "checkpoint_mode", "checkpoint_scheme", "compiled_rollout", "rollout"]

#: The older spellings of the schemes, still accepted (``checkpoint_scheme`` maps them).
CHECKPOINT_MODES = (False, True, "step", "nested")


def checkpoint_mode(checkpoint, n_steps: int):
    """The older spelling of the scheme ``checkpoint`` means for a run of ``n_steps``:
    False, 'step' or 'nested' (``checkpoint_scheme(checkpoint).for_steps(n_steps)`` is the
    value itself)."""
    scheme = checkpoint_scheme(checkpoint).for_steps(int(n_steps))
    return {NoCheckpoint: False, StepCheckpoint: "step"}.get(type(scheme), "nested")


def compiled_rollout(config, neighbour_system, n_steps: int, checkpoint=NoCheckpoint(),
                     gradient_horizon: int | None = None):
    """The jitted ``run(state, nbrs, params) -> (state, nbrs, obs)`` of ``n_steps`` steps.

    One function per (config, neighbour system, n_steps, checkpoint scheme), cached: every
    rollout of that setup calls the same jitted function, which compiles once per input
    shape (a grown neighbour list is a new shape, new parameter values are not).

    Args:
        config: the case's static ``Config``.
        neighbour_system: the case's ``NeighbourSystem``.
        n_steps: steps per call (static).
        checkpoint: a ``CheckpointScheme`` (``core.checkpoints``: its memory/compute
            trade-off), or an older spelling: ``NoCheckpoint()`` (False, the default: store
            everything, for forward runs), ``StepCheckpoint()`` ('step': reverse mode keeps
            one state + list per step), ``NestedCheckpoint()`` ('nested': also segments of
            ~√n steps, memory O(√n) states for one more forward pass) or
            ``AutoCheckpoint()`` (True: by length).
        gradient_horizon: None, or K: the derivative is cut at every K-th step (see
            ``rollout``); with nested checkpointing the blocks of K steps are the
            rematerialised segments.

    Returns:
        the jitted function; ``obs`` has a leading (n_steps,) axis on every field. With
        ``config.time_step='adaptive'`` it also takes ``t_stop`` (s; default None: no stop):
        ``run(state, nbrs, params, t_stop)`` lands exactly on ``t_stop`` and does nothing
        in the steps after it (``obs.time_step`` 0; see ``core.step.make_step``).
    """
    n_steps = int(n_steps)
    horizon = check_horizon(gradient_horizon, n_steps)
    scheme = checkpoint_scheme(checkpoint)
    if (horizon is not None and isinstance(scheme, NestedCheckpoint)
            and scheme.segment is not None and scheme.segment != horizon):
        raise ValueError(f"checkpoint={scheme!r} with gradient_horizon={horizon}: the "
                         f"segments are the horizon's blocks of {horizon} steps; use "
                         "NestedCheckpoint()")
    return _scan_fn(config, neighbour_system, n_steps, scheme.for_steps(n_steps), horizon)


def check_horizon(gradient_horizon, n_steps: int) -> int | None:
    """``gradient_horizon`` as None (no truncation: also for K ≥ ``n_steps``, where the
    truncation never acts) or an int K in [1, n_steps); ValueError otherwise."""
    if gradient_horizon is None:
        return None
    k = positive_int("gradient_horizon", gradient_horizon,
                     "the steps of history a gradient keeps (e.g. 20), or None for all", INT32_MAX)
    return None if k >= n_steps else k


@functools.lru_cache(maxsize=64)
def _scan_fn(config, neighbour_system, n_steps: int, scheme: CheckpointScheme, horizon=None):
    """The jitted scan of ``compiled_rollout``; ``scheme`` is resolved (``for_steps``)."""
    # With checkpointing each step's physics is recomputed in the backward pass: reverse
    # mode holds one state per step instead of every intermediate of every iteration.
    step = make_step(config, neighbour_system, checkpoint=scheme)
    nested = isinstance(scheme, NestedCheckpoint)

    def run(state, nbrs, params, t_stop=None):
        def body(carry, _):
            s, nb = carry
            s, nb, obs = step(s, nb, params, t_stop)
            return (s, nb), obs

        if horizon is not None:
            return _truncated(body, state, nbrs, n_steps, horizon, nested)
        if not nested:
            (state, nbrs), obs = lax.scan(body, (state, nbrs), None, length=n_steps)
            return state, nbrs, obs
        inner = scheme.segment
        outer, rest = divmod(n_steps, inner)

        @jax.checkpoint
        def segment(carry, _):
            return lax.scan(body, carry, None, length=inner)

        carry, obs = lax.scan(segment, (state, nbrs), None, length=outer)
        obs = jax.tree_util.tree_map(lambda a: a.reshape((outer * inner,) + a.shape[2:]), obs)
        if rest:
            carry, tail = lax.scan(body, carry, None, length=rest)
            obs = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), obs, tail)
        return carry[0], carry[1], obs

    return jax.jit(run)


def _cut(state):
    """``state`` with the gradient through its history stopped (values unchanged); the
    wheel's body (samples, volumes, axle, inertia: its geometry, constant over a run) keeps
    its derivative, so design gradients (``wheel_design``) flow into every block."""
    return dataclasses.replace(lax.stop_gradient(state), wheel_body=state.wheel_body)


def _truncated(body, state, nbrs, n_steps: int, k: int, remat: bool):
    """``n_steps`` of ``body`` in blocks of ``k`` steps; each block after the first starts
    from ``_cut`` of the state (its value unchanged, the gradient through the dynamic state
    stopped). ``remat``: each block is one ``jax.checkpoint`` segment."""
    def block(carry, length):
        return lax.scan(body, carry, None, length=length)

    def later(carry, _):
        s, nb = carry
        return block((_cut(s), nb), k)

    if remat:
        block, later = jax.checkpoint(block, static_argnums=1), jax.checkpoint(later)
    carry, first = block((state, nbrs), k)
    parts = [first]
    blocks, rest = divmod(n_steps - k, k)
    if blocks:
        carry, obs = lax.scan(later, carry, None, length=blocks)
        parts.append(jax.tree_util.tree_map(
            lambda a: a.reshape((blocks * k,) + a.shape[2:]), obs))
    if rest:
        s, nb = carry
        carry, tail = block((_cut(s), nb), rest)
        parts.append(tail)
    obs = jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *parts)
    return carry[0], carry[1], obs


def check_steps(n_steps) -> int:
    """``n_steps`` as an int in [1, 2³¹ − 1] (the step counter is int32), else ValueError."""
    return positive_int("n_steps", n_steps, "the number of steps (the step counter is int32)",
                        INT32_MAX)


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def rollout(case, params=None, n_steps: int = 100, *, state=None, neighbours=None,
            checkpoint=AutoCheckpoint(), return_neighbours: bool = False,
            gradient_horizon: int | None = None):
    """Advance ``n_steps`` steps: ``final_state, obs = rollout(case, params, n_steps)``.

    Pure in ``params`` and ``state``: jit-able, and differentiable with ``jax.grad``,
    ``jax.jvp`` and ``vmap`` (iterative SESPH with a fixed iteration count; the tolerance
    mode is forward-only). With ``case.config.time_step='adaptive'`` the steps are
    adaptive (``obs.time_step`` holds each step's dt), and the
    rollout is forward-only: ``jax.grad``/``jax.jvp`` raise ValueError.

    Args:
        case: a ``Case`` from a scenario builder (gives config, neighbour system, state).
        params: ``Params`` pytree (default ``case.params``), of the case's float dtype
            (Python floats take it); or a dict of Params fields, e.g. ``{"viscosity":
            1e-3}``: ``case.params`` with those replaced.
        n_steps: number of steps (static).
        state: start state (default ``case.state``): one of this case (its particle counts
            and dtype).
        neighbours: the neighbour list to start from (default ``case.neighbours``), e.g.
            one a previous call grew (``return_neighbours=True``), so that this call need
            not grow it again.
        checkpoint: bounded reverse-mode memory, a ``CheckpointScheme``
            (``core.checkpoints``, with the memory/compute table). ``AutoCheckpoint()``
            (default; True): rematerialise each step, and from ``NESTED_MIN_STEPS`` steps
            on also segments of ~√n steps, so memory grows as √n; ``StepCheckpoint()``
            ('step') or ``NestedCheckpoint(segment=None)`` ('nested') force one scheme;
            ``NoCheckpoint()`` (False) stores every intermediate (fastest forward, for runs
            you do not differentiate).
        return_neighbours: also return the list the run started from (grown if needed).
        gradient_horizon: None (default: exact derivatives), or K ≥ 1: truncated-horizon
            derivatives for long losses. The run is cut into blocks of K steps (steps
            1..K, K+1..2K, …) and each block after the first starts from
            ``lax.stop_gradient`` of the state: values are unchanged bit for bit, and
            ``jax.grad``/``jax.jvp`` of an observable of step t (1-based) is its exact
            derivative **with the state at step b(t) = K·⌊(t − 1)/K⌋ held fixed**: it
            keeps the parameters' effect over the last t − b(t) steps (between 1 and K,
            K/2 on average over a window) and drops all that came through the state at
            b(t) and before. So the bias is exactly the dropped part
            ∂obs_t/∂state_{b(t)} · d state_{b(t)}/dp, and the truncated derivative is
            bounded by growth over K steps, not over t (for t ≤ K, the whole first
            block, it is exact; K ≥ n_steps gives the exact derivative everywhere). A
            derivative w.r.t. the start ``state`` only reaches observables of the first
            block — except through the wheel's body (its geometry: samples, volumes,
            axle, inertia), which is constant over a run and is not cut, so design
            gradients (``jaxsph.wheel_design``) keep their direct effect in every block.
            Choose K inside the trustworthy horizon (``jaxsph.sensitivity``).

    Returns:
        (final ``State``, ``Observables`` with a leading (n_steps,) axis on every field),
        and the start list used if ``return_neighbours``.

    Inputs that do not fit the case are refused before anything runs (also under
    ``jit``/``grad``/``vmap``: only types, shapes and dtypes are read): a params or state of
    another float dtype (``checks.DtypeMismatchError``, a TypeError and a ValueError, naming
    both dtypes), a state or list of other particle counts (ValueError naming them), params
    of another type (TypeError).

    If the neighbour list overflows while values are concrete (plain eager call), the list
    is grown and the rollout re-run from ``state`` (``neighbours.system.run_with_regrow``),
    so results never miss pairs; ``case.neighbours`` is left as it was. Under
    ``jit``/``grad`` the flag cannot be inspected: check ``obs.neighbour_overflow.any()``
    afterwards, or size the list first with an eager call and pass it as ``neighbours``.
    """
    n_steps = check_steps(n_steps)
    # types, particle counts and dtypes (also of tracers): a message, not a scan error
    params, state = run_inputs(case, params, state)
    validate_params(params, case.config)  # concrete values only: traced ones are skipped
    nbrs = check_neighbours(case, neighbours)
    fn = compiled_rollout(case.config, case.neighbour_system, n_steps, checkpoint,
                          gradient_horizon)

    def run(nb):
        final, final_nbrs, obs = fn(state, nb, params)
        return (final, obs), (final_nbrs.overflow if _concrete(obs.neighbour_overflow) else None)

    (final, obs), used, _ = run_with_regrow(run, case.neighbour_system, nbrs, state)
    return (final, obs, used) if return_neighbours else (final, obs)
