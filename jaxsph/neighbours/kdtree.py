"""The 'kdtree' backend: every rebuild on the host, with scipy's cKDTree.

One host call (a ``pure_callback`` from jit, through ``host_rebuild.rebuild_if``: none
when nothing moved, one per step for a whole ensemble under ``vmap``) builds the wall rows
and the merged rows at once. The CPU default when numba is missing ('numba' rebuilds about
10× faster); on an accelerator the host round trip makes 'jax-cells' the better choice.
The listed particles' own rows are not built, only counted (the merged rows hold their
pairs). Periodic axes: both trees get cKDTree's ``boxsize`` (the period there, 0 = open
elsewhere), the positions folded into the period first, so the pairs across it are found.
"""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np
from scipy.spatial import cKDTree

from ..core.periodic import wrap_host
from .host_rebuild import HostRowsSystem
from .rows import pack


@dataclasses.dataclass(frozen=True, eq=False)
class KDTreeSystem(HostRowsSystem):
    """cKDTree neighbour search on the host (see the module doc and ``NeighbourSystem``).

    Attributes:
        cache: the walls' tree, built once per run (the walls never move).
    """

    name: ClassVar[str] = "kdtree"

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
        period = self.period
        box = None
        if period is not None:  # open axes: boxsize 0
            xl, xb, box = wrap_host(xl, period), wrap_host(np.asarray(xb), period), period
        pairs = cKDTree(xl, boxsize=box).query_pairs(self.reach, output_type="ndarray")
        i = np.concatenate([pairs[:, 0], pairs[:, 1]])
        j = np.concatenate([pairs[:, 1], pairs[:, 0]])
        cf = int(np.bincount(i, minlength=n_l).max(initial=0))
        bi = bj = np.zeros(0, np.int64)
        if m:
            key = ("walls", hash(np.asarray(xb).tobytes()))
            if key not in self.cache:  # the walls never move: one tree per run
                self.cache.clear()
                self.cache[key] = cKDTree(np.asarray(xb, np.float64), boxsize=box)
            sd = cKDTree(xl[:n], boxsize=box).sparse_distance_matrix(
                self.cache[key], self.reach, output_type="ndarray")
            bi, bj = sd["i"].astype(np.int64), sd["j"].astype(np.int64)
        rows, cb = pack(bi, bj, n, kb, m)
        fluid_rows = i < n  # rows of moving samples are not needed
        merged, cm = pack(np.concatenate([i[fluid_rows], bi]),
                          np.concatenate([j[fluid_rows], bj + n_l]), n, k, self.n_total)
        return rows, merged, np.array([cf, cb, cm], np.int32)

    def _host_build(self, xl, xb, walls_out, merged_out) -> np.ndarray:
        """One member's rebuild for ``host_rebuild.rebuild_if``: rows into ``walls_out``
        (N, K_b) and ``merged_out`` (N, K), the (3,) largest counts returned."""
        rows, merged, counts = self._host_rows(xl, xb, 0, walls_out.shape[1],
                                               merged_out.shape[1])
        walls_out[...], merged_out[...] = rows, merged
        return counts
