"""The 'jax-cells' backend: a sort-based cell list entirely inside XLA (no host round trip),
written for GPUs; it runs on CPUs too (slower than the host backends there).

A rebuild, all jitted:

1. each listed particle [fluid | moving samples] gets the flat id of its cell (edge ≥ H +
   skin, x fastest, on a grid padded by one empty cell on every side so that no
   neighbouring id leaves it); a stable sort by id gives the cell-sorted order and
   ``searchsorted`` each cell's start;
2. the 3^D cells around a fluid particle are read as 3^(D-1) *strips* of three cells
   consecutive along x, which are contiguous runs of the sorted order: each strip is a
   fixed number of slots (``Capacities.cell_list``; a strip holding more sets the
   cell-list overflow flag), gathered, distance-tested and appended to the particle's
   merged row (a per-strip prefix sum and scatter, so no candidate array wider than one
   strip is ever built);
3. the walls never move: their cell-sorted order and cell starts are computed once (at
   ``create``) and carried in ``Neighbours.listed`` (a ``WallCells``: arguments of the
   compiled program rather than constants folded into it); their strips are scanned the
   same way, with an exact static slot count, into the wall rows and the merged rows.

Periodic axes (``CellGrid.lengths``): the grid tiles the period, positions are folded into
it, and the stencil's cells wrap around it: along a periodic y or z a strip's row is taken
modulo the cells; along a periodic x each strip is one cell (its neighbours are not
contiguous in the sorted order). An axis of fewer than three cells has each of its cells
once in the stencil, so no candidate is met twice, and the distance test takes the
minimum image: every pair across the period is found once.

Row order is the scan order (strips in a fixed order, each strip's particles by cell, then
by index): not ascending, but the same positions give the same rows bit for bit, so
``restore`` rebuilds exactly the rows a run held. A pair is listed when the squared
distance, in the positions' dtype, is at most (H + skin)² (as the 'kdtree' backend).

Counts keep running past a capacity (entries past it are dropped and the flag set), so one
pass with capacities of 1 gives ``allocate`` the exact counts it sizes the rows from. Under
``vmap`` (ensembles) the rebuild's ``cond`` becomes a select: every member pays for a
search at every step (on a 2-core CPU, 2D dam break of 5 000 particles, rebuilding every
other step alone: 4 members took 8.2× the wall of one).
"""
from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..core.periodic import minimum_image, wrap_device, wrap_host
from ..core.pytree import pytree_dataclass
from .rows import rank
from .system import Capacities, NeighbourSystem, Neighbours, Overflow

#: A grid never has more cells than this many per particle (plus a floor): a search box
#: much larger than the particles' extent coarsens the cells instead of allocating
#: millions of empty ones.
_CELLS_PER_PARTICLE = 4
_MIN_CELLS = 1 << 12
#: Cell edges exceed H + skin by this relative margin plus this fraction of the box, so
#: that rounding of float32 coordinates (a few ulps of the box) can never put two
#: particles within reach more than one cell apart.
_EDGE_MARGIN = 1e-3
_BOX_MARGIN = 1e-6


@pytree_dataclass
class WallCells:
    """The static walls sorted by cell, on the device (``Neighbours.listed`` of this backend).

    Attributes:
        order: (M,) int32 wall indices in cell order (each cell's by index).
        start: (n_cells + 1,) int32: cell c's walls are ``order[start[c]:start[c + 1]]``.
    """

    order: jax.Array
    start: jax.Array


