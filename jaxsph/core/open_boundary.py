"""Inflow and outflow boundaries along one axis (an open channel): the particles' kinds, the
buffers' prescribed motion and the transitions between kinds after each step.

JAX needs static shapes, so an open case has a fixed capacity: its fluid arrays (N, D)
hold every particle that can ever be in the domain, each with a kind (``FluidState.kind``):

* ``FLUID`` (0): an ordinary fluid particle.
* ``INLET`` (1): in the inlet buffer, the ``inlet_length`` upstream of the inlet plane
  ``x_in``. It moves at the prescribed inflow velocity (``Params.inflow_speed`` U along
  the axis: uniform, or a power-law profile over the depth, ``OpenBoundary.profile``),
  whatever the forces on it; its
  density and pressure come from the SPH sums like a fluid particle's, so the fluid next
  to the plane sees full kernel supports and the buffer pushes it in as a piston of fluid
  (a velocity inlet; its depth is the buffer's, fixed by the builder). Its particles also
  carry the hydrostatic pressure of the stream upstream, ρ0·g·(surface − y): it acts on
  the fluid once per step, beside gravity (``inlet_head_acceleration``) — without it the
  fluid's own hydrostatic pressure would push back against an inlet showing none, and
  brake the stream.
* ``OUTLET`` (2): in the outlet buffer, the ``outlet_length`` downstream of the outlet
  plane ``x_out``. It moves along the axis only (it cannot sink through the floor), with
  ``OpenBoundary.outflow``:

  - ``'inflow'`` (default): at the inflow's speed (its profile's at the particle's
    height). The buffer is a gate drawn away at U:
    fluid arriving slower opens a gap that draws it on, fluid arriving faster is held
    back, so the outlet passes the inflow's discharge at the inflow's depth — the
    downstream control of a subcritical stream (a tailwater at the normal depth).
  - ``'frozen'``: with the speed it had when it crossed ``x_out`` (at least
    ``MIN_OUTFLOW`` of the inflow's, so that the buffer drains): a zero-gradient
    (convective) outflow to zeroth order (Federico et al. 2012, *Eur. J. Mech. B/Fluids*
    34, 35–46, who prescribe the inflow as above; Tafuni et al. 2018, *CMAME* 342,
    604–624, extrapolate it from mirror points). Measured: it does not hold a stream's
    depth — the floor's friction slows the fluid it passes on, the outlet drains less
    than the inlet feeds, and the water rises (+19 % in 4 s in a 0.6 m flume, U = 0.3
    m/s, 6 rows deep).
  - ``'characteristic'``: the whole buffer at u_b = U + c (d − h)/h, d the depth just
    upstream of the plane (``characteristic_speed``): the flux follows an arriving long
    wave's, so the wave leaves (measured: ``experiments/outlet_reflection.py``).
* ``PARKED`` (3): out of the domain, at the particle's own parking spot (``park_positions``:
  a lattice of spacing ≥ H + skin, at least H + skin clear of every wall and the domain).
  A parked particle is nobody's neighbour, does not move, and is left out of every
  observable; it waits to be reused by the inlet.

After each step's integration, on the new positions (``transitions``):

* OUTLET past ``x_out + outlet_length`` → PARKED (back to its spot, at rest);
* FLUID past ``x_out`` → OUTLET (its velocity frozen from now on);
* FLUID upstream of the inlet buffer (a backflow over the buffer) → PARKED, counted as
  lost (``Transition.n_back``);
* INLET past ``x_in`` → FLUID, and for each of them a PARKED particle becomes INLET at
  the same place less ``inlet_length`` along the axis (the buffer lattice is translated,
  never re-sampled). Parked particles are taken in index order; when none is left the
  spawn is dropped and ``spare_exhausted`` is set (the run stops there: a larger
  capacity is needed).

Derivatives: the buffers' motion and the fluid's are differentiable as in a closed case;
the kinds are integers (a transition is a discrete event decided on the positions, which
carries no derivative), so d/dθ of a loss follows each particle's motion with the event
times held fixed. A spawned particle's position is its parent's less ``inlet_length``: it
carries its parent's derivative.
"""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

