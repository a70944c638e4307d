"""Neighbours of the fluid particles: jax-md for fluid–fluid, a cell table for the walls.

* Fluid–fluid pairs come from a jax-md *dense* neighbour list over the fluid particles
  only (row i holds the neighbours of fluid particle i), on a non-periodic box (domain +
  margin, ``space.free()``), rebuilt inside jit once a particle moved more than half the
  skin.
* Moving boundary samples (a rigid wheel) join the fluid in that jax-md list: their rows
  are computed but unused, and their motion also triggers rebuilds.
* Fluid–wall pairs: wall samples never move, so which samples can be near a given grid
  cell is computed once, outside jit (``cKDTree``), as a table ``cell → candidate samples``. When the fluid list is rebuilt, each fluid particle
  takes its cell's candidates and keeps those within H + skin. jax-md has no bipartite
  (fluid × boundary) list; putting the walls into the fluid list made every rebuild scan
  all wall samples' rows too (for 3D dam breaks ~5× more rows than fluid).

Both parts keep fixed capacities; an overflow is reported in ``did_buffer_overflow`` and
the driver re-allocates larger and re-runs the chunk.
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax_md import partition, space
from jax_md.partition import PartitionError
from jax_md.partition import PartitionErrorCode as PEC
from scipy.spatial import cKDTree

from ..core.pytree import pytree_dataclass, static_field
from ..errors import NeighbourOverflowError


@pytree_dataclass
class Neighbours:
    """Neighbour state carried through the simulation (a pytree).

    Attributes:
        fluid: jax-md dense ``NeighborList`` over fluid particles, idx (N, K_f).
        boundary: (N, K_b) boundary sample indices per fluid particle; padding = M.
        merged: (N, K) both merged into one row per particle, indices into the particle
            order [fluid (N) | moving samples (M_w) | walls (M)], padding = N + M_w + M. The SPH sums run over these
            rows, so a particle with few wall neighbours carries no K_b padding.
        boundary_overflow, merged_overflow: True once a row needed more than its capacity.
        support_overflow: True once a particle had more than ``support_capacity``
            neighbours closer than H (the rows ``NeighbourSystem.within_support`` makes
            each step for the SPH sums).
        boundary_capacity: K_b (static); capacity: K (static); support_capacity: K_H
            (static), the row length of the per-step pruned rows.
    """

    fluid: object
    boundary: jax.Array
    merged: jax.Array
    boundary_overflow: jax.Array
    merged_overflow: jax.Array
    support_overflow: jax.Array
    boundary_capacity: int = static_field()
    capacity: int = static_field()
    support_capacity: int = static_field()

    @property
    def did_buffer_overflow(self):
        return (self.fluid.did_buffer_overflow | self.boundary_overflow | self.merged_overflow
                | self.support_overflow)

    @property
    def reference_position(self):
        return self.fluid.reference_position

    @property
    def max_occupancy(self) -> int:
        """Neighbour slots per fluid particle in the merged rows (K)."""
        return int(self.capacity)


#: Backends for the fluid (+ moving samples) list: 'kdtree' builds rows on the host with
#: scipy's cKDTree (a callback from jit; fast on CPU), 'jax-md' with jax-md's cell list
#: (all on the device: the choice on GPUs). 'auto' picks by the default JAX backend.
NEIGHBOUR_BACKENDS = ("auto", "kdtree", "jax-md")


def resolve_backend(name: str) -> str:
    if name not in NEIGHBOUR_BACKENDS:
        raise ValueError(f"neighbour_backend={name!r}: choose one of {list(NEIGHBOUR_BACKENDS)}")
    if name == "auto":
        return "kdtree" if jax.default_backend() == "cpu" else "jax-md"
    return name


def _pack(i, j, n_rows: int, capacity: int, fill: int):
    """Host: pairs (i, j) → (n_rows, capacity) int32 rows, neighbours ascending, padding
    ``fill``; and the largest row count (> capacity means overflow)."""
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


@pytree_dataclass
class TreeList:
    """The fluid list of the 'kdtree' backend, with the parts of jax-md's ``NeighborList``
    interface the rest of jaxsph uses (``reference_position``, ``error``, ``max_occupancy``,
    ``did_buffer_overflow``; ``idx`` is empty: the merged rows hold the pairs). ``NeighbourSystem`` builds it, with the
    wall and merged rows, in one host call to scipy's cKDTree: on a CPU a tenth of the
    time of jax-md's cell-list rebuild and the jitted wall-row compaction, whose dense
    candidate rows and scatters dominate a 3D step. On an accelerator the host round trip
    makes 'jax-md' the better choice.
    """

    idx: jax.Array
    reference_position: jax.Array
    error: object
    max_occupancy: int = static_field()
    cell_list_capacity: object = static_field(default=None)

    @property
    def did_buffer_overflow(self):
        return self.error.code & jnp.uint8(PEC.NEIGHBOR_LIST_OVERFLOW)


@dataclasses.dataclass(frozen=True, eq=False)
class TreeListFns:
    """Settings of the 'kdtree' backend (in place of jax-md's ``NeighborListFns``): the
    rebuild threshold skin/2, m, and the headroom of the listed rows."""

    skin: float
    capacity_multiplier: float


@dataclasses.dataclass(frozen=True, eq=False)
class NeighbourSystem:
    """Builds, updates and grows ``Neighbours`` for one particle set.

    Attributes:
        fns: jax-md ``NeighborListFns`` for fluid + moving samples (allocate outside jit,
            update inside).
        origin: (D,) lower corner of the search box in world coordinates, m.
        box: (D,) edge lengths of the search box, m.
        n_fluid, n_boundary: fluid particles and static wall samples.
        cell_size: edge of the boundary lookup cells, m (≥ H + skin).
        cells: (D,) number of lookup cells per axis.
        table: (n_cells, C) boundary candidates per cell, padded with n_boundary.
        reach: H + skin, m: boundary samples kept within this distance.
        cutoff: H, m: the per-step rows keep pairs closer than this.
    """

    fns: object
    origin: np.ndarray
    box: np.ndarray
    n_fluid: int
    n_boundary: int
    cell_size: float
    cells: np.ndarray
    table: np.ndarray
    reach: float
    n_moving: int = 0
    cutoff: float = 0.0
    cache: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    @property
    def on_host(self) -> bool:
        """True for the 'kdtree' backend: rebuilds run on the host (cKDTree)."""
        return isinstance(self.fns, TreeListFns)

    def _host_rows(self, xl, xb, kf: int, kb: int, k: int):
        """Host rebuild of every part (search-box coordinates): listed (N + M_w, D) and
        wall (M, D) positions → wall rows (N, kb), merged rows (N, k) and the largest
        counts (3,) int32 of listed neighbours (against ``kf``), wall rows and merged rows.

        Only the merged rows feed the physics; the listed particles' own rows (jax-md's
        ``idx``) are not built here, just counted."""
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
        rows, cb = _pack(bi, bj, n, kb, m)
        fluid_rows = i < n  # rows of moving samples are not needed
        merged, cm = _pack(np.concatenate([i[fluid_rows], bi]),
                           np.concatenate([j[fluid_rows], bj + n_l]), n, k, self.n_total)
        return rows, merged, np.array([cf, cb, cm], np.int32)

    def _host_neighbours(self, xl, xb, kf, kb, k, error=None, support_capacity=1):
        """``Neighbours`` from one host rebuild (outside jit)."""
        rows, merged, counts = self._host_rows(xl, xb, kf, kb, k)
        code = (PEC.NEIGHBOR_LIST_OVERFLOW if counts[0] > kf else 0) if error is None else error
        fl = TreeList(idx=jnp.zeros((len(xl), 0), jnp.int32), reference_position=jnp.asarray(xl),
                      error=PartitionError(jnp.asarray(code, jnp.uint8)), max_occupancy=kf)
        return Neighbours(fluid=fl, boundary=jnp.asarray(rows), merged=jnp.asarray(merged),
                          boundary_overflow=jnp.asarray(bool(counts[1] > kb)),
                          merged_overflow=jnp.asarray(bool(counts[2] > k)),
                          support_overflow=jnp.asarray(False), boundary_capacity=kb,
                          capacity=k, support_capacity=support_capacity), counts

    @property
    def n_total(self) -> int:
        return self.n_fluid + self.n_moving + self.n_boundary

    def _listed(self, x_fluid, x_moving):
        """Shifted positions of the particles in the jax-md list: fluid, then moving samples."""
        xf = self.shift(jnp.asarray(x_fluid))
        if not self.n_moving:
            if x_moving is not None and len(x_moving):
                raise ValueError("this neighbour system has no moving samples: leave x_moving out")
            return xf
        if x_moving is None or x_moving.shape[0] != self.n_moving:
            got = None if x_moving is None else tuple(x_moving.shape)
            raise ValueError(f"x_moving must hold the {self.n_moving} wheel samples' positions "
                             f"(got {got}): pass rigid.moving_positions(state)")
        return jnp.concatenate([xf, self.shift(jnp.asarray(x_moving, xf.dtype))])

    def shift(self, x):
        """World → search-box coordinates (the box starts at 0)."""
        return x - jnp.asarray(self.origin, x.dtype)

    def _cell_of(self, x_shifted):
        c = jnp.floor(x_shifted / self.cell_size).astype(jnp.int32)
        c = jnp.clip(c, 0, jnp.asarray(self.cells - 1))
        strides = np.cumprod(np.concatenate([[1], self.cells[:-1]])).astype(np.int32)
        return jnp.sum(c * jnp.asarray(strides), axis=-1)

    def _boundary_rows(self, x_fluid_shifted, x_boundary_shifted, capacity):
        """(N, capacity) boundary samples within ``reach`` of each fluid particle + overflow."""
        cand = jnp.asarray(self.table)[self._cell_of(x_fluid_shifted)]          # (N, C)
        xb = jnp.concatenate([x_boundary_shifted,
                              jnp.full((1, x_boundary_shifted.shape[1]), 1e30, x_boundary_shifted.dtype)])
        d2 = jnp.sum((x_fluid_shifted[:, None, :] - xb[cand]) ** 2, -1)
        return _compact(cand, d2 < self.reach**2, capacity, self.n_boundary)

    def _merge(self, fluid_idx, boundary_rows, capacity):
        """Compact jax-md (N [+ M_w], K_f) and wall (N, K_b) rows into (N, capacity) + overflow."""
        n, listed, total = self.n_fluid, self.n_fluid + self.n_moving, self.n_total
        fluid_idx = fluid_idx[:n]  # rows of moving samples are not needed
        j = jnp.concatenate([jnp.where(fluid_idx < listed, fluid_idx, total),
                             jnp.where(boundary_rows < self.n_boundary, boundary_rows + listed,
                                       total)], axis=1)
        return _compact(j, j < total, capacity, total)

    def allocate(self, x_fluid, x_boundary, min_fluid: int = 0, min_boundary: int = 0,
                 min_merged: int = 0, multiplier: float = 1.5, x_moving=None,
                 min_support: int = 0) -> Neighbours:
        """Allocate for fluid (N, D), walls (M, D) and moving samples (M_w, D) positions,
        with at least the given row capacities."""
        xf = self.shift(jnp.asarray(x_fluid))
        xb = self.shift(jnp.asarray(x_boundary, xf.dtype))
        xl = self._listed(x_fluid, x_moving)
        if self.on_host:
            return self._allocate_host(xl, xb, x_fluid, x_moving, x_boundary, min_fluid,
                                       min_boundary, min_merged, multiplier, min_support)
        fl = self.fns.allocate(xl)
        if fl.max_occupancy < min_fluid:
            fl = self.fns.allocate(xl, extra_capacity=min_fluid - fl.max_occupancy)
        # Rows at full table width give the exact current counts; then add headroom.
        width = max(self.table.shape[1], 1)
        full, _ = self._boundary_rows(xf, xb, width)
        need = int(np.max(np.sum(np.asarray(full) < self.n_boundary, axis=1), initial=0))
        capacity = min(max(int(math.ceil(need * multiplier)) + 2, min_boundary, 1), width)
        rows, overflow = self._boundary_rows(xf, xb, capacity)
        listed = self.n_fluid + self.n_moving
        total = (np.sum(np.asarray(fl.idx)[:self.n_fluid] < listed, axis=1)
                 + np.sum(np.asarray(rows) < self.n_boundary, axis=1))
        k = max(int(math.ceil(int(total.max()) * multiplier)) + 2, min_merged, 1)
        k = min(k, fl.max_occupancy + capacity)
        merged, m_overflow = self._merge(fl.idx, rows, k)
        k_h = self._support_capacity(merged, k, x_fluid, x_moving, x_boundary, multiplier,
                                     min_support)
        return Neighbours(fluid=fl, boundary=rows, merged=merged, boundary_overflow=overflow,
                          merged_overflow=m_overflow, support_overflow=jnp.asarray(False),
                          boundary_capacity=capacity, capacity=k, support_capacity=k_h)

    def _allocate_host(self, xl, xb, x_fluid, x_moving, x_boundary, min_fluid, min_boundary,
                       min_merged, multiplier, min_support) -> Neighbours:
        n_l = self.n_fluid + self.n_moving
        *_, counts = self._host_rows(xl, xb, 1, 1, 1)  # exact counts first, then headroom
        kf = min(max(int(counts[0] * self.fns.capacity_multiplier), min_fluid, 1), max(n_l - 1, 1))
        kb = min(max(int(math.ceil(counts[1] * multiplier)) + 2, min_boundary, 1),
                 max(self.n_boundary, 1))
        k = min(max(int(math.ceil(counts[2] * multiplier)) + 2, min_merged, 1), kf + kb)
        nbrs, _ = self._host_neighbours(xl, xb, kf, kb, k)
        k_h = self._support_capacity(nbrs.merged, k, x_fluid, x_moving, x_boundary, multiplier,
                                     min_support)
        return dataclasses.replace(nbrs, support_capacity=k_h)

    def _support_capacity(self, merged, k, x_fluid, x_moving, x_boundary, multiplier,
                          min_support) -> int:
        """K_H: the most pairs within H of any particle now, with the same headroom as the
        other rows (at most the merged rows' K)."""
        x_all = self._all_positions(jnp.asarray(x_fluid), x_moving, jnp.asarray(x_boundary))
        within = np.asarray(self._support_mask(merged, jnp.asarray(x_fluid), x_all))
        k_h = max(int(math.ceil(int(within.sum(1).max(initial=0)) * multiplier)) + 2,
                  min_support, 1)
        return min(k_h, k)

    def _all_positions(self, x_fluid, x_moving, x_boundary):
        """(N + M_w + M + 1, D) positions in list order, with a far-away dummy last."""
        parts = [x_fluid]
        if self.n_moving:
            parts.append(jnp.asarray(x_moving, x_fluid.dtype))
        parts += [jnp.asarray(x_boundary, x_fluid.dtype),
                  jnp.full((1, x_fluid.shape[1]), 1e30, x_fluid.dtype)]
        return jnp.concatenate(parts)

    def _support_mask(self, rows, x_fluid, x_all):
        d2 = jnp.sum((x_fluid[:, None, :] - x_all[rows]) ** 2, -1)
        return (rows < self.n_total) & (d2 < self.cutoff**2)

    def within_support(self, nbrs: Neighbours, x_fluid, x_boundary, x_moving=None):
        """The merged rows pruned to the pairs closer than H at these positions.

        The merged rows hold every pair within H + skin, so that they stay valid until a
        particle moved skin/2; the SPH sums (about 2 + 2·iterations passes per step) only
        need the pairs within H. Compacting once per step lets the skin be large (rare
        rebuilds) without every pass paying for the skin's extra pairs.

        Returns:
            (rows (N, K_H) indices in list order, padding N + M_w + M; ``nbrs`` with its
            support overflow flag updated).
        """
        x_all = self._all_positions(x_fluid, x_moving, x_boundary)
        keep = self._support_mask(nbrs.merged, x_fluid, x_all)
        rows, overflow = _compact(nbrs.merged, keep, nbrs.support_capacity, self.n_total)
        return rows, dataclasses.replace(nbrs, support_overflow=nbrs.support_overflow | overflow)

    def update(self, nbrs: Neighbours, x_fluid, x_boundary, x_moving=None) -> Neighbours:
        """Inside jit: rebuild both parts once a listed particle moved more than skin/2."""
        if self.on_host:
            return self._update_host(nbrs, x_fluid, x_boundary, x_moving)
        xf = self.shift(x_fluid)
        fl = nbrs.fluid.update(self._listed(x_fluid, x_moving))
        rebuilt = jnp.any(fl.reference_position != nbrs.fluid.reference_position)

        def rebuild(_):
            rows, overflow = self._boundary_rows(xf, self.shift(x_boundary),
                                                 nbrs.boundary_capacity)
            merged, m_overflow = self._merge(fl.idx, rows, nbrs.capacity)
            return rows, overflow, merged, m_overflow

        def keep(_):
            return nbrs.boundary, jnp.asarray(False), nbrs.merged, jnp.asarray(False)

        rows, overflow, merged, m_overflow = lax.cond(rebuilt, rebuild, keep, None)
        return Neighbours(fluid=fl, boundary=rows, merged=merged,
                          boundary_overflow=nbrs.boundary_overflow | overflow,
                          merged_overflow=nbrs.merged_overflow | m_overflow,
                          support_overflow=nbrs.support_overflow,
                          boundary_capacity=nbrs.boundary_capacity, capacity=nbrs.capacity,
                          support_capacity=nbrs.support_capacity)

    def restore(self, reference, capacity, error, x_boundary) -> Neighbours:
        """Re-create the neighbour state a run held, from its ``restart_record(nbrs)``.

        Rebuilding from the positions of the last rebuild with the same capacities gives
        the same rows, pair order included, and the same reference for the next rebuild
        decision: a resumed run then repeats the original bit for bit.

        Args:
            reference: (N + M_w, D) listed positions at the last rebuild, search-box
                coordinates (as stored).
            capacity: (5,) ints: jax-md rows, jax-md cell list (-1: none), wall rows, merged
                rows, per-step rows within H.
            error: jax-md error code at that time (0 unless something overflowed).
            x_boundary: (M, D) static wall samples, m (world coordinates).
        """
        ref = jnp.asarray(reference)
        n_listed = self.n_fluid + self.n_moving
        if ref.shape != (n_listed, len(self.box)):
            raise ValueError(f"neighbour reference has shape {tuple(ref.shape)}, expected "
                             f"({n_listed}, {len(self.box)}): the record belongs to another run")
        kf, cell, kb, k, k_h = (int(c) for c in np.asarray(capacity))
        if self.on_host:
            nbrs, _ = self._host_neighbours(ref, self.shift(jnp.asarray(x_boundary, ref.dtype)),
                                            kf, kb, k, error=int(error), support_capacity=k_h)
            return nbrs
        fl = self.fns.allocate(ref)  # for the cell-list machinery; its rows are replaced
        # A reference at infinity forces the rebuild at ``ref`` with the stored capacities.
        fl = dataclasses.replace(fl, max_occupancy=kf, cell_list_capacity=None if cell < 0 else cell,
                                 idx=jnp.zeros((n_listed, kf), jnp.int32),
                                 reference_position=jnp.full_like(ref, jnp.inf))
        fl = fl.update(ref)
        fl = dataclasses.replace(fl, error=PartitionError(jnp.asarray(error, jnp.uint8)))
        xf = ref[:self.n_fluid]
        rows, overflow = self._boundary_rows(xf, self.shift(jnp.asarray(x_boundary, ref.dtype)), kb)
        merged, m_overflow = self._merge(fl.idx, rows, k)
        return Neighbours(fluid=fl, boundary=rows, merged=merged, boundary_overflow=overflow,
                          merged_overflow=m_overflow, support_overflow=jnp.asarray(False),
                          boundary_capacity=kb, capacity=k, support_capacity=k_h)

    def _update_host(self, nbrs, x_fluid, x_boundary, x_moving):
        # Under vmap (ensembles) the cond becomes a select and every member rebuilds at
        # every step — as jax-md's own update does there (measured: no slower than it).
        fl = nbrs.fluid
        xl = self._listed(x_fluid, x_moving)
        moved = jnp.sum((xl - fl.reference_position) ** 2, -1)
        kf, kb, k = fl.max_occupancy, nbrs.boundary_capacity, nbrs.capacity

        def rebuild(args):
            xl, xb = args
            i32 = jnp.int32
            shapes = (jax.ShapeDtypeStruct(nbrs.boundary.shape, i32),
                      jax.ShapeDtypeStruct(nbrs.merged.shape, i32),
                      jax.ShapeDtypeStruct((3,), i32))
            rows, merged, counts = jax.pure_callback(
                lambda a, b: self._host_rows(a, b, kf, kb, k), shapes, xl, xb,
                vmap_method="sequential")
            error = fl.error.update(PEC.NEIGHBOR_LIST_OVERFLOW, counts[0] > kf)
            return dataclasses.replace(
                nbrs, fluid=dataclasses.replace(fl, reference_position=xl, error=error),
                boundary=rows, merged=merged,
                boundary_overflow=nbrs.boundary_overflow | (counts[1] > kb),
                merged_overflow=nbrs.merged_overflow | (counts[2] > k))

        return lax.cond(jnp.any(moved > (0.5 * self.fns.skin) ** 2), rebuild, lambda _: nbrs,
                        (xl, self.shift(x_boundary)))

    def grow(self, nbrs: Neighbours, x_fluid, x_boundary, overflowed: Neighbours | None = None,
             factor: float = 1.5, x_moving=None) -> Neighbours:
        """A larger list than ``nbrs`` after an overflow (re-run the chunk with it).

        ``overflowed`` is the neighbour state that came out of the failed run: its flags say
        which part (fluid, boundary, merged rows) ran out of room. Without it all grow.
        """
        kf = int(nbrs.fluid.max_occupancy)
        kb = int(nbrs.boundary_capacity)
        if kf >= self.n_fluid + self.n_moving - 1 and kb >= self.table.shape[1] and nbrs.capacity >= kf + kb:
            raise NeighbourOverflowError(
                f"neighbour list already holds every possible neighbour ({kf} fluid, {kb} "
                "boundary per particle): particles have left the domain or the state is corrupt")
        def grow(k, flag):
            return int(k * factor) + 1 if overflowed is None or bool(flag) else k

        f = overflowed if overflowed is not None else nbrs
        return self.allocate(x_fluid, x_boundary,
                             min_fluid=grow(kf, f.fluid.did_buffer_overflow),
                             min_boundary=grow(kb, f.boundary_overflow),
                             min_merged=grow(int(nbrs.capacity), f.merged_overflow),
                             min_support=grow(int(nbrs.support_capacity), f.support_overflow),
                             x_moving=x_moving)


def restart_record(nbrs: Neighbours) -> dict:
    """What ``NeighbourSystem.restore`` needs to re-create ``nbrs`` exactly (numpy arrays).

    ``reference`` (N + M_w, D): the listed positions (search-box coordinates) at the last
    rebuild; ``capacity`` (5,): rows of the jax-md list, its cell list (-1: none), the wall
    rows, the merged rows and the per-step rows within H; ``error``: jax-md's error code.
    """
    fl = nbrs.fluid
    cell = -1 if fl.cell_list_capacity is None else int(fl.cell_list_capacity)
    return {"reference": np.asarray(fl.reference_position),
            "capacity": np.array([int(fl.max_occupancy), cell, int(nbrs.boundary_capacity),
                                  int(nbrs.capacity), int(nbrs.support_capacity)], np.int64),
            "error": np.uint8(np.asarray(fl.error.code))}


def _compact(values, keep, capacity, fill):
    """Move the kept entries of each row of ``values`` (N, C) to the front of (N, capacity)."""
    slot = jnp.cumsum(keep, axis=1) - 1
    overflow = jnp.any(slot[:, -1] >= capacity) if values.shape[1] else jnp.asarray(False)
    rows = jnp.broadcast_to(jnp.arange(values.shape[0])[:, None], values.shape)
    slot = jnp.where(keep, slot, capacity)  # out of range → dropped
    out = jnp.full((values.shape[0], capacity), fill, jnp.int32)
    return out.at[rows, slot].set(values.astype(jnp.int32), mode="drop"), overflow


def make_neighbour_system(x_fluid, x_boundary, cutoff: float, skin: float,
                          capacity_multiplier: float, margin: float | None = None,
                          x_moving=None, origin=None, box=None,
                          backend: str = "auto") -> NeighbourSystem:
    """Create the neighbour machinery for fluid (N, D), static wall (M, D) and moving
    boundary (M_w, D) positions.

    Args:
        x_fluid, x_boundary: initial positions, m; together they set the search box.
        x_moving: samples of moving rigid bodies (or None); they must stay in the box.
        cutoff: interaction radius H, m.
        skin: rebuild threshold, m: pairs up to H + skin are listed; the lists are rebuilt
            once any fluid particle moved more than skin/2.
        capacity_multiplier: headroom for neighbour count growth.
        margin: empty space added around all particles, m (default 2·(H + skin)).
        origin, box: (D,) lower corner and edges of the search box, m, to re-create a
            stored run's box exactly (default: from the particles and ``margin``).
        backend: one of ``NEIGHBOUR_BACKENDS`` for the fluid list ('auto': cKDTree on
            CPUs, jax-md elsewhere).
    """
    x_fluid = np.asarray(x_fluid, float)
    x_boundary = np.asarray(x_boundary, float).reshape(-1, x_fluid.shape[1])
    x_moving = np.zeros((0, x_fluid.shape[1])) if x_moving is None else np.asarray(x_moving, float)
    x_all = np.concatenate([x_fluid, x_moving, x_boundary])
    reach = cutoff + skin
    margin = 2.0 * reach if margin is None else margin
    if (origin is None) != (box is None):
        raise ValueError("give both origin and box of the search box, or neither")
    if origin is None:
        lo = x_all.min(0) - margin
        box = x_all.max(0) + margin - lo
    else:
        lo, box = np.asarray(origin, float), np.asarray(box, float)

    if resolve_backend(backend) == "kdtree":
        fns = TreeListFns(skin=float(skin), capacity_multiplier=float(capacity_multiplier))
    else:
        disp, _ = space.free()
        fns = partition.neighbor_list(disp, jnp.asarray(box), r_cutoff=cutoff, dr_threshold=skin,
                                      capacity_multiplier=capacity_multiplier,
                                      format=partition.Dense)

    # Boundary lookup: every sample within reach of any point of the cell.
    cell = reach
    cells = np.maximum(np.floor(box / cell).astype(int), 1)
    cell_size = float(np.max(box / cells))  # ≥ reach
    ids = np.arange(int(np.prod(cells)))
    grid = np.stack(np.unravel_index(ids, cells, order="F"), -1)  # x fastest, as _cell_of
    centres = (grid + 0.5) * cell_size
    xb = x_boundary - lo
    if len(xb):
        tree = cKDTree(xb)
        half_diag = 0.5 * cell_size * math.sqrt(len(cells))
        lists = tree.query_ball_point(centres, reach + half_diag)
        width = max(max((len(l) for l in lists), default=0), 1)
        table = np.full((len(lists), width), len(xb), np.int32)
        for k, l in enumerate(lists):
            table[k, :len(l)] = np.sort(l)
    else:
        table = np.zeros((len(centres), 1), np.int32)
    return NeighbourSystem(fns=fns, origin=lo, box=box, n_fluid=len(x_fluid),
                           n_boundary=len(xb), cell_size=cell_size, cells=cells, table=table,
                           reach=reach, n_moving=len(x_moving), cutoff=float(cutoff))
