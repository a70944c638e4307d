"""The neighbour protocol: what every backend does, the state it carries, and the regrow rule.

Particle order everywhere: [fluid (N) | moving samples (M_w) | static walls (M)]. The
*listed* particles are fluid + moving samples: they move, so a backend searches them
again at every rebuild. The walls never move: backends may precompute them.

A backend is a ``NeighbourSystem`` subclass in a module of its own (``numba_cells``,
``jax_cells``, ``kdtree``, ``jaxmd``) and one line in ``BACKENDS``. It implements three
methods, with these contracts:

* ``allocate(x_fluid, x_boundary, x_moving=…, minimum=…)`` — outside jit: a ``Neighbours``
  sized for these positions with headroom, at least ``minimum`` (``Capacities``).
* ``update(nbrs, x_fluid, x_boundary, x_moving)`` — inside jit: the same capacities, rows
  rebuilt once a listed particle moved more than skin/2 since ``nbrs.reference_position``
  (then the new reference is the current listed positions); overflows are OR-ed into
  ``nbrs.overflow``, never hidden.
* ``restore(reference, capacity, error, x_boundary)`` — outside jit: the list a run held,
  from its ``restart_record``: rebuilt at ``reference`` with those capacities, it gives the
  same rows in the same order, so a resumed run repeats the original bit for bit.

The base class gives the rest: ``within_support`` (the per-step rows within H), ``grow``,
``restart_record``. Overflow is checked between jitted runs and handled by one rule,
``run_with_regrow``: grow the list and re-run from the saved start state, never dropping a
pair and never mutating the caller's objects.
"""
from __future__ import annotations

import abc
import dataclasses
import importlib
import math
import weakref
from typing import Callable, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.periodic import check_period, check_periodic, minimum_image, period_of
from ..core.pytree import pytree_dataclass, static_field
from ..core.rigid import moving_positions
from ..errors import NeighbourOverflowError
from .rows import compact

#: How often one run may grow its list before ``run_with_regrow`` gives up.
MAX_REALLOCATIONS = 6


@dataclasses.dataclass(frozen=True)
class Capacities:
    """Row lengths of a neighbour list (static: a change compiles a new program).

    Attributes:
        listed: K_f, neighbours per listed particle in the backend's own search (the
            kdtree backend only counts them; jax-md holds (N + M_w, K_f) rows).
        cell_list: slots per cell of the backend's cell list; -1: none.
        walls: K_b, wall samples per fluid particle.
        merged: K, listed + wall neighbours per fluid particle within H + skin.
        support: K_H, neighbours per fluid particle within H (``within_support``).
    """

    listed: int
    cell_list: int
    walls: int
    merged: int
    support: int

    #: Order of the fields in the (5,) int64 restart record (``to_array``); fixed, since
    #: trajectory files store it.
    ORDER: ClassVar[tuple] = ("listed", "cell_list", "walls", "merged", "support")

    def to_array(self) -> np.ndarray:
        """(5,) int64 in ``ORDER``: the layout of the trajectory file's restart record."""
        return np.array([getattr(self, k) for k in self.ORDER], np.int64)

    @classmethod
    def from_array(cls, values) -> "Capacities":
        """Inverse of ``to_array`` (also reads records written before this class existed)."""
        values = np.asarray(values)
        if values.shape != (5,):
            raise ValueError(f"a capacity record has 5 entries {cls.ORDER}, got shape "
                             f"{values.shape}")
        return cls(*(int(v) for v in values))

    @classmethod
    def zero(cls) -> "Capacities":
        """No minimum at all (``allocate``'s default)."""
        return cls(listed=0, cell_list=-1, walls=0, merged=0, support=0)


#: The restart record's uint8 ``error``: the bit each set flag writes, and the bits that
#: read back as that flag. Bits 0–1 are those jax-md's ``PartitionErrorCode`` uses for the
#: same failures, so records from when the code was jax-md's own read back the same (its
#: bits 2–3, cell size and box, count as a cell-list failure).
_WRITE_BITS = {"listed": 1 << 0, "cell_list": 1 << 1, "walls": 1 << 4, "merged": 1 << 5,
               "support": 1 << 6}
_READ_BITS = {**_WRITE_BITS, "cell_list": 0b1110}