#: The particle kinds (``FluidState.kind``, int8).
FLUID, INLET, OUTLET, PARKED = 0, 1, 2, 3
KIND_NAMES = ("fluid", "inlet", "outlet", "parked")
#: How the outlet buffer moves (``OpenBoundary.outflow``; the module doc).
OUTFLOWS = ("inflow", "frozen", "characteristic")
#: With outflow='frozen', the outlet buffer's speed is at least this fraction of the inflow's.
MIN_OUTFLOW = 0.1
#: The inflow's velocity over its depth (``OpenBoundary.profile``): 'uniform', or 'power':
#: u(y) = U (1 + 1/n) (y/surface)^(1/n), mean U over the depth (n = ``profile_exponent``;
#: n = 7, the 1/7 law, is a turbulent open channel's mean profile, e.g. Chanson 2004,
#: *The Hydraulics of Open Channel Flow*, §3.2).
PROFILES = ("uniform", "power")


@dataclasses.dataclass(frozen=True)
class OpenBoundary:
    """An inlet and an outlet across one axis (static: part of ``Config``).

    Attributes:
        axis: the stream's axis (0: x).
        x_in: the inlet plane's coordinate on ``axis``, m; the inlet buffer is
            [x_in − inlet_length, x_in).
        x_out: the outlet plane's coordinate, m (> x_in); the outlet buffer is
            [x_out, x_out + outlet_length).
        inlet_length, outlet_length: the buffers' lengths, m; each at least the kernel
            support H, so that the fluid next to a plane has full supports.
        surface: the inflow's free surface, its y (the vertical axis, gravity along −y),
            m: the inlet buffer's pressure is hydrostatic below it.
        outflow: the outlet buffer's speed: 'inflow' (default), 'frozen' or
            'characteristic' (module doc).
        profile: the inflow's velocity over its depth, 'uniform' (default) or 'power'
            (``PROFILES``), its mean the inflow speed U; profile_exponent: n of 'power'.
        park_origin: (D,) the first parking spot, m; park_spacing: their spacing, m
            (≥ H + skin); park_row: spots per row along ``axis`` (rows go down the
            second axis from ``park_origin``; in 3D, planes along the third).
    """

    axis: int
    x_in: float
    x_out: float
    inlet_length: float
    outlet_length: float
    surface: float
    park_origin: tuple
    park_spacing: float
    park_row: int
    park_plane: int = 1
    outflow: str = "inflow"
    profile: str = "uniform"
    profile_exponent: float = 7.0

    def __post_init__(self):
        object.__setattr__(self, "park_origin", tuple(float(v) for v in self.park_origin))
        if not self.x_out > self.x_in:
            raise ValueError(f"x_out={self.x_out:g} m must lie downstream of x_in={self.x_in:g} m")
        for name in ("inlet_length", "outlet_length", "park_spacing"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}={getattr(self, name)!r} must be > 0 (m)")
        if self.outflow not in OUTFLOWS:
            raise ValueError(f"outflow={self.outflow!r}: choose one of {list(OUTFLOWS)}")
        if self.profile not in PROFILES:
            raise ValueError(f"profile={self.profile!r}: choose one of {list(PROFILES)}")
        if not (isinstance(self.profile_exponent, (int, float))
                and 1.0 <= self.profile_exponent <= 100.0):
            raise ValueError(f"profile_exponent={self.profile_exponent!r} must be a number in "
                             "[1, 100] (7: the 1/7 power law)")
        object.__setattr__(self, "profile_exponent", float(self.profile_exponent))
        if self.park_row < 1 or self.park_plane < 1:
            raise ValueError("park_row and park_plane must be >= 1")

    @property
    def dim(self) -> int:
        return len(self.park_origin)

    def park_positions(self, n: int, xp=np) -> np.ndarray:
        """(n, D) the parking spot of each slot 0 … n−1, m: slot i in column i mod
        park_row along ``axis``, rows of park_row stacked down the next axis (and, with
        park_plane > 1 in 3D, planes of park_row × park_plane along the third)."""
        i = xp.arange(n)
        col, rest = i % self.park_row, i // self.park_row
        row, plane = rest % self.park_plane, rest // self.park_plane
        down = (self.axis + 1) % self.dim
        offset = [xp.zeros(n) for _ in range(self.dim)]
        offset[self.axis] = col * self.park_spacing
        if self.dim == 3:
            across = (self.axis + 2) % 3
            offset[across] = row * self.park_spacing
            offset[down] = -plane * self.park_spacing
        else:
            offset[down] = -(row + plane * self.park_plane) * self.park_spacing
        return xp.asarray(self.park_origin) + xp.stack(offset, axis=-1)

    def to_dict(self) -> dict:
        return {"axis": self.axis, "x_in": self.x_in, "x_out": self.x_out,
                "inlet_length": self.inlet_length, "outlet_length": self.outlet_length,
                "surface": self.surface,
                "park_origin": list(self.park_origin), "park_spacing": self.park_spacing,
                "park_row": self.park_row, "park_plane": self.park_plane,
                "outflow": self.outflow, "profile": self.profile,
                "profile_exponent": self.profile_exponent}

    @classmethod
    def from_dict(cls, d: dict) -> "OpenBoundary":
        # (files of December 2026 stored the inflow's velocity here: it is Params.inflow_speed)
        return cls(**{k: v for k, v in d.items() if k != "inflow_velocity"})


