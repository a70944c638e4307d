"""The 'kdtree' backend: every rebuild on the host, with scipy's cKDTree.

One host call (a ``pure_callback`` from jit, through ``host_rebuild.rebuild_if``: none
when nothing moved, one per step for a whole ensemble under ``vmap``) builds the wall rows
and the merged rows at once. On a CPU that takes a tenth of the time of jax-md's cell-list rebuild plus the jitted
wall-row compaction, whose dense candidate rows and scatters dominate a 3D step; on an
accelerator the host round trip makes 'jax-md' the better choice. The listed particles'
own rows are not built, only counted (the merged rows hold their pairs).
"""
from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from .host_rebuild import rebuild_if
from .rows import pack
from .system import Capacities, NeighbourSystem, Neighbours, Overflow


@dataclasses.dataclass(frozen=True, eq=False)
class KDTreeSystem(NeighbourSystem):
    """cKDTree neighbour search on the host (see the module doc and ``NeighbourSystem``).

    Attributes:
        cache: the walls' tree, built once per run (the walls never move).
        stats: host-call counters: "calls" (host calls from jit) and "members" (member
            rebuilds; an ensemble step makes one call that rebuilds only some members).
    """

    name: ClassVar[str] = "kdtree"
    cache: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)
    stats: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    def _host_rows(self, xl, xb, kf: int, kb: int, k: int):
        """Host rebuild of every part, in search-box coordinates.

        Args:
            xl: (N + M_w, D) listed positions; xb: (M, D) wall positions.
            kf, kb, k: capacities of the listed, wall and merged rows.

        Returns:
            (wall rows (N, kb) int32, merged rows (N, k) int32, the largest counts (3,)
            int32 of listed neighbours, wall neighbours and merged neighbours: a count
            above its capacity is an overflow).
        """
        xl = np.asarray(xl, np.float64)
        n_l, n, m = len(xl), self.n_fluid, self.n_boundary
        pairs = cKDTree(xl).query_pairs(self.reach, output_type="ndarray")
        i = np.concatenate([pairs[:, 0], pairs[:, 1]])
        j = np.concatenate([pairs[:, 1], pairs[:, 0]])
        cf = int(np.bincount(i, minlength=n_l).max(initial=0))
        bi = bj = np.zeros(0, np.int64)
        if m:
            key = ("walls", hash(np.asarray(xb).tobytes()))
            if key not in self.cache:  # the walls never move: one tree per run
                self.cache.clear()
                self.cache[key] = cKDTree(np.asarray(xb, np.float64))
            sd = cKDTree(xl[:n]).sparse_distance_matrix(self.cache[key], self.reach,
                                                        output_type="ndarray")
            bi, bj = sd["i"].astype(np.int64), sd["j"].astype(np.int64)
        rows, cb = pack(bi, bj, n, kb, m)
        fluid_rows = i < n  # rows of moving samples are not needed
        merged, cm = pack(np.concatenate([i[fluid_rows], bi]),
                          np.concatenate([j[fluid_rows], bj + n_l]), n, k, self.n_total)
        return rows, merged, np.array([cf, cb, cm], np.int32)

    def _build(self, xl, xb, caps: Capacities, overflow: Overflow | None = None) -> Neighbours:
        """``Neighbours`` from one host rebuild at listed ``xl`` and walls ``xb`` (search-box
        coordinates), outside jit; ``overflow`` is OR-ed into the flags found."""
        rows, merged, counts = self._host_rows(xl, xb, caps.listed, caps.walls, caps.merged)
        found = Overflow(listed=jnp.asarray(bool(counts[0] > caps.listed)),
                         cell_list=jnp.asarray(False),
                         walls=jnp.asarray(bool(counts[1] > caps.walls)),
                         merged=jnp.asarray(bool(counts[2] > caps.merged)),
                         support=jnp.asarray(False))
        return Neighbours(reference_position=jnp.asarray(xl), walls=jnp.asarray(rows),
                          merged=jnp.asarray(merged),
                          overflow=found if overflow is None else overflow | found,
                          capacities=caps)

    def allocate(self, x_fluid, x_boundary, *, x_moving=None, minimum: Capacities | None = None,
                 multiplier: float = 1.5) -> Neighbours:
        minimum = Capacities.zero() if minimum is None else minimum
        xb = self.shift(jnp.asarray(x_boundary, jnp.asarray(x_fluid).dtype))
        xl = self.listed_positions(x_fluid, x_moving)
        *_, counts = self._host_rows(xl, xb, 1, 1, 1)  # exact counts first, then headroom
        # The listed rows take the system's multiplier, as jax-md's do.
        kf = min(max(int(counts[0] * self.capacity_multiplier), minimum.listed, 1),
                 max(self.n_listed - 1, 1))
        kb = min(max(int(math.ceil(counts[1] * multiplier)) + 2, minimum.walls, 1),
                 max(self.n_boundary, 1))
        k = min(max(int(math.ceil(counts[2] * multiplier)) + 2, minimum.merged, 1), kf + kb)
        nbrs = self._build(xl, xb, Capacities(listed=kf, cell_list=-1, walls=kb, merged=k,
                                              support=1))
        k_h = self.support_capacity(nbrs.merged, k, x_fluid, x_moving, x_boundary, multiplier,
                                    minimum.support)
        return dataclasses.replace(nbrs, capacities=dataclasses.replace(nbrs.capacities,
                                                                        support=k_h))

    def _host_build(self, xl, xb, walls_out, merged_out) -> np.ndarray:
        """One member's rebuild for ``host_rebuild.rebuild_if``: rows into ``walls_out``
        (N, K_b) and ``merged_out`` (N, K), the (3,) largest counts returned."""
        rows, merged, counts = self._host_rows(xl, xb, 0, walls_out.shape[1],
                                               merged_out.shape[1])
        walls_out[...], merged_out[...] = rows, merged
        return counts

    def update(self, nbrs: Neighbours, x_fluid, x_boundary, x_moving=None) -> Neighbours:
        # No host call when nothing moved; under vmap (ensembles) one call per step
        # rebuilds only the members that moved (``host_rebuild``).
        xl = self.listed_positions(x_fluid, x_moving)
        moved = jnp.sum((xl - nbrs.reference_position) ** 2, -1)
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
