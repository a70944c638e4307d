"""Row helpers shared by the neighbour backends: packing pairs into dense rows (host),
compacting masked rows (device), and the static wall cell table.

A *row* is the fixed-length list of one fluid particle's neighbours: an (N, K) int32 array,
neighbours first (ascending where a backend sorts them), then padding with a fill index that
points one past the last real particle. Every backend hands the physics the same rows.
"""
from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
from jax import lax
from scipy.spatial import cKDTree

from ..core.periodic import minimum_image, wrap_device, wrap_host


def pack(i, j, n_rows: int, capacity: int, fill: int):
    """Host: pairs (i, j) → rows (n_rows, capacity) int32, neighbours ascending.

    Args:
        i, j: (P,) int arrays of pairs (row i holds j); in any order.
        n_rows: number of rows (particles that own rows).
        capacity: row length K; pairs past it are dropped (and reported by the count).
        fill: padding index.

    Returns:
        (rows (n_rows, capacity) int32, the largest row count: > capacity means overflow).
    """
    # One int64 key per pair, sorted by value (far faster than a lexsort or an argsort).
    span = int(max(j.max(initial=0), fill)) + 1
    key = np.sort(i.astype(np.int64) * span + j)
    i, j = key // span, key % span
    counts = np.bincount(i, minlength=n_rows)
    slot = np.arange(len(i)) - np.repeat(np.cumsum(counts) - counts, counts)
    rows = np.full((n_rows, capacity), fill, np.int32)
    keep = slot < capacity
    rows[i[keep], slot[keep]] = j[keep]
    return rows, int(counts.max(initial=0))


def rank(keep):
    """(P, S) int32: the rank of each kept entry among the kept entries of its row (0 for
    the first; meaningless where not kept): an exclusive prefix count (jit-able).

    A GPU runs ``cumsum`` as one CUB scan; XLA's CPU backend runs it as a reduce-window
    of the whole row per entry (O(S²), and a mask fused into it is recomputed for every
    read: ``within_support``'s distance test was), several times slower than a product
    with a triangular matrix of ones, which is exact (0/1 terms, sums ≤ S < 2^24)."""
    def scan(keep):
        return jnp.cumsum(keep, 1, dtype=jnp.int32) - 1

    def product(keep):
        s = keep.shape[1]
        tri = (jnp.arange(s)[:, None] <= jnp.arange(s)[None, :]).astype(jnp.float32)
        return (keep.astype(jnp.float32) @ tri).astype(jnp.int32) - 1

    return lax.platform_dependent(keep, cpu=product, default=scan)


def compact(values, keep, capacity: int, fill: int):
    """Move the kept entries of each row to the front, keeping their order (jit-able).

    Args:
        values: (N, C) int candidates.
        keep: (N, C) bool, which candidates to keep.
        capacity: length K of the output rows.
        fill: padding index of the output.

    Returns:
        (rows (N, capacity) int32, overflow: scalar bool, True if a row kept more than K).
    """
    slot = rank(keep)
    overflow = jnp.any(slot[:, -1] >= capacity) if values.shape[1] else jnp.asarray(False)
    rows = jnp.broadcast_to(jnp.arange(values.shape[0])[:, None], values.shape)
    slot = jnp.where(keep, slot, capacity)  # out of range → dropped
    out = jnp.full((values.shape[0], capacity), fill, jnp.int32)
    return out.at[rows, slot].set(values.astype(jnp.int32), mode="drop"), overflow