@dataclasses.dataclass(frozen=True)
class Transition:
    """What one step's transitions did (traced scalars).

    Attributes:
        n_in: particles that crossed the inlet plane into the fluid.
        n_out: fluid particles that crossed the outlet plane.
        n_back: fluid particles lost upstream of the inlet buffer (a backflow).
        spare_exhausted: True if a spawn found no parked particle (the inlet buffer lost
            a particle: the run's results are invalid past this step).
    """

    n_in: object
    n_out: object
    n_back: object
    spare_exhausted: object


def inflow_velocity(ob: OpenBoundary, speed, x):
    """(N, D) the inflow's velocity at points ``x`` (N, D), m/s: along the stream's axis,
    ``speed`` (``Params.inflow_speed``, m/s, traced: derivatives reach it) times the
    profile's shape at each point's height (1 for 'uniform'; ``PROFILES``)."""
    speed = jnp.asarray(speed, x.dtype)
    if ob.profile == "uniform":
        u = jnp.broadcast_to(speed, x.shape[:1])
    else:
        n = ob.profile_exponent
        # (the floor of the ratio keeps the derivative finite; buffer particles sit dx/2 up)
        eta = jnp.clip(x[:, 1] / ob.surface, 1e-6, 1.0)
        u = speed * (1.0 + 1.0 / n) * eta ** (1.0 / n)
    return jnp.zeros_like(x).at[:, ob.axis].set(u)


def outlet_depth(ob: OpenBoundary, kind, x):
    """The water's depth just upstream of the outlet plane, m (traced): the FLUID particles
    in the window [x_out − outlet_length, x_out) times the area each stands for, which the
    inlet buffer gives without a spacing: it always holds the particles of its length at
    the inflow's depth (inlet_length · surface per N_inlet, times the width in 3D)."""
    s = x[:, ob.axis]
    window = (kind == FLUID) & (s >= ob.x_out - ob.outlet_length) & (s < ob.x_out)
    n_inlet = jnp.maximum(jnp.sum(kind == INLET), 1)
    return (jnp.sum(window) * (ob.inlet_length * ob.surface / n_inlet) / ob.outlet_length)


def characteristic_speed(ob: OpenBoundary, kind, x, speed, gravity):
    """outflow='characteristic': the outlet buffer's speed, m/s (traced), such that the
    flux through the plane follows an arriving long wave's: u_b = U + c (d − h)/h with
    d the depth upstream of the plane (``outlet_depth``), h the inflow's depth and
    c = √(g h) — a wave of height η carries the extra flux (U + c)·η, which a buffer at
    u_b = U + c η/h passes (to first order), so the wave leaves instead of being turned
    back (a Riemann-invariant outflow for the shallow-water equations; cf. Lastiwka et al.
    2009, *Int. J. Numer. Meth. Fluids* 61, 709–724, on characteristic SPH boundaries).
    At least ``MIN_OUTFLOW`` of U."""
    speed = jnp.asarray(speed, x.dtype)
    c = jnp.sqrt(jnp.maximum(-jnp.asarray(gravity, x.dtype)[1], 0.0) * ob.surface)
    d = outlet_depth(ob, kind, x)
    return jnp.maximum(speed + c * (d - ob.surface) / ob.surface, MIN_OUTFLOW * speed)


def prescribe(ob: OpenBoundary, kind, x_old, v_old, x_new, v_new, dt, speed, gravity=None):
    """The step's new positions and velocities (N, D), m and m/s, with the buffers' and
    parked particles' motion imposed over what the pressure solve gave: INLET at the
    inflow velocity (``speed`` m/s along the axis), OUTLET at its own velocity (with
    outflow='characteristic', all at ``characteristic_speed``: ``gravity`` (D,) m/s²
    needed), PARKED held at rest."""
    u = inflow_velocity(ob, speed, x_old)
    inlet = (kind == INLET)[:, None]
    outlet = (kind == OUTLET)[:, None]
    parked = (kind == PARKED)[:, None]
    v_out = v_old
    if ob.outflow == "characteristic":  # static
        along = jnp.zeros(x_old.shape[1], bool).at[ob.axis].set(True)
        v_out = jnp.broadcast_to(jnp.where(along, characteristic_speed(
            ob, kind, x_old, speed, gravity), 0.0), v_old.shape)
    v = jnp.where(inlet, u, jnp.where(outlet, v_out, jnp.where(parked, 0.0, v_new)))
    x = jnp.where(inlet | outlet, x_old + dt * v, jnp.where(parked, x_old, x_new))
    return x, v