@dataclasses.dataclass(frozen=True)
class CellGrid:
    """A uniform grid over the search box, padded by one empty cell on every side.

    Attributes:
        cells: (D,) int, interior cells per axis.
        cell_size: (D,) cell edges, m (each ≥ H + skin).
        strides: (D,) int, flat-id strides of the padded grid (x fastest).
        n_cells: cells of the padded grid.
        strips: (3^(D-1),) int flat-id offsets of the strips around a cell: the strip at
            offset o of cell f is cells f − 1 + o … f + 1 + o (no periodic axis).
        lengths: (D,) the period of each periodic axis, 0 on open axes, m; () when no axis
            is periodic.
        wrapped_strips: with a periodic axis, the strips as (S, D) per-axis cell offsets
            (``strip_bounds``): on an open x the offset −1 starts a run of three cells,
            on a periodic x each strip is one cell; () otherwise.
    """

    cells: tuple
    cell_size: tuple
    strides: tuple
    n_cells: int
    strips: tuple
    lengths: tuple = ()
    wrapped_strips: tuple = ()

    @property
    def period(self) -> tuple | None:
        """The static period (``core.periodic``), None without a periodic axis."""
        return self.lengths if self.lengths else None

    def coords_of(self, x):
        """(P, D) int32 padded cell coordinates (1 … cells) of positions (P, D), search-box
        coordinates, m (clipped as ``cell_of``)."""
        xp = np if isinstance(x, np.ndarray) else jnp
        size = xp.asarray(self.cell_size, x.dtype)
        c = xp.clip(xp.floor(x / size), 0, xp.asarray(self.cells, x.dtype) - 1)
        return xp.where(c == c, c, 0).astype(xp.int32) + 1

    def strip_bounds(self, coords, offsets):
        """(first, end) flat ids of the strip with per-axis ``offsets`` (D,) around cells
        at padded ``coords`` (P, D) (numpy or jax): the strip's points are the sorted
        order's entries start[first] … start[end] − 1 (periodic grids only)."""
        xp = np if isinstance(coords, np.ndarray) else jnp
        periodic = np.asarray(self.lengths) > 0
        n = xp.asarray(self.cells, xp.int32)
        c = coords + offsets
        c = xp.where(periodic, xp.mod(c - 1, n) + 1, c)  # open axes: padding cells empty
        first = xp.sum(c * xp.asarray(self.strides, xp.int32), axis=-1).astype(xp.int32)
        return first, first + (1 if periodic[0] else 3)

    @classmethod
    def build(cls, box, reach: float, n_particles: int, periodic=None) -> "CellGrid":
        box = np.asarray(box, float)
        edge = reach * (1 + _EDGE_MARGIN) + _BOX_MARGIN * float(np.max(box))
        cells = np.maximum(np.floor(box / edge).astype(np.int64), 1)
        limit = max(_CELLS_PER_PARTICLE * n_particles, _MIN_CELLS)
        while np.prod(cells + 2) > limit and np.any(cells > 1):
            cells = np.maximum(cells * 3 // 4, 1)  # coarser cells: more slots, no lost pair
        dims = cells + 2
        strides = np.cumprod(np.concatenate([[1], dims[:-1]]))
        strips = sorted(int(np.dot(o, strides[1:]))
                        for o in itertools.product((-1, 0, 1), repeat=len(box) - 1))
        lengths, wrapped = (), ()
        if periodic is not None and any(periodic):
            lengths = tuple(float(b) if p else 0.0 for p, b in zip(periodic, box))

            def offsets(a):
                if a == 0 and not periodic[0]:
                    return (-1,)  # the run x − 1 … x + 1
                if periodic[a] and cells[a] < 3:
                    return tuple(range(int(cells[a])))  # every cell of the axis, once
                return (-1, 0, 1)

            wrapped = tuple(tuple(int(v) for v in o[::-1]) for o in itertools.product(
                *[offsets(a) for a in reversed(range(len(box)))]))
        return cls(cells=tuple(int(c) for c in cells),
                   cell_size=tuple(float(s) for s in box / cells),
                   strides=tuple(int(s) for s in strides), n_cells=int(np.prod(dims)),
                   strips=tuple(strips), lengths=lengths, wrapped_strips=wrapped)

    @property
    def n_strips(self) -> int:
        """Strips around a cell."""
        return len(self.wrapped_strips) if self.lengths else len(self.strips)

    def cell_of(self, x):
        """(P,) int32 flat ids of positions (P, D) in search-box coordinates, m (numpy or
        jax). Clipped to the interior: clipping never moves a point's cell by more than it
        moves the point, so a point outside the box still finds its neighbours (in the
        border cells, which then hold more)."""
        xp = np if isinstance(x, np.ndarray) else jnp
        size = xp.asarray(self.cell_size, x.dtype)
        c = xp.clip(xp.floor(x / size), 0, xp.asarray(self.cells, x.dtype) - 1)
        c = xp.where(c == c, c, 0).astype(xp.int32) + 1  # NaN → the first cell
        return xp.sum(c * xp.asarray(self.strides, xp.int32), axis=-1).astype(xp.int32)

    def interior(self) -> np.ndarray:
        """Flat ids of every interior cell (where ``cell_of`` puts particles)."""
        axes = [np.arange(1, c + 1) for c in self.cells]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(self.cells))
        return grid @ np.asarray(self.strides)