@pytree_dataclass
class Overflow:
    """jaxsph's own overflow flags, one per part of the list (a pytree of bool arrays).

    True once that part needed more room than its capacity at some rebuild (the rows
    are then incomplete: results are invalid). Flags only ever turn on; combine two
    sets with ``a | b``. Leaves are () bools, or (B,) for an ensemble's members.

    Attributes:
        listed: the backend's listed rows (K_f) ran out of room.
        cell_list: the backend's cell list (slots per cell) ran out of room.
        walls: the wall rows (K_b).
        merged: the merged rows (K).
        support: the per-step rows within H (K_H).
    """

    listed: jax.Array
    cell_list: jax.Array
    walls: jax.Array
    merged: jax.Array
    support: jax.Array

    @classmethod
    def none(cls) -> "Overflow":
        f = jnp.asarray(False)
        return cls(f, f, f, f, f)

    @classmethod
    def every(cls) -> "Overflow":
        """Every flag set (host bools): what ``grow`` assumes without flags."""
        return cls(True, True, True, True, True)

    def flags(self) -> tuple:
        return tuple(getattr(self, k) for k in Capacities.ORDER)

    def __or__(self, other: "Overflow") -> "Overflow":
        return Overflow(*(a | b for a, b in zip(self.flags(), other.flags())))

    def any(self):
        """One bool (array): did any part overflow."""
        a, b, c, d, e = self.flags()
        return a | b | c | d | e

    def host(self) -> "Overflow":
        """The flags as Python bools, each OR-ed over any leading (ensemble) axes."""
        return Overflow(*(bool(np.any(np.asarray(f))) for f in self.flags()))

    def to_code(self) -> np.uint8:
        """The restart record's uint8 code (host)."""
        flags = self.host().flags()
        return np.uint8(sum(_WRITE_BITS[k] for k, f in zip(Capacities.ORDER, flags) if f))

    @classmethod
    def from_code(cls, code) -> "Overflow":
        """Flags from a restart record's ``error`` (uint8)."""
        code = int(np.asarray(code))
        return cls(*(jnp.asarray(bool(code & _READ_BITS[k])) for k in Capacities.ORDER))


@pytree_dataclass
class Neighbours:
    """Neighbour state carried through the simulation (a pytree).

    Attributes:
        reference_position: (N + M_w, D) listed positions at the last rebuild, search-box
            coordinates, m; the next rebuild comes once one moved more than skin/2.
        walls: (N, K_b) int32 wall samples within H + skin per fluid particle, padding M.
        merged: (N, K) int32 listed and wall neighbours within H + skin of each fluid
            particle, in particle order [fluid | moving | walls], padding N + M_w + M.
            Every SPH sum runs over these rows (pruned per step by ``within_support``),
            so a particle with few wall neighbours carries no K_b padding.
        overflow: ``Overflow`` flags of every part.
        capacities: ``Capacities`` (static).
        listed: the backend's own state of the listed search, or None (the jax-md
            backend's ``NeighborList``, its reference kept here instead).
    """

    reference_position: jax.Array
    walls: jax.Array
    merged: jax.Array
    overflow: Overflow
    capacities: Capacities = static_field()
    listed: object = None

    @property
    def did_buffer_overflow(self):
        """Scalar bool (array): some part of the list overflowed."""
        return self.overflow.any()

    @property
    def max_occupancy(self) -> int:
        """Neighbour slots per fluid particle in the merged rows (K)."""
        return int(self.capacities.merged)


