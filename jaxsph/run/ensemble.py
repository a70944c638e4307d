"""Ensembles: many parameter sets in one compiled call (``vmap``), sharded over devices.

Scaling out: a batch of ``Params`` (leading axis B) runs as one ``jit(vmap(rollout))``.
With several devices (GPUs, or CPU devices forced with
``XLA_FLAGS=--xla_force_host_platform_device_count=N``) the batch axis is sharded over a
1-D device mesh, so each device integrates B/N members; across hosts, start every process
with ``jax.distributed.initialize()`` first — ``jax.devices()`` then spans all hosts and the
same call shards over all of them.
"""
from __future__ import annotations

import dataclasses
import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ..core.state import validate_batch
from ..neighbours.system import run_with_regrow
from .checks import check_neighbours, check_params, check_state
from .rollout import NoCheckpoint, check_steps, checkpoint_scheme, compiled_rollout


def stack_params(params_list):
    """Stack a list of ``Params`` into one batched ``Params`` (leading axis B)."""
    if not params_list:
        raise ValueError("stack_params needs at least one Params")
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *params_list)


def sweep(params, **values):
    """A batch of ``params`` with the named fields replaced by the given 1-D value arrays,
    e.g. ``sweep(case.params, viscosity=[1e-4, 1e-3, 1e-2])`` (all the same length B)."""
    if not values:
        raise ValueError("sweep needs at least one field, e.g. viscosity=[1e-4, 1e-3]")
    arrays = {k: np.asarray(v, float) for k, v in values.items()}
    sizes = {a.shape for a in arrays.values()}
    if len(sizes) != 1 or len(next(iter(sizes))) != 1:
        raise ValueError(f"sweep values must be 1-D arrays of one length, got "
                         f"{ {k: a.shape for k, a in arrays.items()} }")
    names = {f.name for f in dataclasses.fields(params)}
    for k in arrays:
        if k not in names:
            raise ValueError(f"{k!r} is not a Params field: choose from {sorted(names)}")
    b = next(iter(sizes))[0]
    if b == 0:
        raise ValueError("sweep values are empty: give at least one value per field")
    for k, a in arrays.items():
        if np.ndim(getattr(params, k)) != 0:
            raise ValueError(f"{k!r} is not a scalar field (shape {np.shape(getattr(params, k))}): "
                             "sweep scalar fields, or build members with stack_params")
    batch = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (b,) + jnp.shape(x)), params)
    batch = dataclasses.replace(batch, **{k: jnp.asarray(a, getattr(params, k).dtype)
                                          for k, a in arrays.items()})
    validate_batch(batch, int(np.shape(params.gravity)[-1]))
    return batch


def compiled_ensemble(config, neighbour_system, n_steps: int, checkpoint=NoCheckpoint()):
    """The jitted ``run(state, nbrs, params) -> (state, nbrs, obs)`` over a batch of params.

    ``params`` carries a leading axis B; ``state`` and ``nbrs`` are shared by all members,
    and every output gets the leading (B,) axis. One function per (config, neighbour
    system, n_steps, checkpoint scheme), cached: it compiles once per batch and list shape
    (new parameter values reuse the program). ``checkpoint`` as in ``rollout``.
    """
    n_steps = int(n_steps)
    return _ensemble_fn(config, neighbour_system, n_steps,
                        checkpoint_scheme(checkpoint).for_steps(n_steps))


@functools.lru_cache(maxsize=32)
def _ensemble_fn(config, neighbour_system, n_steps: int, checkpoint):
    run = compiled_rollout(config, neighbour_system, n_steps, checkpoint)
    # vmap the jitted scan over the params' leading axis; one compile per batch shape.
    return jax.jit(jax.vmap(run, in_axes=(None, None, 0)))


def ensemble(case, params, n_steps: int, *, state=None, neighbours=None,
             checkpoint=NoCheckpoint(),
             devices=None, return_neighbours: bool = False):
    """Run ``n_steps`` for every member of a batched ``params`` in one compiled call.

    Args:
        case: the scenario (all members share geometry, config and start state).
        params: batched ``Params`` (e.g. from ``sweep`` or ``stack_params``), axis B, of
            the case's float dtype (another is refused, naming both: see ``rollout``).
        n_steps: steps per member (static).
        state: start state (default ``case.state``; one of this case), shared by all
            members.
        neighbours: the neighbour list to start from (default ``case.neighbours``), e.g.
            one an earlier call grew (``return_neighbours=True``).
        checkpoint: as in ``rollout`` (``NoCheckpoint()``, the default, for forward
            sweeps; ``AutoCheckpoint()`` to differentiate).
        devices: devices to shard the batch over (default ``jax.devices()``); the batch is
            sharded when there are several and B is a multiple of their number.
        return_neighbours: also return the list the run started from (grown if needed).

    Returns:
        (final ``State`` batched over B, ``Observables`` with shape (B, n_steps, ...)), and
        the start list used if ``return_neighbours``. The neighbour list is shared: if any
        member overflows it, the list is grown and the whole batch re-run (eager calls
        only, as for ``rollout``); ``case.neighbours`` is left as it was.
    """
    n_steps = check_steps(n_steps)
    # a batched Params of the case's dtype, a state and list of this case: a message now,
    # not a scan error (types, shapes and dtypes only: tracers pass the same way)
    params = check_params(case, params, batched=True)
    leaves = jax.tree_util.tree_leaves(params)
    sizes = {np.shape(x)[0] if np.ndim(x) else None for x in leaves}
    if len(sizes) != 1 or None in sizes:
        raise ValueError("params must be batched: every field needs the same leading axis "
                         "(use jaxsph.sweep or jaxsph.stack_params)")
    b = sizes.pop()
    validate_batch(params, case.config)  # every member; traced values are skipped
    state = check_state(case, state)
    neighbours = check_neighbours(case, neighbours)
    devices = list(jax.devices() if devices is None else devices)
    if len(devices) > 1 and b % len(devices) == 0:
        mesh = Mesh(np.array(devices), ("batch",))
        params = jax.device_put(params, NamedSharding(mesh, PartitionSpec("batch")))
    else:
        if len(devices) > 1:
            warnings.warn(f"batch of {b} is not a multiple of the {len(devices)} devices: running "
                          "it unsharded on one device (pad the batch to shard it)", stacklevel=2)
        params = jax.device_put(params, devices[0])
    fn = compiled_ensemble(case.config, case.neighbour_system, n_steps, checkpoint)

    def run(nb):
        final, final_nbrs, obs = fn(state, nb, params)
        if isinstance(obs.neighbour_overflow, jax.core.Tracer):
            return (final, obs), None
        # (B,) flags: the shared list must hold the pairs of every member.
        return (final, obs), final_nbrs.overflow

    (final, obs), used, _ = run_with_regrow(run, case.neighbour_system, neighbours, state)
    return (final, obs, used) if return_neighbours else (final, obs)
