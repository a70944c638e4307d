"""The 'numba' backend: a compiled, multithreaded cell list on the host that writes the
padded rows directly.

Each rebuild is one host call (``host_rebuild.rebuild_if``: skipped when nothing moved,
one call per step for a whole ensemble under ``vmap``). On the host:

1. the listed particles [fluid | moving samples] are counting-sorted by cell (cells of
   edge ≥ H + skin, x fastest), their positions copied in that order so that the three
   x-neighbouring cells of a row lie contiguous in memory;
2. a parallel loop over the occupied cells (``prange``, a few neighbouring cells per work
   item) gathers each cell's candidates — the listed particles and the wall samples of
   the 3^D cells around it — once into contiguous scratch arrays; every particle of the
   cell tests them in a vectorised loop and appends its hits without a branch, writing
   its merged row (listed neighbours, then wall samples + N + M_w) and its wall row
   straight into the padded output, counting past the capacity instead of writing; the
   moving samples' rows are only counted (the merged rows hold their pairs). Measured on
   ``sph-3d``: per-particle scans (with or without cells of reach/2 and runs trimmed to
   the sphere) and branching appends were 1.5–2.5× slower;
3. the walls never move: their cell-sorted copy is built once per run and cached.

Periodic axes: the grid tiles the period exactly (cells of edge L/n along that axis), the
positions are folded into it, and a stencil cell past either end is read from the other end
with its candidates shifted by ±L, so the plain distance test finds the images (a period of
at least 2·reach leaves at most one image of a particle within reach).

No pairs are sorted or packed. Row order is the scan order (cells in a fixed order, each
cell's particles by index): not ascending, but the same input gives the same rows bit for
bit, so ``restore`` reproduces a run's rows exactly. A pair is listed when its distance,
computed in float64 from the given positions, is below H + skin (strictly).
"""
from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numba
import numpy as np

from ..core.periodic import wrap_host
from .host_rebuild import HostRowsSystem

#: A grid never gets more cells than this many per particle (plus a floor): a search box
#: much larger than the particles' extent coarsens the cells instead of allocating millions.
_CELLS_PER_PARTICLE = 8
_MIN_CELLS = 1 << 16
#: Occupied cells per parallel work item (each allocates its scratch arrays once).
_CELLS_PER_ITEM = 8
#: Cells per reach along each axis (cell edge ≈ (H + skin)/this); 1 measured fastest
#: (2: 1.5×, 3: 3× slower on ``sph-3d``: more gathering per particle).
_SUBDIVISION = 1


# ------------------------------------------------------------------ compiled kernels
# The helpers are plain ``njit`` functions: LLVM inlines them into ``_fill_rows`` anyway.
# Numba's own IR-level inlining (``inline="always"``) gave the same rebuild times
# (sph-3d 5.3–6.6 ms fastest, 3d-50k 33 ms, neighbour_rebuild.py) but doubled the cold
# compile of the first run on a fresh install (23 → 11 s on 2 cores): the Quick start
# pays it.
@numba.njit
def _clip_cell(f, n):
    """Cell index of the floored coordinate ``f`` on an axis of ``n`` cells, clipped (NaN:
    0). Clipping moves a point's cell by no more than it moves the point, so a point
    outside the grid still finds every neighbour (in the border cells)."""
    if f >= n - 1:  # also +inf
        return n - 1
    if f >= 0:  # NaN fails this test
        return int(f)
    return 0


@numba.njit
def _wrap_cell(o, n, length):
    """(cell, coordinate shift, m) of stencil cell ``o`` on an axis of ``n`` cells: on a
    periodic axis (``length`` = the period > 0) the cell folded into the grid and the shift
    that carries its points to the image next to the stencil's centre; else (o, 0)."""
    if length > 0:
        k = o // n  # floor division: -1 for a cell left of the grid
        return o - k * n, k * length
    return o, 0.0


@numba.njit
def _stencil_range(c, span, n, length):
    """(first, last) stencil cells around cell ``c`` on one axis: clipped to the grid on
    an open axis, unclipped (``_wrap_cell`` folds them) on a periodic one."""
    if length > 0:
        return c - span, c + span
    return max(c - span, 0), min(c + span, n - 1)