@dataclasses.dataclass(frozen=True, eq=False)
class NeighbourSystem(abc.ABC):
    """Builds, updates and grows ``Neighbours`` for one particle set (see the module doc).

    Hashed by identity: a system is a static argument of compiled rollouts;
    ``make_neighbour_system`` returns the same object for the same inputs.

    Attributes:
        origin: (D,) lower corner of the search box in world coordinates, m.
        box: (D,) edge lengths of the search box, m; every particle must stay inside.
        n_fluid, n_moving, n_boundary: N fluid particles, M_w moving samples (a wheel),
            M static wall samples.
        cutoff: H, m: the per-step rows keep pairs closer than this.
        skin: m: pairs up to H + skin are listed; rebuild once a listed particle moved
            more than skin/2.
        reach: H + skin, m.
        capacity_multiplier: headroom of freshly allocated rows over the current counts.
        periodic: (D,) bools, True along the periodic axes: there the box is the period
            [origin, origin + box), the search finds the pairs across it (images) and every
            displacement it measures is the minimum image (``core.periodic``).
    """

    origin: np.ndarray
    box: np.ndarray
    n_fluid: int
    n_moving: int
    n_boundary: int
    cutoff: float
    skin: float
    reach: float
    capacity_multiplier: float
    periodic: tuple

    #: The registry name of the backend.
    name: ClassVar[str] = ""

    @classmethod
    def create(cls, x_boundary_shifted, **settings) -> "NeighbourSystem":
        """Build the system from the common ``settings`` (the fields above) and the walls
        (M, D) in search-box coordinates. Backends that precompute something from the
        walls override this; ``make_neighbour_system`` calls it."""
        return cls(**settings)

    # ---------------------------------------------------------------- the backend's part
    @abc.abstractmethod
    def allocate(self, x_fluid, x_boundary, *, x_moving=None, minimum: Capacities | None = None,
                 multiplier: float = 1.5) -> Neighbours:
        """Outside jit: a list for fluid (N, D), wall (M, D) and moving (M_w, D) positions
        (world coordinates, m), with rows ``multiplier`` × (+2) the current counts and at
        least ``minimum``."""

    @abc.abstractmethod
    def update(self, nbrs: Neighbours, x_fluid, x_boundary, x_moving=None) -> Neighbours:
        """Inside jit: rebuild once a listed particle moved more than skin/2 (positions in
        world coordinates, m; shapes as ``allocate``)."""

    @abc.abstractmethod
    def restore(self, reference, capacity, error, x_boundary) -> Neighbours:
        """Re-create the list a run held from its ``restart_record``.

        Args:
            reference: (N + M_w, D) listed positions at the last rebuild, search-box
                coordinates (as stored).
            capacity: ``Capacities``, or its (5,) int array (``Capacities.to_array``).
            error: uint8 overflow code (``Overflow.to_code``; 0 unless something overflowed).
            x_boundary: (M, D) static wall samples, m (world coordinates).
        """

    # ---------------------------------------------------------------- shared by all
    @property
    def n_listed(self) -> int:
        return self.n_fluid + self.n_moving

    @property
    def period(self) -> tuple | None:
        """The static period (``core.periodic``): L_a = box_a along the periodic axes, 0
        elsewhere; None without a periodic axis."""
        return period_of(self.periodic, self.box)

    def moved2(self, xl, reference):
        """(P,) squared displacements of the listed particles since ``reference`` (the
        minimum image along periodic axes: a particle wrapped across the period has not
        moved by L), m²."""
        return jnp.sum(minimum_image(xl - reference, self.period) ** 2, -1)

    @property
    def n_total(self) -> int:
        """N + M_w + M: also the padding index of the merged rows."""
        return self.n_fluid + self.n_moving + self.n_boundary

    def shift(self, x):
        """World → search-box coordinates (the box starts at 0), m."""
        return x - jnp.asarray(self.origin, x.dtype)

    def listed_positions(self, x_fluid, x_moving):
        """(N + M_w, D) search-box positions of the listed particles: fluid, then moving
        samples. ``x_moving`` None and (0, D) both mean "no moving samples"."""
        xf = self.shift(jnp.asarray(x_fluid))
        n_given = 0 if x_moving is None else int(np.shape(x_moving)[0])
        if not self.n_moving:
            if n_given:
                raise ValueError("this neighbour system has no moving samples: leave x_moving out")
            return xf
        if n_given != self.n_moving:
            got = None if x_moving is None else tuple(np.shape(x_moving))
            raise ValueError(f"x_moving must hold the {self.n_moving} wheel samples' positions "
                             f"(got {got}): pass rigid.moving_positions(state)")
        return jnp.concatenate([xf, self.shift(jnp.asarray(x_moving, xf.dtype))])

    def all_positions(self, x_fluid, x_moving, x_boundary):
        """(N + M_w + M + 1, D) world positions in particle order, a far-away dummy last
        (what the padding index N + M_w + M points to). numpy in (``x_fluid``), numpy out."""
        xp = np if isinstance(x_fluid, np.ndarray) else jnp
        parts = [x_fluid]
        if self.n_moving:
            parts.append(xp.asarray(x_moving, x_fluid.dtype))
        parts += [xp.asarray(x_boundary, x_fluid.dtype),
                  xp.full((1, x_fluid.shape[1]), 1e30, x_fluid.dtype)]
        return xp.concatenate(parts)

    def _support_mask(self, rows, x_fluid, x_all):
        """(N, K) True where row entry is a particle within H; numpy or jax, as given."""
        if isinstance(x_fluid, np.ndarray):
            with np.errstate(over="ignore"):  # the far-away dummy squares to inf
                d2 = np.sum(minimum_image(x_fluid[:, None, :] - x_all[rows], self.period) ** 2,
                            -1)
        else:
            # One axis at a time: (N, K) gathers and sums, not an (N, K, D) array reduced over
            # its last, 2- or 3-long axis, which XLA's CPU backend does 1.5× slower (sph-3d).
            d2 = 0.0
            for a in range(x_fluid.shape[1]):
                d = x_fluid[:, a:a + 1] - x_all[:, a][rows]
                if self.period is not None and self.period[a] > 0:
                    d = d - self.period[a] * jnp.round(d / self.period[a])
                d2 = d2 + d * d
        return (rows < self.n_total) & (d2 < self.cutoff**2)

    def within_support(self, nbrs: Neighbours, x_fluid, x_boundary, x_moving=None):
        """The merged rows pruned to the pairs closer than H at these positions.

        The merged rows hold every pair within H + skin, so that they stay valid until a
        particle moved skin/2; the SPH sums (about 2 + 2·iterations passes per step) only
        need the pairs within H. Compacting once per step lets the skin be large (rare
        rebuilds) without every pass paying for the skin's extra pairs.

        With skin 0 the list is rebuilt whenever a particle moved, so the merged rows
        already hold just the pairs within H at these positions: they are returned as they
        are (no pruning pass; K_H = K). A pair that the search's rounding keeps at r ≈ H
        adds nothing: the kernel and its gradient vanish for r ≥ H.

        Args:
            nbrs: the list (after ``update``).
            x_fluid (N, D), x_boundary (M, D), x_moving (M_w, D) or None: world positions, m.

        Returns:
            (rows (N, K_H) int32 in particle order, padding N + M_w + M; ``nbrs`` with its
            ``overflow.support`` flag updated).
        """
        if self.skin == 0:
            return nbrs.merged, nbrs
        x_all = self.all_positions(x_fluid, x_moving, x_boundary)
        keep = self._support_mask(nbrs.merged, x_fluid, x_all)
        rows, overflow = compact(nbrs.merged, keep, nbrs.capacities.support, self.n_total)
        flags = dataclasses.replace(nbrs.overflow, support=nbrs.overflow.support | overflow)
        return rows, dataclasses.replace(nbrs, overflow=flags)

    def support_capacity(self, merged, k: int, x_fluid, x_moving, x_boundary,
                         multiplier: float, minimum: int) -> int:
        """K_H for new merged rows (N, K): the most pairs within H of any particle now,
        with the same headroom as the other rows, at least ``minimum``, at most K (K itself
        with skin 0: ``within_support`` then hands over the merged rows)."""
        if self.skin == 0:
            return k
        # On the host in numpy: an allocation happens outside jit, and the same mask as
        # eager jnp ops would compile a dozen small XLA programs for every new particle count
        xf = np.asarray(x_fluid)
        x_all = self.all_positions(xf, x_moving, x_boundary)
        within = self._support_mask(np.asarray(merged), xf, x_all)
        k_h = max(int(math.ceil(int(within.sum(1).max(initial=0)) * multiplier)) + 2,
                  minimum, 1)
        return min(k_h, k)

    def with_support_capacity(self, nbrs: Neighbours, x_fluid, x_moving, x_boundary,
                              multiplier: float, minimum: int) -> Neighbours:
        """A freshly built ``nbrs`` with its K_H set by ``support_capacity`` (allocate's
        last step in every backend)."""
        k_h = self.support_capacity(nbrs.merged, nbrs.capacities.merged, x_fluid, x_moving,
                                    x_boundary, multiplier, minimum)
        return dataclasses.replace(nbrs, capacities=dataclasses.replace(nbrs.capacities,
                                                                        support=k_h))

    def row_capacities(self, counts, minimum: Capacities, multiplier: float,
                       most_walls: int | None = None) -> tuple:
        """(K_f, K_b, K) for new rows from the exact largest counts now.

        The one headroom rule of every backend: the listed rows take the system's
        ``capacity_multiplier`` (as jax-md's own rows do), the wall and merged rows
        ``multiplier`` × count + 2; each at least its ``minimum``, at most what can exist
        (K_f ≤ N + M_w − 1, K_b ≤ ``most_walls`` (default M), K ≤ K_f + K_b).

        Args:
            counts: (listed, walls, merged) largest neighbour counts of any particle.
            minimum: ``Capacities`` the result must reach (e.g. a grown list's).
            multiplier: headroom of the wall and merged rows.
            most_walls: the largest possible wall count (default M).
        """
        c_listed, c_walls, c_merged = (int(c) for c in counts)
        kf = min(max(int(c_listed * self.capacity_multiplier), minimum.listed, 1),
                 max(self.n_listed - 1, 1))
        most_walls = max(self.n_boundary if most_walls is None else most_walls, 1)
        kb = min(max(int(math.ceil(c_walls * multiplier)) + 2, minimum.walls, 1), most_walls)
        k = min(max(int(math.ceil(c_merged * multiplier)) + 2, minimum.merged, 1), kf + kb)
        return kf, kb, k

    def grow(self, nbrs: Neighbours, x_fluid, x_boundary, overflow: Overflow | None = None,
             factor: float = 1.5, x_moving=None) -> Neighbours:
        """A larger list than ``nbrs`` for re-running from these (start) positions, m.

        ``overflow`` (the flags that came out of the failed run; default: all set) says
        which parts grow, each to ``factor`` × its capacity + 1; the others keep at least
        their capacity. A cell-list overflow grows the listed rows too (jax-md sizes its
        cell list with the same extra capacity).

        Raises:
            NeighbourOverflowError: no part that overflowed can grow (it already holds
                every possible neighbour: particles left the domain or the state is corrupt).
        """
        flags = Overflow.every() if overflow is None else overflow.host()
        old = nbrs.capacities

        def more(k: int, flag: bool) -> int:
            return int(k * factor) + 1 if flag else k

        want = Capacities(
            listed=more(old.listed, flags.listed or flags.cell_list),
            cell_list=old.cell_list if old.cell_list < 0 else more(old.cell_list,
                                                                   flags.cell_list),
            walls=more(old.walls, flags.walls), merged=more(old.merged, flags.merged),
            support=more(old.support, flags.support))
        grown = self.allocate(x_fluid, x_boundary, x_moving=x_moving, minimum=want)
        parts = [name for name, flag in zip(Capacities.ORDER, flags.flags()) if flag]
        if flags.cell_list:
            parts.append("listed")
        new = grown.capacities
        if not any(getattr(new, p) > getattr(old, p) for p in parts):
            raise NeighbourOverflowError(
                f"neighbour list already holds every possible neighbour ({old}) but "
                f"{', '.join(parts)} overflowed: particles have left the domain or the state "
                "is corrupt")
        return grown

    def restart_record(self, nbrs: Neighbours) -> dict:
        """See the module function ``restart_record``."""
        return restart_record(nbrs)

    def _read_record(self, reference, capacity, error):
        """Checked (reference array, ``Capacities``, ``Overflow``) of a restart record."""
        ref = jnp.asarray(reference)
        if ref.shape != (self.n_listed, len(self.box)):
            raise ValueError(f"neighbour reference has shape {tuple(ref.shape)}, expected "
                             f"({self.n_listed}, {len(self.box)}): the record belongs to "
                             "another run")
        caps = capacity if isinstance(capacity, Capacities) else Capacities.from_array(capacity)
        return ref, caps, Overflow.from_code(error)