@dataclasses.dataclass(frozen=True)
class SearchPlan:
    """Everything static a rebuild depends on (hashable by value, so that systems of the
    same geometry share compiled programs).

    Attributes:
        grid: the ``CellGrid``.
        n_fluid, n_listed, n_boundary: N, N + M_w, M.
        reach: H + skin, m.
        wall_slots: slots of a wall strip (the most wall samples of any strip).
    """

    grid: CellGrid
    n_fluid: int
    n_listed: int
    n_boundary: int
    reach: float
    wall_slots: int

    @property
    def n_total(self) -> int:
        return self.n_listed + self.n_boundary


def _sort(plan: SearchPlan, xl):
    """(order (P,), cell starts (n_cells + 1,), cells of the fluid (N,)) of listed (P, D)."""
    cell = plan.grid.cell_of(xl)
    sorted_cell, order = lax.sort((cell, lax.iota(jnp.int32, cell.shape[0])), num_keys=1,
                                  is_stable=True)
    start = jnp.searchsorted(sorted_cell, jnp.arange(plan.grid.n_cells + 1, dtype=jnp.int32))
    return order, start.astype(jnp.int32), cell[:plan.n_fluid]


def _max_strip(plan: SearchPlan, xl):
    """Scalar int32: the most listed particles in any strip around a fluid particle."""
    grid = plan.grid
    xl = wrap_device(xl, grid.period)
    _, start, cell = _sort(plan, xl)
    if not plan.n_fluid:
        return jnp.int32(0)
    if grid.period is not None:
        coords = grid.coords_of(xl[:plan.n_fluid])
        bounds = [grid.strip_bounds(coords, jnp.asarray(o, jnp.int32))
                  for o in grid.wrapped_strips]
        return jnp.max(jnp.stack([start[end] - start[first] for first, end in bounds]))
    return jnp.max(jnp.stack([start[cell + o + 2] - start[cell + o - 1]
                              for o in grid.strips]))


def _search(plan: SearchPlan, caps: Capacities, xl, xb, walls: WallCells):
    """One rebuild at listed ``xl`` (N + M_w, D) and walls ``xb`` (M, D), search-box
    coordinates (jit-able; ``plan`` and ``caps`` static).

    Returns:
        (wall rows (N, K_b) int32 padding M, merged rows (N, K) int32 padding N + M_w + M,
        counts (4,) int32: the most listed particles in a strip, listed neighbours, wall
        neighbours and neighbours of any fluid particle; a count above its capacity is an
        overflow).
    """
    xl, xb = lax.stop_gradient(xl), lax.stop_gradient(xb)
    period = plan.grid.period
    xl, xb = wrap_device(xl, period), wrap_device(xb, period)
    n, n_l, m, n_total = plan.n_fluid, plan.n_listed, plan.n_boundary, plan.n_total
    slots, kb, k = max(caps.cell_list, 1), caps.walls, caps.merged
    r2 = jnp.asarray(plan.reach**2, xl.dtype)
    far = jnp.full((1, xl.shape[1]), jnp.inf, xl.dtype)
    strips = jnp.asarray(plan.grid.strips, jnp.int32)
    order, start, cell = _sort(plan, xl)
    xf_t = xl[:n].T
    me = jnp.arange(n, dtype=jnp.int32)
    if period is not None:
        coords = plan.grid.coords_of(xl[:n])
        offsets = jnp.asarray(plan.grid.wrapped_strips, jnp.int32)

    def strip(s, starts, n_slots, x_sorted, index_sorted, pad):
        """(strip sizes (N,), candidate indices (N, S), kept mask (N, S)) of strip ``s``;
        ``x_sorted`` (D, P + 1) is coordinate-major with the far pad at ``pad``."""
        lane = jnp.arange(n_slots, dtype=jnp.int32)
        if period is None:
            lo = starts[cell + strips[s] - 1]
            size = starts[cell + strips[s] + 2] - lo
        else:
            first, end = plan.grid.strip_bounds(coords, offsets[s])
            lo = starts[first]
            size = starts[end] - lo
        valid = lane < size[:, None]
        slot = jnp.where(valid, lo[:, None] + lane, pad)
        # One 1-D gather per coordinate: XLA's CPU backend runs these several times
        # faster than a gather of (D,) rows; a GPU does not mind.
        d2 = sum(_axis_gap(xf_t[a][:, None] - x_sorted[a][slot], period, a) ** 2
                 for a in range(len(x_sorted)))
        return size, index_sorted[slot], valid & (d2 <= r2)

    def append(rows, filled, j, keep):
        capacity = rows.shape[1]
        at = jnp.where(keep, filled[:, None] + rank(keep), capacity)  # past K: dropped
        return rows.at[me[:, None], at].set(j, mode="drop"), filled + jnp.sum(
            keep, 1, dtype=jnp.int32)

    # Listed neighbours (a loop over the strips: one body to compile, the same on GPUs).
    x_sorted = jnp.concatenate([xl[order], far]).T
    index_sorted = jnp.concatenate([order, jnp.full((1,), n_total, jnp.int32)])

    def listed_strip(s, carry):
        merged, count, most = carry
        size, j, keep = strip(s, start, slots, x_sorted, index_sorted, n_l)
        merged, count = append(merged, count, j, keep & (j != me[:, None]))
        return merged, count, jnp.maximum(most, jnp.max(size, initial=0))

    merged, count, most = lax.fori_loop(
        0, plan.grid.n_strips, listed_strip,
        (jnp.full((n, k), n_total, jnp.int32), jnp.zeros(n, jnp.int32), jnp.int32(0)))
    n_listed_nbrs = count
    wall_rows, wall_count = jnp.full((n, kb), m, jnp.int32), jnp.zeros(n, jnp.int32)
    if m and plan.wall_slots:
        xb_sorted = jnp.concatenate([xb[walls.order], far]).T
        wall_sorted = jnp.concatenate([walls.order, jnp.full((1,), m, jnp.int32)])

        def wall_strip(s, carry):
            merged, count, wall_rows, wall_count = carry
            _, j, keep = strip(s, walls.start, plan.wall_slots, xb_sorted, wall_sorted, m)
            wall_rows, wall_count = append(wall_rows, wall_count, j, keep)
            merged, count = append(merged, count, j + n_l, keep)
            return merged, count, wall_rows, wall_count

        merged, count, wall_rows, wall_count = lax.fori_loop(
            0, plan.grid.n_strips, wall_strip, (merged, count, wall_rows, wall_count))

    def top(c):
        return jnp.max(c, initial=0)

    counts = jnp.stack([most, top(n_listed_nbrs), top(wall_count), top(count)])
    return wall_rows, merged, counts.astype(jnp.int32)


