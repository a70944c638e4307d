"""One host rebuild per step for a whole ensemble: the ``lax.cond`` that skips a host
rebuild, made to survive ``vmap``.

Under ``vmap`` (``jaxsph.ensemble``) the positions carry a member axis, so the rebuild test
is one flag per member; ``lax.cond`` on a batched flag turns into a select that runs the
rebuild for every member at every step. ``rebuild_if`` is a ``custom_vmap`` instead: its
batched form makes at most one host call per step, and only when some member's flag is set;
that call rebuilds the flagged members and hands back the old rows of the others.
Unbatched it is the plain ``lax.cond`` (no host call when nothing moved).

Backends give it ``build(xl, xb, walls_out, merged_out) -> counts``: one member's rebuild
on the host, writing its rows into the given arrays (numpy, in place).
"""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.custom_batching import custom_vmap

#: ``build(xl (N + M_w, D), xb (M, D), walls_out (N, K_b) int32, merged_out (N, K) int32)
#: -> (3,) int counts`` (largest listed, wall and merged row counts): one member's rebuild.
Build = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def _lead(a, trailing: int) -> tuple:
    return tuple(np.shape(a)[:np.ndim(a) - trailing])


def host_rebuild(build: Build, stats: dict, flag, xl, xb, walls, merged):
    """Host side: rebuild the flagged members, copy the old rows of the others.

    Every argument may carry leading member axes (size 1 or B, as ``pure_callback``'s
    ``expand_dims`` hands them over): flag (*B,), xl (*B, N + M_w, D), xb (*B, M, D),
    walls (*B, N, K_b), merged (*B, N, K).

    Returns:
        (walls, merged, counts (*B, 3) int32: zeros for members not rebuilt).
    """
    flag, xl, xb = np.asarray(flag), np.asarray(xl), np.asarray(xb)
    walls, merged = np.asarray(walls), np.asarray(merged)
    lead = np.broadcast_shapes(flag.shape, _lead(xl, 2), _lead(xb, 2), _lead(walls, 2),
                               _lead(merged, 2))
    size = int(np.prod(lead, dtype=np.int64))

    def members(a, trailing):
        return np.broadcast_to(a, lead + a.shape[a.ndim - trailing:]).reshape(
            (size,) + a.shape[a.ndim - trailing:])

    flags, xls, xbs = members(flag, 0), members(xl, 2), members(xb, 2)
    old_w, old_m = members(walls, 2), members(merged, 2)
    out_w = np.empty(old_w.shape, np.int32)
    out_m = np.empty(old_m.shape, np.int32)
    counts = np.zeros((size, 3), np.int32)
    stats["calls"] = stats.get("calls", 0) + 1
    for b in range(size):
        if flags[b]:
            counts[b] = build(xls[b], xbs[b], out_w[b], out_m[b])
            stats["members"] = stats.get("members", 0) + 1
        else:
            out_w[b], out_m[b] = old_w[b], old_m[b]
    return (out_w.reshape(lead + out_w.shape[1:]), out_m.reshape(lead + out_m.shape[1:]),
            counts.reshape(lead + (3,)))


def rebuild_if(build: Build, stats: dict, flag, xl, xb, walls, merged):
    """Rows rebuilt on the host where ``flag`` is set, the old rows elsewhere (jit-able).

    Args:
        build: one member's host rebuild (see the module doc).
        stats: a dict whose "calls" (host calls) and "members" (member rebuilds) counters
            the host side increments (what the tests count).
        flag: () bool, rebuild or not.
        xl: (N + M_w, D) listed positions, search-box coordinates, m.
        xb: (M, D) wall positions, search-box coordinates, m.
        walls: (N, K_b) int32 and merged: (N, K) int32, the rows held now.

    Returns:
        (walls (N, K_b) int32, merged (N, K) int32, counts (3,) int32: the largest listed,
        wall and merged counts of the rebuild, zeros without one). Under ``vmap`` every
        output has the member axis.
    """
    def call(flag, xl, xb, walls, merged):
        lead = np.broadcast_shapes(np.shape(flag), _lead(xl, 2), _lead(walls, 2),
                                   _lead(merged, 2), _lead(xb, 2))
        shapes = (jax.ShapeDtypeStruct(lead + walls.shape[-2:], jnp.int32),
                  jax.ShapeDtypeStruct(lead + merged.shape[-2:], jnp.int32),
                  jax.ShapeDtypeStruct(lead + (3,), jnp.int32))
        # expand_dims: under a further vmap the host still gets one call with every member.
        return jax.pure_callback(lambda *a: host_rebuild(build, stats, *a), shapes,
                                 flag, xl, xb, walls, merged, vmap_method="expand_dims")

    def keep(walls, merged):
        return walls, merged, jnp.zeros(np.shape(walls)[:-2] + (3,), jnp.int32)

    def fresh(xl, xb):
        """The unbatched rebuild: no old rows to hand over."""
        def host(xl, xb):
            stats["calls"] = stats.get("calls", 0) + 1
            stats["members"] = stats.get("members", 0) + 1
            out_w, out_m = np.empty(walls.shape, np.int32), np.empty(merged.shape, np.int32)
            counts = np.asarray(build(np.asarray(xl), np.asarray(xb), out_w, out_m), np.int32)
            return out_w, out_m, counts

        shapes = (jax.ShapeDtypeStruct(walls.shape, jnp.int32),
                  jax.ShapeDtypeStruct(merged.shape, jnp.int32),
                  jax.ShapeDtypeStruct((3,), jnp.int32))
        return jax.pure_callback(host, shapes, xl, xb)

    @custom_vmap
    def rebuilt(flag, xl, xb, walls, merged):
        return lax.cond(flag, lambda: fresh(xl, xb), lambda: keep(walls, merged))

    @rebuilt.def_vmap
    def rebuilt_batched(axis_size, in_batched, flag, xl, xb, walls, merged):
        def member_axis(a, batched):
            return a if batched else jnp.broadcast_to(a, (axis_size,) + np.shape(a))

        flag_b, xl_b, _, walls_b, merged_b = in_batched
        flag, xl = member_axis(flag, flag_b), member_axis(xl, xl_b)
        walls, merged = member_axis(walls, walls_b), member_axis(merged, merged_b)
        xb = xb if in_batched[2] else xb[None]  # one copy of the walls for every member
        out = lax.cond(jnp.any(flag), lambda: call(flag, xl, xb, walls, merged),
                       lambda: keep(walls, merged))
        return out, (True, True, True)

    return rebuilt(flag, xl, xb, walls, merged)