def restart_record(nbrs: Neighbours) -> dict:
    """What ``NeighbourSystem.restore`` needs to re-create ``nbrs`` exactly (numpy arrays).

    ``reference`` (N + M_w, D): the listed positions (search-box coordinates) at the last
    rebuild; ``capacity`` (5,) int64: ``Capacities.to_array``; ``error`` uint8:
    ``Overflow.to_code``.
    """
    return {"reference": np.asarray(nbrs.reference_position),
            "capacity": nbrs.capacities.to_array(),
            "error": nbrs.overflow.to_code()}


# -------------------------------------------------------------------- the one regrow rule
class Regrown(NamedTuple):
    """What ``run_with_regrow`` returns.

    Attributes:
        outputs: what the successful ``run_fn`` call returned.
        neighbours: the list that call started from (``nbrs`` itself if nothing grew):
            pass it to later runs from similar states so they need not grow it again.
        regrowths: how many times the list was grown.
    """

    outputs: object
    neighbours: Neighbours
    regrowths: int


def run_with_regrow(run_fn: Callable, system: NeighbourSystem, nbrs: Neighbours, state, *,
                    accept: Callable | None = None,
                    max_reallocations: int = MAX_REALLOCATIONS, where: str = "") -> Regrown:
    """Run ``run_fn(nbrs)``; while its list overflowed, grow the list and run again.

    The one rule for overflow, used by every driver: the run is repeated from the same
    start ``state`` with a larger list (so no pair is ever dropped), and the grown list is
    returned — nothing the caller holds (a ``Case``, ``nbrs``) is changed.

    Args:
        run_fn: ``run_fn(nbrs) -> (outputs, overflow)``: one run from ``state`` with the
            list ``nbrs``; ``overflow`` is the ``Overflow`` of the list that came out of
            it (leading ensemble axes allowed), or None when it cannot be read (traced
            values under an outer jit/grad): the outputs are then returned as they are.
        system: the system that grows ``nbrs``.
        nbrs: the list to start with.
        state: the ``State`` the run starts from (its positions size the grown list).
        accept: optional ``accept(outputs) -> bool``: True keeps these outputs although
            the list overflowed — a blow-up (NaN, escaped particles) overflows the list
            as a side effect, and the caller reports the blow-up instead.
        max_reallocations: growths allowed before giving up.
        where: text for the error message, e.g. "in chunk starting at step 400".

    Returns:
        ``Regrown(outputs, neighbours, regrowths)``.

    Raises:
        NeighbourOverflowError: still overflowing after ``max_reallocations`` growths.
    """
    for attempt in range(max_reallocations + 1):
        outputs, overflow = run_fn(nbrs)
        if overflow is None:
            return Regrown(outputs, nbrs, attempt)
        flags = overflow.host()
        if not flags.any() or (accept is not None and accept(outputs)):
            return Regrown(outputs, nbrs, attempt)
        if attempt == max_reallocations:
            break
        if isinstance(state.fluid.x, jax.core.Tracer):
            raise NeighbourOverflowError(
                f"the neighbour list overflowed {where or 'in a run'} under a JAX transform "
                "(jax.grad, jvp, jit, vmap), where it cannot be grown: size it first by running "
                "the same rollout once outside the transform, e.g. `_, _, nbrs = "
                "jaxsph.rollout(case, params, n, return_neighbours=True)`, and pass "
                "neighbours=nbrs (or case.neighbours = nbrs)")
        nbrs = system.grow(nbrs, state.fluid.x, state.boundary.x, overflow=flags,
                           x_moving=moving_positions(state))
    raise NeighbourOverflowError(
        f"neighbour list still overflowing after {max_reallocations} re-allocations"
        + (f" {where}" if where else ""))


