"""The 'jax-md' backend: everything on the device, jax-md's dense cell list for the listed
particles and a static cell table for the walls.

* Listed particles (fluid, then moving samples) go into one jax-md *dense* neighbour list
  (row i holds the neighbours of particle i) on a non-periodic box (``space.free()``),
  rebuilt inside jit once a particle moved more than half the skin. The moving samples'
  rows are computed but unused; their motion also triggers rebuilds.
* Walls: jax-md has no bipartite (fluid × wall) list, so a ``rows.WallTable`` computed
  once outside jit gives each fluid particle its cell's candidate samples; at a rebuild it
  keeps those within H + skin.
* The two are merged into one row per fluid particle (``rows.merge``).
* Periodic axes: jax-md's list runs on ``space.periodic(box)`` (every axis periodic to
  jax-md; the open axes' search box has 2·(H + skin) of empty margin on each side of the
  particles, so no image across an open axis comes within reach), the positions folded
  into the period; the wall table's candidates and distances take the images too.

jax-md reports its own overflows in a ``PartitionError`` code; each update copies them
into jaxsph's ``Overflow`` flags, which are what the drivers read.
"""
from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import jax.numpy as jnp
import numpy as np
from jax import lax
from jax_md import partition, space
from jax_md.partition import PartitionError
from jax_md.partition import PartitionErrorCode as PEC

from ..core.periodic import wrap_device
from .rows import WallTable, merge
from .system import Capacities, NeighbourSystem, Neighbours, Overflow


def _flags_of(fl) -> Overflow:
    """jax-md's error code of ``fl`` as ``Overflow`` flags (walls, merged, support: False)."""
    code = fl.error.code
    no = jnp.asarray(False)
    return Overflow(listed=(code & PEC.NEIGHBOR_LIST_OVERFLOW) != 0,
                    cell_list=(code & (PEC.CELL_LIST_OVERFLOW | PEC.CELL_SIZE_TOO_SMALL
                                       | PEC.MALFORMED_BOX)) != 0,
                    walls=no, merged=no, support=no)


