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
from scipy.spatial import cKDTree

from ._pytree import pytree_dataclass, static_field
from .errors import NeighbourOverflowError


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
        boundary_capacity: K_b (static); capacity: K (static).
    """

    fluid: object
    boundary: jax.Array
    merged: jax.Array
    boundary_overflow: jax.Array
    merged_overflow: jax.Array
    boundary_capacity: int = static_field()
    capacity: int = static_field()

    @property
    def did_buffer_overflow(self):
        return self.fluid.did_buffer_overflow | self.boundary_overflow | self.merged_overflow

    @property
    def reference_position(self):
        return self.fluid.reference_position

    @property
    def max_occupancy(self) -> int:
        """Neighbour slots per fluid particle in the merged rows (K)."""
        return int(self.capacity)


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
                 min_merged: int = 0, multiplier: float = 1.5, x_moving=None) -> Neighbours:
        """Allocate for fluid (N, D), walls (M, D) and moving samples (M_w, D) positions,
        with at least the given row capacities."""
        xf = self.shift(jnp.asarray(x_fluid))
        xb = self.shift(jnp.asarray(x_boundary, xf.dtype))
        xl = self._listed(x_fluid, x_moving)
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
        return Neighbours(fluid=fl, boundary=rows, merged=merged, boundary_overflow=overflow,
                          merged_overflow=m_overflow, boundary_capacity=capacity, capacity=k)

    def update(self, nbrs: Neighbours, x_fluid, x_boundary, x_moving=None) -> Neighbours:
        """Inside jit: rebuild both parts once a listed particle moved more than skin/2."""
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
                          boundary_capacity=nbrs.boundary_capacity, capacity=nbrs.capacity)

    def restore(self, reference, capacity, error, x_boundary) -> Neighbours:
        """Re-create the neighbour state a run held, from its ``restart_record(nbrs)``.

        Rebuilding from the positions of the last rebuild with the same capacities gives
        the same rows, pair order included, and the same reference for the next rebuild
        decision: a resumed run then repeats the original bit for bit.

        Args:
            reference: (N + M_w, D) listed positions at the last rebuild, search-box
                coordinates (as stored).
            capacity: (4,) ints: jax-md rows, jax-md cell list (-1: none), wall rows, merged.
            error: jax-md error code at that time (0 unless something overflowed).
            x_boundary: (M, D) static wall samples, m (world coordinates).
        """
        from jax_md.partition import PartitionError

        ref = jnp.asarray(reference)
        n_listed = self.n_fluid + self.n_moving
        if ref.shape != (n_listed, len(self.box)):
            raise ValueError(f"neighbour reference has shape {tuple(ref.shape)}, expected "
                             f"({n_listed}, {len(self.box)}): the record belongs to another run")
        kf, cell, kb, k = (int(c) for c in np.asarray(capacity))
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
                          merged_overflow=m_overflow, boundary_capacity=kb, capacity=k)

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
                             x_moving=x_moving)


def restart_record(nbrs: Neighbours) -> dict:
    """What ``NeighbourSystem.restore`` needs to re-create ``nbrs`` exactly (numpy arrays).

    ``reference`` (N + M_w, D): the listed positions (search-box coordinates) at the last
    rebuild; ``capacity`` (4,): rows of the jax-md list, its cell list (-1: none), the wall
    rows and the merged rows; ``error``: jax-md's error code.
    """
    fl = nbrs.fluid
    cell = -1 if fl.cell_list_capacity is None else int(fl.cell_list_capacity)
    return {"reference": np.asarray(fl.reference_position),
            "capacity": np.array([int(fl.max_occupancy), cell, int(nbrs.boundary_capacity),
                                  int(nbrs.capacity)], np.int64),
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
                          x_moving=None, origin=None, box=None) -> NeighbourSystem:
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
                           reach=reach, n_moving=len(x_moving))


@pytree_dataclass
class Pairs:
    """Neighbour table of the fluid particles for one configuration (K = row capacity).

    The pressure loop touches only the fields below ``m_grad_w``; they are precomputed
    once per step so each iteration is a gather plus a contraction (``einsum`` lowers to
    a fast batched dot on CPU, unlike a fused multiply-and-reduce).

    Attributes:
        j: (N, K) neighbour index into fluid+boundary arrays; padding → dummy row N + M.
        jf: (N, K) neighbour index into fluid arrays, or N for boundary/padding (zero row).
        fluid_j: (N, K) True if the neighbour is a fluid particle.
        x_ij: (N, K, D) x_i − x_j, m.
        r: (N, K) |x_ij|, m.
        w: (N, K) W(r_ij), 0 for padding, 1/m^D.
        grad_w: (N, K, D) ∇_i W_ij, 0 for padding, 1/m^(D+1).
        m_j: (N, K) neighbour 'mass' (m for fluid, Ψ_b for boundary), kg (kg/m in 2D).
        m_grad_w: (N, K, D) m_j ∇_i W_ij.
        m_grad_w_fluid: (N, K, D) the same with boundary neighbours zeroed.
        grad_sum: (N, D) Σ_j m_j ∇W_ij over all neighbours.
        grad_sum_boundary: (N, D) Σ_b Ψ_b ∇W_ib over boundary neighbours.
    """

    j: jax.Array
    jf: jax.Array
    fluid_j: jax.Array
    x_ij: jax.Array
    r: jax.Array
    w: jax.Array
    grad_w: jax.Array
    m_j: jax.Array
    m_grad_w: jax.Array
    m_grad_w_fluid: jax.Array
    grad_sum: jax.Array
    grad_sum_boundary: jax.Array


def build_pairs(nbrs: Neighbours, x_fluid, x_boundary, weight_all, kernel, h, dim) -> Pairs:
    """Evaluate kernel values and gradients for every listed (fluid, neighbour) pair.

    Args:
        nbrs: ``Neighbours`` (the merged rows are used).
        x_fluid: (N, D) positions, m.
        x_boundary: (M_w + M, D) boundary positions in list order: moving samples, then walls.
        weight_all: (N + M + 1,) per-particle 'mass' (see ``physics.sender_weights``).
    """
    from .kernels import safe_norm

    n_fluid = x_fluid.shape[0]
    n_total = n_fluid + x_boundary.shape[0]
    j = nbrs.merged
    valid = j < n_total
    fluid_j = j < n_fluid
    x_all = jnp.concatenate([x_fluid, x_boundary, jnp.zeros((1, dim), x_fluid.dtype)])
    x_ij = x_fluid[:, None, :] - x_all[j]
    r = safe_norm(x_ij)
    w = jnp.where(valid, kernel.value(r, h, dim), 0.0)
    grad_w = jnp.where(valid[..., None], kernel.gradient(x_ij, h, dim, r=r), 0.0)
    m_j = weight_all[j]
    m_grad_w = m_j[..., None] * grad_w
    m_grad_w_fluid = jnp.where(fluid_j[..., None], m_grad_w, 0.0)
    return Pairs(
        j=j, jf=jnp.where(fluid_j, j, n_fluid), fluid_j=fluid_j, x_ij=x_ij, r=r,
        w=w, grad_w=grad_w, m_j=m_j, m_grad_w=m_grad_w, m_grad_w_fluid=m_grad_w_fluid,
        grad_sum=jnp.sum(m_grad_w, axis=1),
        grad_sum_boundary=jnp.sum(m_grad_w - m_grad_w_fluid, axis=1),
    )