# -------------------------------------------------------------------- backends
#: Backend name → (module in this package, class). A new backend is one module with a
#: ``NeighbourSystem`` subclass and one line here.
BACKENDS = {
    "kdtree": ("kdtree", "KDTreeSystem"),   # scipy cKDTree on the host (auto without numba)
    "jax-md": ("jaxmd", "JaxMDSystem"),     # jax-md's dense cell list, all on the device
    "numba": ("numba_cells", "NumbaCellSystem"),  # compiled multithreaded cell list: auto on CPUs
    "jax-cells": ("jax_cells", "JaxCellSystem"),  # sort-based cell list in XLA: auto elsewhere
}
#: Valid values of ``Config.neighbour_backend``.
NEIGHBOUR_BACKENDS = ("auto", *BACKENDS)


def resolve_backend(name: str) -> str:
    """The backend ``name`` stands for: 'auto' → 'numba' on CPUs (the compiled cell list;
    'kdtree' where numba cannot be imported), 'jax-cells' elsewhere (the search stays on
    the accelerator: no host round trip)."""
    if name not in NEIGHBOUR_BACKENDS:
        raise ValueError(f"neighbour_backend={name!r}: choose one of {list(NEIGHBOUR_BACKENDS)}")
    if name == "auto":
        if jax.default_backend() != "cpu":
            return "jax-cells"
        return "numba" if _numba_available() else "kdtree"
    return name