def _axis_gap(d, period, axis: int):
    """Coordinate differences ``d`` along ``axis``, the minimum image if it is periodic."""
    if period is None or not period[axis] > 0:
        return d
    length = jnp.asarray(period[axis], d.dtype)
    return d - length * jnp.round(d / length)


#: Jitted for use outside jit (allocate, restore); compiled once per plan and capacities.
_search_jit = jax.jit(_search, static_argnums=(0, 1))
_max_strip_jit = jax.jit(_max_strip, static_argnums=0)


@dataclasses.dataclass(frozen=True, eq=False)
class JaxCellSystem(NeighbourSystem):
    """Sort-based cell list inside XLA (see the module doc and ``NeighbourSystem``).

    Attributes:
        grid: the ``CellGrid`` (static).
        wall_order, wall_start: the walls sorted by cell (numpy; ``WallCells`` on device).
        wall_slots: the most wall samples any strip around an interior cell holds (exact:
            the walls never move, so the wall strips never overflow).
    """

    grid: CellGrid
    wall_order: np.ndarray
    wall_start: np.ndarray
    wall_slots: int

    name: ClassVar[str] = "jax-cells"

    @classmethod
    def create(cls, x_boundary_shifted, **settings) -> "JaxCellSystem":
        xb = np.asarray(x_boundary_shifted, float).reshape(-1, len(settings["box"]))
        grid = CellGrid.build(settings["box"], settings["reach"],
                              settings["n_fluid"] + settings["n_moving"] + len(xb),
                              periodic=settings["periodic"])
        xb = wrap_host(xb, grid.period)  # as ``_search`` folds them
        cell = grid.cell_of(xb)
        order = np.argsort(cell, kind="stable").astype(np.int32)
        start = np.searchsorted(cell[order], np.arange(grid.n_cells + 1)).astype(np.int32)
        inner = grid.interior()
        if grid.period is None:
            slots = max((int(np.max(start[inner + o + 2] - start[inner + o - 1], initial=0))
                         for o in grid.strips), default=0)
        else:
            coords = np.stack(np.meshgrid(*[np.arange(1, c + 1) for c in grid.cells],
                                          indexing="ij"), -1).reshape(-1, len(grid.cells))
            spans = [grid.strip_bounds(coords, np.asarray(o)) for o in grid.wrapped_strips]
            slots = max((int(np.max(start[end] - start[first], initial=0))
                         for first, end in spans), default=0)
        return cls(grid=grid, wall_order=order, wall_start=start, wall_slots=slots, **settings)

    # ------------------------------------------------------------------ the search
    def _wall_cells(self) -> WallCells:
        return WallCells(order=jnp.asarray(self.wall_order), start=jnp.asarray(self.wall_start))

    @staticmethod
    def _flags(counts, caps: Capacities, overflow: Overflow | None = None) -> Overflow:
        found = Overflow(listed=counts[1] > caps.listed, cell_list=counts[0] > caps.cell_list,
                         walls=counts[2] > caps.walls, merged=counts[3] > caps.merged,
                         support=jnp.asarray(False))
        return found if overflow is None else overflow | found

    @functools.cached_property
    def plan(self) -> SearchPlan:
        """The static part of a rebuild (``SearchPlan``)."""
        return SearchPlan(grid=self.grid, n_fluid=self.n_fluid, n_listed=self.n_listed,
                          n_boundary=self.n_boundary, reach=self.reach,
                          wall_slots=self.wall_slots)

    def _build(self, xl, xb, caps: Capacities, overflow: Overflow | None = None) -> Neighbours:
        """``Neighbours`` from one rebuild at listed ``xl`` and walls ``xb`` (search-box
        coordinates), outside jit; ``overflow`` is OR-ed into the flags found."""
        walls = self._wall_cells()
        rows, merged, counts = _search_jit(self.plan, caps, xl, xb, walls)
        return Neighbours(reference_position=xl, walls=rows, merged=merged,
                          overflow=self._flags(counts, caps, overflow), capacities=caps,
                          listed=walls)

    # ------------------------------------------------------------------ the protocol
    def allocate(self, x_fluid, x_boundary, *, x_moving=None, minimum: Capacities | None = None,
                 multiplier: float = 1.5) -> Neighbours:
        minimum = Capacities.zero() if minimum is None else minimum
        xl = self.listed_positions(x_fluid, x_moving)
        xb = self.shift(jnp.asarray(x_boundary, xl.dtype))
        # Exact counts first (strip slots enough for every strip, rows of 1), then headroom.
        exact = max(int(_max_strip_jit(self.plan, xl)), 1)
        probe = Capacities(listed=1, cell_list=exact, walls=1, merged=1, support=1)
        _, _, counts = _search_jit(self.plan, probe, xl, xb, self._wall_cells())
        counts = [int(c) for c in np.asarray(counts)]
        slots = min(max(int(math.ceil(exact * multiplier)) + 2, minimum.cell_list, 1),
                    max(self.n_listed, 1))
        kf, kb, k = self.row_capacities(
            counts[1:4], minimum, multiplier,
            most_walls=min(self.n_boundary, self.grid.n_strips * self.wall_slots))
        nbrs = self._build(xl, xb, Capacities(listed=kf, cell_list=slots, walls=kb, merged=k,
                                              support=1))
        return self.with_support_capacity(nbrs, x_fluid, x_moving, x_boundary, multiplier,
                                          minimum.support)

    def update(self, nbrs: Neighbours, x_fluid, x_boundary, x_moving=None) -> Neighbours:
        xl = lax.stop_gradient(self.listed_positions(x_fluid, x_moving))
        moved = self.moved2(xl, nbrs.reference_position)
        caps = nbrs.capacities
        walls = nbrs.listed
        if not isinstance(walls, WallCells):
            raise ValueError(f"this list was not made by the {self.name!r} backend (it carries "
                             f"{type(walls).__name__}, not WallCells): allocate it with this "
                             "neighbour system")

        def rebuild(args):
            xl, xb = args
            rows, merged, counts = _search(self.plan, caps, xl, xb, walls)
            return xl, rows, merged, counts

        def keep(_):
            return nbrs.reference_position, nbrs.walls, nbrs.merged, jnp.zeros(4, jnp.int32)

        # Under vmap (ensembles) this cond becomes a select: every member searches.
        ref, rows, merged, counts = lax.cond(jnp.any(moved > (0.5 * self.skin) ** 2), rebuild,
                                             keep, (xl, self.shift(x_boundary)))
        return Neighbours(reference_position=ref, walls=rows, merged=merged,
                          overflow=self._flags(counts, caps, nbrs.overflow), capacities=caps,
                          listed=walls)

    def restore(self, reference, capacity, error, x_boundary) -> Neighbours:
        ref, caps, flags = self._read_record(reference, capacity, error)
        return self._build(ref, self.shift(jnp.asarray(x_boundary, ref.dtype)), caps,
                           overflow=flags)