@numba.njit(cache=True)
def _sort_by_cell(x, cell_size, cells):
    """Counting sort of points (P, D≤3) into the cells of a grid (x fastest), serial;
    ``cell_size`` (3,): the cell edge along each axis, m.

    Returns (positions (P, 3) float64 in cell order (z = 0 in 2D), order (P,) int32: the
    original index of each sorted point, start (n_cells + 1,) int32: cell c holds sorted
    points start[c]:start[c+1]); points are clipped into the grid (``_clip_cell``).
    """
    p, d = x.shape
    n_cells = cells[0] * cells[1] * cells[2]
    cid = np.empty(p, np.int64)
    for i in range(p):
        c = 0
        stride = 1
        for a in range(d):
            c += _clip_cell(math.floor(x[i, a] / cell_size[a]), cells[a]) * stride
            stride *= cells[a]
        cid[i] = c
    start = np.zeros(n_cells + 1, np.int32)
    for i in range(p):
        start[cid[i] + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(p, np.int32)
    xs = np.zeros((p, 3), np.float64)
    for i in range(p):
        s = fill[cid[i]]
        fill[cid[i]] += 1
        order[s] = i
        for a in range(d):
            xs[s, a] = x[i, a]
    return xs, order, start


@numba.njit
def _gather(xs, order, start, cells, span, lengths, cx, cy, cz, gx, gy, gz, gi):
    """Copy the points of the cells within ``span`` cells of cell (cx, cy, cz) into the
    scratch arrays gx, gy, gz (positions, shifted to their image next to the cell on
    periodic axes: ``lengths`` (3,) the periods, 0 on open axes) and gi (original indices);
    returns how many. The (y, z) columns are scanned in a fixed order, each as one
    contiguous run of x cells (cell by cell where x is periodic)."""
    nx, ny, nz = cells[0], cells[1], cells[2]
    x0, x1 = _stencil_range(cx, span, nx, lengths[0])
    y0, y1 = _stencil_range(cy, span, ny, lengths[1])
    z0, z1 = _stencil_range(cz, span, nz, lengths[2])
    n = 0
    for oz in range(z0, z1 + 1):
        z, sz = _wrap_cell(oz, nz, lengths[2])
        for oy in range(y0, y1 + 1):
            y, sy = _wrap_cell(oy, ny, lengths[1])
            row = nx * (y + ny * z)
            if lengths[0] > 0:
                for ox in range(x0, x1 + 1):
                    x, sx = _wrap_cell(ox, nx, lengths[0])
                    for q in range(start[row + x], start[row + x + 1]):
                        gx[n] = xs[q, 0] + sx
                        gy[n] = xs[q, 1] + sy
                        gz[n] = xs[q, 2] + sz
                        gi[n] = order[q]
                        n += 1
            else:
                # + 0.0 on open axes: the coordinate unchanged, bit for bit
                for q in range(start[row + x0], start[row + x1 + 1]):
                    gx[n] = xs[q, 0]
                    gy[n] = xs[q, 1] + sy
                    gz[n] = xs[q, 2] + sz
                    gi[n] = order[q]
                    n += 1
    return n


@numba.njit
def _stencil_size(start, cells, span, lengths, cx, cy, cz):
    """How many points the cells within ``span`` cells of cell (cx, cy, cz) hold (as
    ``_gather`` visits them: a cell met twice on a short periodic axis counts twice)."""
    nx, ny, nz = cells[0], cells[1], cells[2]
    x0, x1 = _stencil_range(cx, span, nx, lengths[0])
    y0, y1 = _stencil_range(cy, span, ny, lengths[1])
    z0, z1 = _stencil_range(cz, span, nz, lengths[2])
    n = 0
    for oz in range(z0, z1 + 1):
        z, _ = _wrap_cell(oz, nz, lengths[2])
        for oy in range(y0, y1 + 1):
            y, _ = _wrap_cell(oy, ny, lengths[1])
            row = nx * (y + ny * z)
            if lengths[0] > 0:
                for ox in range(x0, x1 + 1):
                    x, _ = _wrap_cell(ox, nx, lengths[0])
                    n += start[row + x + 1] - start[row + x]
            else:
                n += start[row + x1 + 1] - start[row + x0]
    return n


@numba.njit
def _cell_rows(xs, order, start, c, gx, gy, gz, gi, n_c, bx, by, bz, bi, n_b, hit, row_m,
               row_w, r2, n_fluid, n_listed, n_total, walls_out, merged_out, counts):
    """The rows of the particles of cell ``c`` from its gathered candidates (see
    ``_fill_rows``)."""
    kb = walls_out.shape[1]
    k = merged_out.shape[1]
    n_walls = n_total - n_listed
    for s in range(start[c], start[c + 1]):
        p = order[s]
        xi, yi, zi = xs[s, 0], xs[s, 1], xs[s, 2]
        for t in range(n_c):
            d2 = (gx[t] - xi) ** 2 + (gy[t] - yi) ** 2 + (gz[t] - zi) ** 2
            hit[t] = (d2 < r2) & (gi[t] != p)
        if p >= n_fluid:  # a moving sample: its listed row is only counted
            n_l = 0
            for t in range(n_c):
                n_l += hit[t]
            counts[p, 0] = n_l
            counts[p, 1] = 0
            counts[p, 2] = 0
            continue
        n_m = 0
        for t in range(n_c):
            row_m[min(n_m, k)] = gi[t]
            n_m += hit[t]
        n_l = n_m
        for t in range(n_b):
            d2 = (bx[t] - xi) ** 2 + (by[t] - yi) ** 2 + (bz[t] - zi) ** 2
            hit[t] = d2 < r2
        n_w = 0
        for t in range(n_b):
            j = bi[t]
            row_w[min(n_w, kb)] = j
            row_m[min(n_m, k)] = j + n_listed
            n_w += hit[t]
            n_m += hit[t]
        for t in range(min(n_w, kb)):
            walls_out[p, t] = row_w[t]
        for t in range(n_w, kb):
            walls_out[p, t] = n_walls
        for t in range(min(n_m, k)):
            merged_out[p, t] = row_m[t]
        for t in range(n_m, k):
            merged_out[p, t] = n_total
        counts[p, 0] = n_l
        counts[p, 1] = n_w
        counts[p, 2] = n_m


@numba.njit(parallel=True, cache=True)
def _fill_rows(xs, order, start, occupied, cells, span, lengths, reach, ws, w_order, w_start,
               n_fluid, n_listed, n_total, walls_out, merged_out, counts):
    """Write every fluid particle's wall row and merged row, count every listed row.

    Work goes by cell: the candidates of a cell (the points of the cells within ``span``
    of it, listed and walls) are gathered once into contiguous scratch arrays, then every
    particle of the cell tests them in one loop the compiler vectorises, and appends its
    hits without a branch (each candidate is written at the next free slot of a scratch
    row, which advances on a hit: a branch would mispredict on most candidates).

    Args:
        xs, order, start: the listed particles sorted by cell (``_sort_by_cell``).
        occupied: (C,) int64 flat ids of the cells holding listed particles.
        cells: (3,) cells per axis; span: cells to scan on each side (cell edge ≥
            reach / span); lengths: (3,) the period of each periodic axis, 0 on open
            axes, m; reach: H + skin, m.
        ws, w_order, w_start: the walls sorted by cell on the same grid.
        n_fluid, n_listed, n_total: N, N + M_w, N + M_w + M (the merged padding).
        walls_out: (N, K_b) int32, filled with wall indices, padding M.
        merged_out: (N, K) int32, filled with listed indices, then wall indices + N + M_w,
            in scan order, padding n_total.
        counts: (N + M_w, 3) int32 out: listed, wall and merged neighbours of each
            listed particle (rows past N: listed only), also those past a capacity.
    """
    nx, ny = cells[0], cells[1]
    kb = walls_out.shape[1]
    k = merged_out.shape[1]
    r2 = reach * reach
    n_items = (len(occupied) + _CELLS_PER_ITEM - 1) // _CELLS_PER_ITEM
    for item in numba.prange(n_items):
        first = item * _CELLS_PER_ITEM
        last = min(first + _CELLS_PER_ITEM, len(occupied))
        # Scratch sized once per work item, for its largest stencil.
        most_c = 1
        most_b = 1
        for w in range(first, last):
            c = occupied[w]
            cx, cy, cz = c % nx, (c // nx) % ny, c // (nx * ny)
            most_c = max(most_c, _stencil_size(start, cells, span, lengths, cx, cy, cz))
            most_b = max(most_b, _stencil_size(w_start, cells, span, lengths, cx, cy, cz))
        gx, gy, gz = np.empty(most_c), np.empty(most_c), np.empty(most_c)
        gi = np.empty(most_c, np.int32)
        bx, by, bz = np.empty(most_b), np.empty(most_b), np.empty(most_b)
        bi = np.empty(most_b, np.int32)
        hit = np.empty(max(most_c, most_b), np.bool_)
        # Scratch rows one slot longer than the output: the slot past the capacity takes
        # every candidate once a row is full (its count still goes on).
        row_m = np.empty(k + 1, np.int32)
        row_w = np.empty(kb + 1, np.int32)
        for w in range(first, last):
            c = occupied[w]
            cx, cy, cz = c % nx, (c // nx) % ny, c // (nx * ny)
            n_c = _gather(xs, order, start, cells, span, lengths, cx, cy, cz, gx, gy, gz, gi)
            n_b = _gather(ws, w_order, w_start, cells, span, lengths, cx, cy, cz, bx, by, bz,
                          bi)
            _cell_rows(xs, order, start, c, gx, gy, gz, gi, n_c, bx, by, bz, bi, n_b, hit,
                       row_m, row_w, r2, n_fluid, n_listed, n_total, walls_out, merged_out,
                       counts)


# ------------------------------------------------------------------ the backend
@dataclasses.dataclass(frozen=True, eq=False)
class NumbaCellSystem(HostRowsSystem):
    """Compiled cell-list neighbour search on the host (see the module doc and
    ``NeighbourSystem``).

    Attributes:
        cell_size: (3,) float64 cell edges, m (≥ (H + skin)/``_SUBDIVISION``): one cubic
            edge on open axes, the period / its cells on periodic ones (the grid tiles it).
        cells: (3,) int64 cells per axis (1 along z in 2D).
        span: cells scanned on each side of a particle's cell (each edge · span ≥ H + skin).
        lengths: (3,) float64 period of each periodic axis, 0 on open axes, m.
        cache: the walls sorted by cell, built once per run (the walls never move).
    """

    cell_size: np.ndarray = None
    cells: np.ndarray = None
    span: int = 1
    lengths: np.ndarray = None

    name: ClassVar[str] = "numba"

    @classmethod
    def create(cls, x_boundary_shifted, **settings) -> "NumbaCellSystem":
        box, reach = np.asarray(settings["box"], float), float(settings["reach"])
        if box.shape not in ((2,), (3,)):
            raise ValueError(f"the 'numba' backend searches 2D or 3D boxes, got box {box}")
        if not (reach > 0 and math.isfinite(reach)):
            raise ValueError(f"reach={reach!r} (H + skin) must be a positive distance, m")
        n_total = settings["n_fluid"] + settings["n_moving"] + settings["n_boundary"]
        most = max(_CELLS_PER_PARTICLE * n_total, _MIN_CELLS)
        edge = reach / _SUBDIVISION
        while np.prod(np.maximum(np.floor(box / edge), 1)) > most:
            edge *= 1.25
        cells = np.maximum(np.floor(box / edge).astype(np.int64), 1)
        periodic = np.asarray(settings["periodic"], bool)
        # One cubic edge on open axes (≥ edge); a periodic axis's grid tiles its period.
        sizes = np.where(periodic, box / cells, float(np.max(box / cells)))
        lengths = np.where(periodic, box, 0.0)
        smallest = float(np.min(sizes))
        cells = np.concatenate([cells, np.ones(3 - len(box), np.int64)])
        sizes = np.concatenate([sizes, np.ones(3 - len(box))]).astype(np.float64)
        lengths = np.concatenate([lengths, np.zeros(3 - len(box))]).astype(np.float64)
        span = int(math.ceil(reach / smallest))
        if span > 1 and (span - 1) * smallest >= reach:  # ceil rounded up
            span -= 1
        return cls(cell_size=sizes, cells=cells, span=span, lengths=lengths, **settings)

    # -------------------------------------------------------------- host side
    def _walls(self, xb: np.ndarray):
        """The walls (M, D) sorted by cell; cached, keyed by their exact values."""
        hit = self.cache.get("walls")
        if hit is None or hit[0].dtype != xb.dtype or not np.array_equal(hit[0], xb):
            ws, order, start = _sort_by_cell(np.ascontiguousarray(xb), self.cell_size,
                                                self.cells)
            hit = (xb.copy(), ws, order, start)
            self.cache["walls"] = hit
        return hit[1:]

    def _host_build(self, xl, xb, walls_out, merged_out) -> np.ndarray:
        """One rebuild in search-box coordinates (``host_rebuild.Build``): rows written into
        ``walls_out`` (N, K_b) and ``merged_out`` (N, K); returns the (3,) largest counts of
        listed, wall and merged neighbours (above a capacity: overflow)."""
        xl, xb = np.asarray(xl), np.asarray(xb)
        if self.period is not None:  # the periodic axes folded into [0, L)
            xl, xb = wrap_host(xl, self.period), wrap_host(xb, self.period)
        ws, w_order, w_start = self._walls(xb)
        xs, order, start = _sort_by_cell(np.ascontiguousarray(xl), self.cell_size, self.cells)
        occupied = np.flatnonzero(np.diff(start))
        counts = np.empty((len(xl), 3), np.int32)
        _fill_rows(xs, order, start, occupied, self.cells, self.span, self.lengths, self.reach,
                   ws, w_order, w_start,
                   self.n_fluid, self.n_listed, self.n_total, walls_out, merged_out, counts)
        top = counts.max(0, initial=0)
        # Only fluid rows have wall and merged counts.
        return np.array([top[0], counts[:self.n_fluid, 1].max(initial=0),
                         counts[:self.n_fluid, 2].max(initial=0)], np.int32)