@dataclasses.dataclass(frozen=True, eq=False)
class JaxMDSystem(NeighbourSystem):
    """jax-md cell-list neighbour search (see the module doc and ``NeighbourSystem``).

    Attributes:
        fns: jax-md ``NeighborListFns`` of the listed particles (allocate outside jit,
            update inside).
        wall_table: the static wall lookup (``rows.WallTable``).
    """

    fns: object
    wall_table: WallTable

    name: ClassVar[str] = "jax-md"

    @classmethod
    def create(cls, x_boundary_shifted, **settings) -> "JaxMDSystem":
        periodic = any(settings["periodic"])
        disp, _ = (space.periodic(jnp.asarray(settings["box"])) if periodic else space.free())
        fns = partition.neighbor_list(disp, jnp.asarray(settings["box"]),
                                      r_cutoff=settings["cutoff"],
                                      dr_threshold=settings["skin"],
                                      capacity_multiplier=settings["capacity_multiplier"],
                                      format=partition.Dense)
        period = (tuple(float(b) if p else 0.0 for p, b in zip(settings["periodic"],
                                                               settings["box"]))
                  if periodic else None)
        table = WallTable.build(x_boundary_shifted, settings["box"], settings["reach"],
                                period=period)
        return cls(fns=fns, wall_table=table, **settings)

    def shift(self, x):
        """World → search-box coordinates, folded into the period along periodic axes
        (jax-md's periodic cell list wants [0, box))."""
        return wrap_device(super().shift(x), self.period)

    def _merge(self, listed_idx, wall_rows, capacity: int):
        return merge(listed_idx, wall_rows, self.n_fluid, self.n_moving, self.n_boundary,
                     capacity)

    def _wrap(self, fl, walls, merged, overflow: Overflow, caps: Capacities) -> Neighbours:
        # The reference lives in ``Neighbours`` only (one copy, the same for every backend);
        # ``update`` hands it back to jax-md for its rebuild test.
        return Neighbours(reference_position=fl.reference_position, walls=walls, merged=merged,
                          overflow=overflow, capacities=caps,
                          listed=dataclasses.replace(fl, reference_position=None))

    def _exact(self, xl, listed: int, cell_list: int):
        """A jax-md list at listed positions ``xl`` (search-box coordinates) with exactly
        these capacities (cell_list -1: none)."""
        fl = self.fns.allocate(xl)  # for the cell-list machinery; its rows are replaced
        # A reference at infinity forces the rebuild at ``xl`` with the given capacities.
        fl = dataclasses.replace(fl, max_occupancy=listed,
                                 cell_list_capacity=None if cell_list < 0 else cell_list,
                                 idx=jnp.zeros((xl.shape[0], listed), jnp.int32),
                                 reference_position=jnp.full_like(xl, jnp.inf))
        return fl.update(xl)

    def allocate(self, x_fluid, x_boundary, *, x_moving=None, minimum: Capacities | None = None,
                 multiplier: float = 1.5) -> Neighbours:
        minimum = Capacities.zero() if minimum is None else minimum
        xf = self.shift(jnp.asarray(x_fluid))
        xb = self.shift(jnp.asarray(x_boundary, xf.dtype))
        xl = self.listed_positions(x_fluid, x_moving)
        fl = self.fns.allocate(xl)
        if fl.max_occupancy < minimum.listed:
            # jax-md adds the extra capacity to its cell list too.
            fl = self.fns.allocate(xl, extra_capacity=minimum.listed - fl.max_occupancy)
        if fl.cell_list_capacity is not None and fl.cell_list_capacity < minimum.cell_list:
            fl = self._exact(xl, fl.max_occupancy, minimum.cell_list)
        # Rows at full table width give the exact current counts; then add headroom.
        width = self.wall_table.width
        full, _ = self.wall_table.rows(xf, xb, width)
        need = int(np.max(np.sum(np.asarray(full) < self.n_boundary, axis=1), initial=0))
        kb = min(max(int(math.ceil(need * multiplier)) + 2, minimum.walls, 1), width)
        rows, w_overflow = self.wall_table.rows(xf, xb, kb)
        total = (np.sum(np.asarray(fl.idx)[:self.n_fluid] < self.n_listed, axis=1)
                 + np.sum(np.asarray(rows) < self.n_boundary, axis=1))
        k = max(int(math.ceil(int(total.max()) * multiplier)) + 2, minimum.merged, 1)
        k = min(k, fl.max_occupancy + kb)
        merged, m_overflow = self._merge(fl.idx, rows, k)
        k_h = self.support_capacity(merged, k, x_fluid, x_moving, x_boundary, multiplier,
                                    minimum.support)
        caps = Capacities(listed=int(fl.max_occupancy),
                          cell_list=-1 if fl.cell_list_capacity is None
                          else int(fl.cell_list_capacity),
                          walls=kb, merged=k, support=k_h)
        flags = dataclasses.replace(_flags_of(fl), walls=w_overflow, merged=m_overflow)
        return self._wrap(fl, rows, merged, flags, caps)

    def update(self, nbrs: Neighbours, x_fluid, x_boundary, x_moving=None) -> Neighbours:
        xf = self.shift(x_fluid)
        caps = nbrs.capacities
        fl = dataclasses.replace(nbrs.listed, reference_position=nbrs.reference_position)
        fl = fl.update(self.listed_positions(x_fluid, x_moving))
        rebuilt = jnp.any(fl.reference_position != nbrs.reference_position)

        def rebuild(_):
            rows, overflow = self.wall_table.rows(xf, self.shift(x_boundary), caps.walls)
            merged, m_overflow = self._merge(fl.idx, rows, caps.merged)
            return rows, overflow, merged, m_overflow

        def keep(_):
            return nbrs.walls, jnp.asarray(False), nbrs.merged, jnp.asarray(False)

        rows, overflow, merged, m_overflow = lax.cond(rebuilt, rebuild, keep, None)
        found = dataclasses.replace(_flags_of(fl), walls=overflow, merged=m_overflow)
        return self._wrap(fl, rows, merged, nbrs.overflow | found, caps)

    def restore(self, reference, capacity, error, x_boundary) -> Neighbours:
        ref, caps, flags = self._read_record(reference, capacity, error)
        fl = self._exact(ref, caps.listed, caps.cell_list)
        # jax-md's own code as stored (its bits 0-1 are the listed and cell-list flags).
        fl = dataclasses.replace(fl, error=PartitionError(jnp.asarray(
            np.uint8(error) & np.uint8(0b1111), jnp.uint8)))
        rows, w_overflow = self.wall_table.rows(ref[:self.n_fluid],
                                                self.shift(jnp.asarray(x_boundary, ref.dtype)),
                                                caps.walls)
        merged, m_overflow = self._merge(fl.idx, rows, caps.merged)
        found = Overflow(listed=jnp.asarray(False), cell_list=jnp.asarray(False),
                         walls=w_overflow, merged=m_overflow, support=jnp.asarray(False))
        return self._wrap(fl, rows, merged, flags | found, caps)