def _numba_available() -> bool:
    try:
        import numba  # noqa: F401 (only whether it imports)
    except ImportError:  # an install without it (numba has no wheel for this platform)
        return False
    return True


def backend_class(name: str) -> type:
    """The ``NeighbourSystem`` subclass of backend ``name`` ('auto' resolved first)."""
    module, cls = BACKENDS[resolve_backend(name)]
    # Imported on demand: a backend's third-party package loads only when it is used.
    return getattr(importlib.import_module(f"{__package__}.{module}"), cls)


def make_neighbour_system(x_fluid, x_boundary, cutoff: float, skin: float,
                          capacity_multiplier: float, margin: float | None = None,
                          x_moving=None, origin=None, box=None,
                          backend: str = "auto", periodic=None,
                          period_bounds=None) -> NeighbourSystem:
    """Create the neighbour machinery for fluid (N, D), static wall (M, D) and moving
    boundary (M_w, D) positions.

    Args:
        x_fluid, x_boundary: initial positions, m; together they set the search box.
        x_moving: samples of moving rigid bodies (None or (0, D): none); they must stay
            in the box.
        cutoff: interaction radius H, m.
        skin: rebuild threshold, m: pairs up to H + skin are listed; the lists are rebuilt
            once any fluid particle moved more than skin/2.
        capacity_multiplier: headroom for neighbour count growth.
        margin: empty space added around all particles, m (default 2·(H + skin)).
        origin, box: (D,) lower corner and edges of the search box, m, to re-create a
            stored run's box exactly (default: from the particles and ``margin``).
        backend: one of ``NEIGHBOUR_BACKENDS`` ('auto': see ``resolve_backend``).
        periodic: (D,) bools, the periodic axes (default none).
        period_bounds: (lower (D,), upper (D,)), m: along each periodic axis the period
            [lower, upper) is the search box (needed with ``periodic`` unless ``origin``
            and ``box`` are given); the other entries are ignored. Each period must be at
            least 2·(H + skin).
    """
    x_fluid = np.asarray(x_fluid, float)
    x_boundary = np.asarray(x_boundary, float).reshape(-1, x_fluid.shape[1])
    x_moving = (np.zeros((0, x_fluid.shape[1])) if x_moving is None
                else np.asarray(x_moving, float).reshape(-1, x_fluid.shape[1]))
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
    periodic = check_periodic(periodic, x_fluid.shape[1])
    if any(periodic):
        if origin is None:
            if period_bounds is None:
                raise ValueError("periodic axes need their period: give period_bounds=(lower, "
                                 "upper) (m), or origin and box")
            p_lo, p_hi = (np.asarray(b, float).reshape(-1) for b in period_bounds)
            mask = np.asarray(periodic)
            lo, box = np.where(mask, p_lo, lo), np.where(mask, p_hi - p_lo, box)
        check_period(box, periodic, reach)
    cls = backend_class(backend)
    walls = x_boundary - lo
    settings = dict(origin=lo, box=box, n_fluid=len(x_fluid), n_moving=len(x_moving),
                    n_boundary=len(x_boundary), cutoff=float(cutoff), skin=float(skin),
                    reach=float(reach), capacity_multiplier=float(capacity_multiplier),
                    periodic=periodic)
    # The same inputs give the same system: ``create`` is deterministic, and a system is a
    # static argument of every compiled rollout (hashed by identity), so cases of the same
    # scene (a scene built again, a run resumed in the same process) share their compiled
    # programs instead of compiling them again. JAX's float mode is part of the inputs:
    # the step's constants are made in it (a notebook may switch x64 between two cases).
    x64 = np.dtype(jax.dtypes.canonicalize_dtype(np.float64)) == np.float64
    key = (cls, x64, walls.shape, walls.dtype.str, walls.tobytes(),
           *((k, v.tobytes() if isinstance(v, np.ndarray) else v)
             for k, v in sorted(settings.items())))
    system = _SYSTEMS.get(key)
    if system is None:
        system = cls.create(walls, **settings)
        _SYSTEMS[key] = system
    return system


#: The systems alive, by the inputs that made them (``make_neighbour_system``).
_SYSTEMS: "weakref.WeakValueDictionary" = weakref.WeakValueDictionary()