def inlet_head_acceleration(ob: OpenBoundary, pairs, kind, x, rho, gravity, rest_density):
    """The inlet buffer's hydrostatic pressure acting on its neighbours, m/s², (N, D):
    −Σ_j m_j (p_j/ρ_j²) ∇W_ij over the INLET neighbours j, p_j = ρ0·(−g_y)·(surface − y_j)⁺
    (Pa; ``gravity`` (D,) m/s², ``rho`` (N,) this step's densities). The other half of the
    symmetric pressure term, p_i/ρ_i², is the receiver's own and acts in the solve."""
    depth = jnp.maximum(ob.surface - x[:, 1], 0.0)
    p = jnp.where(kind == INLET, rest_density * jnp.maximum(-gravity[1], 0.0) * depth, 0.0)
    head = jnp.concatenate([p / rho**2, jnp.zeros((1,), rho.dtype)])
    return -jnp.einsum("nk,nkd->nd", head[pairs.jf], pairs.m_grad_w_fluid)


def transitions(ob: OpenBoundary, kind, x, v, speed):
    """Kinds, positions and velocities after the step's transitions (see the module doc;
    ``speed``: the inflow's, m/s): (kind (N,) int8, x (N, D), v (N, D), ``Transition``)."""
    n = kind.shape[0]
    s = x[:, ob.axis]
    # outlet → parked first: a slot freed this step can take this step's spawn
    back = (kind == FLUID) & (s < ob.x_in - ob.inlet_length)
    leaving = ((kind == OUTLET) & (s >= ob.x_out + ob.outlet_length)) | back
    park = ob.park_positions(n, jnp).astype(x.dtype)
    x = jnp.where(leaving[:, None], park, x)
    v = jnp.where(leaving[:, None], 0.0, v)
    kind = jnp.where(leaving, PARKED, kind)
    out = (kind == FLUID) & (s >= ob.x_out)
    kind = jnp.where(out, OUTLET, kind)
    # the outlet's velocity from now on: along the axis only
    along = jnp.zeros(x.shape[1], bool).at[ob.axis].set(True)
    u = inflow_velocity(ob, speed, x)  # (N, D): the inflow at each particle's height
    exit_speed = (jnp.maximum(v, MIN_OUTFLOW * jnp.asarray(speed, v.dtype))
                  if ob.outflow == "frozen" else u[:, ob.axis:ob.axis + 1])
    v = jnp.where(out[:, None], jnp.where(along, exit_speed, 0.0), v)
    entering = (kind == INLET) & (s >= ob.x_in)
    kind = jnp.where(entering, FLUID, kind)
    # each entering particle's replacement takes the next parked slot, in index order
    parked_slots = jnp.nonzero(kind == PARKED, size=n, fill_value=n)[0]
    rank = jnp.cumsum(entering) - 1
    target = jnp.where(entering, parked_slots[jnp.clip(rank, 0, n - 1)], n)
    n_entering = jnp.sum(entering)
    exhausted = n_entering > jnp.sum(kind == PARKED)
    shift = jnp.zeros(x.shape[1], x.dtype).at[ob.axis].set(ob.inlet_length)
    # (the entering rows are not targets: their heights and so u are the spawns' own)
    x = x.at[target].set(x - shift, mode="drop")
    v = v.at[target].set(u, mode="drop")
    kind = kind.at[target].set(INLET, mode="drop")
    counts = (jnp.sum(c).astype(jnp.int32) for c in (entering, out, back))
    return kind.astype(jnp.int8), x, v, Transition(*counts, exhausted)


def as_open_boundary(value, dim: int):
    """``Config.open_boundary`` from what it may be given: None, an ``OpenBoundary`` or its
    ``to_dict`` (a trajectory file's config); the dimension must be the case's."""
    if value is None:
        return None
    if isinstance(value, dict):
        value = OpenBoundary.from_dict(value)
    if not isinstance(value, OpenBoundary):
        raise TypeError(f"open_boundary must be a core.open_boundary.OpenBoundary, got "
                        f"{type(value).__name__}")
    if value.dim != dim:
        raise ValueError(f"open_boundary is {value.dim}D (park_origin="
                         f"{list(value.park_origin)}) but the case is {dim}D")
    return value
