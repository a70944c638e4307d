"""Pure, differentiable rollouts: ``lax.scan`` over a checkpointed step."""
from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..errors import NeighbourOverflowError
from ..core.rigid import moving_positions
from ..core.step import make_step

MAX_REALLOCATIONS = 6


#: From this many steps on, ``checkpoint=True`` nests the checkpoints (see ``_scan_fn``).
NESTED_MIN_STEPS = 256
CHECKPOINT_MODES = (False, True, "step", "nested")


@functools.lru_cache(maxsize=64)
def _scan_fn(config, neighbour_system, n_steps: int, checkpoint):
    """jit of ``(state, nbrs, params) -> (state, nbrs, obs)`` over ``n_steps`` steps.

    ``checkpoint``: False (store everything: forward runs), "step" (rematerialise each
    step: reverse mode keeps one state + neighbour list per step) or "nested" (also
    rematerialise segments of ~√n steps: memory O(√n) states for one more forward pass).
    """
    # With checkpointing each step's physics is recomputed in the backward pass: reverse
    # mode holds one state per step instead of every intermediate of every iteration.
    step = make_step(config, neighbour_system, checkpoint=bool(checkpoint))

    def run(state, nbrs, params):
        def body(carry, _):
            s, nb = carry
            s, nb, obs = step(s, nb, params)
            return (s, nb), obs

        if checkpoint != "nested":
            (state, nbrs), obs = lax.scan(body, (state, nbrs), None, length=n_steps)
            return state, nbrs, obs
        inner = max(1, math.isqrt(n_steps))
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


def _checkpoint_mode(checkpoint, n_steps: int):
    if checkpoint not in CHECKPOINT_MODES:
        raise ValueError(f"checkpoint={checkpoint!r}: use True (automatic), False, 'step' or "
                         "'nested'")
    if checkpoint is True:
        return "nested" if n_steps >= NESTED_MIN_STEPS else "step"
    return checkpoint


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def rollout(case, params=None, n_steps: int = 100, *, state=None, checkpoint: bool = True):
    """Advance ``n_steps`` fixed steps: ``final_state, obs = rollout(case, params, n_steps)``.

    Pure in ``params`` and ``state``: jit-able, and differentiable with ``jax.grad``,
    ``jax.jvp`` and ``vmap`` (iterative SESPH with a fixed iteration count; the tolerance
    mode is forward-only).

    Args:
        case: a ``Case`` from a scenario builder (gives config, neighbour list, state).
        params: ``Params`` pytree (default ``case.params``).
        n_steps: number of steps (static).
        state: start state (default ``case.state``).
        checkpoint: bounded reverse-mode memory. True (default): rematerialise each step,
            and from ``NESTED_MIN_STEPS`` steps on also segments of ~√n steps, so memory
            grows as √n; 'step' or 'nested' force one scheme; False stores every
            intermediate (fastest forward, for runs you do not differentiate).

    Returns:
        (final ``State``, ``Observables`` with a leading (n_steps,) axis on every field).

    If the neighbour list overflows while values are concrete (plain eager call), the list
    is grown and the rollout re-run, so results never miss pairs. Under ``jit``/``grad`` the
    flag cannot be inspected: check ``obs.neighbour_overflow.any()`` afterwards, or size the
    list with ``case.neighbours = case.neighbour_system.allocate(x_f, x_b, min_fluid=...,
    x_moving=rigid.moving_positions(state))``.
    """
    if int(n_steps) != n_steps or n_steps < 1:
        raise ValueError(f"n_steps={n_steps!r} must be a positive integer")
    params = case.params if params is None else params
    state = case.state if state is None else state
    for _ in range(MAX_REALLOCATIONS + 1):
        fn = _scan_fn(case.config, case.neighbour_system, int(n_steps),
                      _checkpoint_mode(checkpoint, int(n_steps)))
        final, final_nbrs, obs = fn(state, case.neighbours, params)
        if not _concrete(obs.neighbour_overflow) or not bool(np.any(obs.neighbour_overflow)):
            return final, obs
        case.neighbours = case.neighbour_system.grow(case.neighbours, state.fluid.x,
                                                     state.boundary.x, overflowed=final_nbrs,
                                                     x_moving=moving_positions(state))
    raise NeighbourOverflowError(
        f"neighbour list still overflowing after {MAX_REALLOCATIONS} re-allocations"
    )
