"""One host rebuild per step for a whole ensemble: the ``lax.cond`` that skips a host
rebuild, made to survive ``vmap``.

Under ``vmap`` (``jaxsph.ensemble``) the positions carry a member axis, so the rebuild test
is one flag per member; ``lax.cond`` on a batched flag turns into a select that runs the
rebuild for every member at every step. ``rebuild_if`` is a ``custom_vmap`` instead: its
batched form makes at most one host call per step, and only when some member's flag is set;
that call rebuilds the flagged members and hands back the old rows of the others.
Unbatched it is the plain ``lax.cond`` (no host call when nothing moved).

Backends give it ``build(xl, xb, walls_out, merged_out) -> counts``: one member's rebuild
on the host, writing its rows into the given arrays (numpy, in place). ``HostRowsSystem``
is the protocol's side of every host backend ('kdtree', 'numba'): allocate, update and
restore around that one ``_host_build``.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.custom_batching import custom_vmap

from .system import Capacities, NeighbourSystem, Neighbours, Overflow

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


@dataclasses.dataclass(frozen=True, eq=False)
class HostRowsSystem(NeighbourSystem):
    """A backend whose rebuild runs on the host (see ``NeighbourSystem``): subclasses give
    ``_host_build`` (one rebuild, ``Build``), this class the rest of the protocol.

    The listed particles' own rows are not built, only counted (the merged rows hold
    their pairs). Every rebuild goes through ``rebuild_if``: no host call when nothing
    moved, one per step for a whole ensemble under ``vmap``.

    Attributes:
        cache: what a backend keeps of the walls between rebuilds (they never move).
        stats: host-call counters: "calls" (host calls from jit) and "members" (member
            rebuilds; an ensemble step makes one call that rebuilds only some members).
    """

    cache: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)
    stats: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    def _host_build(self, xl, xb, walls_out, merged_out) -> np.ndarray:
        """One rebuild in search-box coordinates (``Build``): listed (N + M_w, D) and wall
        (M, D) positions, rows written into ``walls_out`` (N, K_b) and ``merged_out``
        (N, K); returns the (3,) largest counts of listed, wall and merged neighbours (a
        count above its capacity is an overflow)."""
        raise NotImplementedError

    def _build(self, xl, xb, caps: Capacities, overflow: Overflow | None = None) -> Neighbours:
        """``Neighbours`` from one host rebuild at listed ``xl`` and walls ``xb`` (search-box
        coordinates), outside jit; ``overflow`` is OR-ed into the flags found."""
        walls = np.empty((self.n_fluid, caps.walls), np.int32)
        merged = np.empty((self.n_fluid, caps.merged), np.int32)
        counts = self._host_build(np.asarray(xl), np.asarray(xb), walls, merged)
        found = Overflow(listed=jnp.asarray(bool(counts[0] > caps.listed)),
                         cell_list=jnp.asarray(False),
                         walls=jnp.asarray(bool(counts[1] > caps.walls)),
                         merged=jnp.asarray(bool(counts[2] > caps.merged)),
                         support=jnp.asarray(False))
        return Neighbours(reference_position=jnp.asarray(xl), walls=jnp.asarray(walls),
                          merged=jnp.asarray(merged),
                          overflow=found if overflow is None else overflow | found,
                          capacities=caps)

    def allocate(self, x_fluid, x_boundary, *, x_moving=None, minimum: Capacities | None = None,
                 multiplier: float = 1.5) -> Neighbours:
        minimum = Capacities.zero() if minimum is None else minimum
        xb = self.shift(jnp.asarray(x_boundary, jnp.asarray(x_fluid).dtype))
        xl = self.listed_positions(x_fluid, x_moving)
        # exact counts first (rows of length 1, discarded), then headroom
        counts = self._host_build(np.asarray(xl), np.asarray(xb),
                                  np.empty((self.n_fluid, 1), np.int32),
                                  np.empty((self.n_fluid, 1), np.int32))
        kf, kb, k = self.row_capacities(counts, minimum, multiplier)
        nbrs = self._build(xl, xb, Capacities(listed=kf, cell_list=-1, walls=kb, merged=k,
                                              support=1))
        return self.with_support_capacity(nbrs, x_fluid, x_moving, x_boundary, multiplier,
                                          minimum.support)

    def update(self, nbrs: Neighbours, x_fluid, x_boundary, x_moving=None) -> Neighbours:
        xl = self.listed_positions(x_fluid, x_moving)
        moved = self.moved2(xl, nbrs.reference_position)
        flag = jnp.any(moved > (0.5 * self.skin) ** 2)
        caps = nbrs.capacities
        walls, merged, counts = rebuild_if(self._host_build, self.stats, flag, xl,
                                           self.shift(x_boundary), nbrs.walls, nbrs.merged)
        found = dataclasses.replace(nbrs.overflow, listed=counts[0] > caps.listed,
                                    walls=counts[1] > caps.walls,
                                    merged=counts[2] > caps.merged)
        return dataclasses.replace(nbrs, reference_position=jnp.where(flag, xl,
                                                                      nbrs.reference_position),
                                   walls=walls, merged=merged, overflow=nbrs.overflow | found)

    def restore(self, reference, capacity, error, x_boundary) -> Neighbours:
        ref, caps, flags = self._read_record(reference, capacity, error)
        return self._build(ref, self.shift(jnp.asarray(x_boundary, ref.dtype)), caps,
                           overflow=flags)