@dataclasses.dataclass(frozen=True, eq=False)
class WallTable:
    """Which static wall samples can be near each cell of a grid over the search box.

    Walls never move, so this is computed once, outside jit; a rebuild then only tests
    each fluid particle against its own cell's candidates. (jax-md has no bipartite
    fluid × wall list, and putting the walls into the fluid list makes every rebuild scan
    the walls' own rows too: in a 3D dam break ~5× more rows than fluid.)

    Attributes:
        cell_size: edge of the cubic cells, m (≥ reach).
        cells: (D,) int, cells per axis (x fastest in the flat cell id).
        table: (n_cells, C) int32 candidate samples per cell, ascending, padded with M.
        n_boundary: M, the number of wall samples.
        reach: H + skin, m: candidates are kept within this distance.
        period: the static period (``core.periodic``; None: no periodic axis): candidates
            and distances then take the images across it.
    """

    cell_size: float
    cells: np.ndarray
    table: np.ndarray
    n_boundary: int
    reach: float
    period: tuple | None = None

    @classmethod
    def build(cls, x_boundary_shifted, box, reach: float, period=None) -> "WallTable":
        """Table for walls (M, D) given in search-box coordinates (box from 0 to ``box``, m),
        periodic along the axes of ``period`` (``core.periodic``)."""
        cells = np.maximum(np.floor(box / reach).astype(int), 1)
        cell_size = float(np.max(box / cells))  # ≥ reach
        ids = np.arange(int(np.prod(cells)))
        grid = np.stack(np.unravel_index(ids, cells, order="F"), -1)  # x fastest, as cell_of
        centres = (grid + 0.5) * cell_size
        xb = np.asarray(x_boundary_shifted, float)
        boxsize = None
        if period is not None:  # images: a periodic tree, points folded into the period
            xb, centres, boxsize = wrap_host(xb, period), wrap_host(centres, period), period
        if len(xb):
            # Every sample within reach of any point of the cell.
            half_diag = 0.5 * cell_size * math.sqrt(len(cells))
            lists = cKDTree(xb, boxsize=boxsize).query_ball_point(centres, reach + half_diag)
            width = max(max((len(l) for l in lists), default=0), 1)
            table = np.full((len(lists), width), len(xb), np.int32)
            for k, l in enumerate(lists):
                table[k, :len(l)] = np.sort(l)
        else:
            table = np.zeros((len(centres), 1), np.int32)
        return cls(cell_size=cell_size, cells=cells, table=table, n_boundary=len(xb),
                   reach=reach, period=period)

    @property
    def width(self) -> int:
        """C, the most candidates of any cell: no wall row ever needs more."""
        return max(self.table.shape[1], 1)

    def cell_of(self, x_shifted):
        """(N,) flat cell ids of positions (N, D) in search-box coordinates (clipped)."""
        c = jnp.floor(wrap_device(x_shifted, self.period) / self.cell_size).astype(jnp.int32)
        c = jnp.clip(c, 0, jnp.asarray(self.cells - 1))
        strides = np.cumprod(np.concatenate([[1], self.cells[:-1]])).astype(np.int32)
        return jnp.sum(c * jnp.asarray(strides), axis=-1)

    def rows(self, x_fluid_shifted, x_boundary_shifted, capacity: int):
        """Wall samples within ``reach`` of each fluid particle (jit-able).

        Args:
            x_fluid_shifted: (N, D) fluid positions, search-box coordinates, m.
            x_boundary_shifted: (M, D) wall positions, search-box coordinates, m.
            capacity: row length K_b.

        Returns:
            (rows (N, K_b) int32 wall indices in [0, M), padding M; overflow scalar bool).
        """
        cand = jnp.asarray(self.table)[self.cell_of(x_fluid_shifted)]          # (N, C)
        xb = jnp.concatenate([x_boundary_shifted,
                              jnp.full((1, x_boundary_shifted.shape[1]), 1e30,
                                       x_boundary_shifted.dtype)])
        d2 = jnp.sum(minimum_image(x_fluid_shifted[:, None, :] - xb[cand], self.period) ** 2, -1)
        # (the padding's far dummy is excluded by index too: its image may come near)
        return compact(cand, (d2 < self.reach**2) & (cand < self.n_boundary), capacity,
                       self.n_boundary)


def merge(listed_idx, wall_rows, n_fluid: int, n_moving: int, n_boundary: int, capacity: int):
    """Merge listed rows and wall rows into one row per fluid particle (jit-able).

    Args:
        listed_idx: (N [+ M_w], K_f) rows over the listed particles [fluid | moving
            samples], padding ≥ N + M_w; rows past N (the moving samples') are ignored.
        wall_rows: (N, K_b) wall indices, padding M.
        n_fluid, n_moving, n_boundary: N, M_w, M.
        capacity: K of the merged rows.

    Returns:
        (merged (N, K) indices in list order [fluid | moving | walls], padding
        N + M_w + M; overflow scalar bool).
    """
    listed, total = n_fluid + n_moving, n_fluid + n_moving + n_boundary
    listed_idx = listed_idx[:n_fluid]
    j = jnp.concatenate([jnp.where(listed_idx < listed, listed_idx, total),
                         jnp.where(wall_rows < n_boundary, wall_rows + listed, total)], axis=1)
    return compact(j, j < total, capacity, total)
