"""Probes and gauges: the pointwise readings SPH users validate against experiments.

* Pressure probes: the Shepard-normalised SPH interpolation of the fluid pressure at a
  point, ``p(x) = Σ_f V_f p_f W(x − x_f) / Σ_f V_f W(x − x_f)`` with ``V_f = m/ρ_f``
  (0 where no fluid lies within the support H). Fluid only: boundary samples carry no
  pressure of their own, as in DualSPHysics' or SPHinXsys' probes.
* Velocity probes: the same interpolation of the fluid velocity.
* Water-height gauges: a vertical line at fixed horizontal coordinates (x in 2D, (x, z)
  in 3D: y is up, gravity points along −y in every builder). The colour field
  ``c(y) = Σ_f V_f W(x − x_f)`` (≈ 1 inside the water, 0 outside) is sampled on the line
  between the floor and the tank top at a spacing ≤ dx/2; the line is wet where c ≥ 0.5.
  Two readings (``Probes.gauge_mode``), both measured in m:

  - 'wetted' (the default): the wetted length, the total length of the wet parts of the
    line (``wetted_lengths``), as a resistance wire gauge integrates its immersed length.
    Spray above the water adds only its own thickness, and a jet thrown over a dry
    obstacle counts as its thickness, not as the height of its top;
  - 'top': the height of the highest wet point above the floor (``gauge_heights``), which
    reads the top of any spray or jet crossing the line (SPHERIC Test 2: 0.4–0.8 m spikes).

  Over one water column resting on the floor both give its depth. An isolated droplet has
  c < 0.5 at its centre (cubic spline, 2D: dx²·W(0) = 0.45), so single drops count in
  neither.

A wall probe (Buchner's P1 on a tank wall) sits on the fluid side of the wall face: at the
face the Shepard sum sees only half a kernel of fluid but normalises it, so the reading is
that of the first fluid layer; ``wall_probe(point, normal, dx)`` puts a probe half a
particle spacing inside the fluid, where the first layer's centres lie (a scene file's
``[probes] wall_pressure = [[x, y, nx, ny]]``: ``wall_probes``). ``with_probes`` (which
puts probes on a Case: ``scenes.probing``) warns (UserWarning) about a plain pressure probe
placed exactly on a wall face it knows of.

All readings are evaluated from the state at the end of a step (the positions,
velocities, densities and pressures a trajectory frame of that step stores), inside the
jitted step, and are differentiable: both gauge readings interpolate each wet/dry crossing
linearly between the two samples that bracket it, so they move continuously with the
particles. The wetted length is continuous everywhere (a wet region that appears or
vanishes has zero length then); the top jumps when a new wet region appears above the old
surface.

One name per probe kind K (pressure, velocity, gauge): ``Probes(K=…)``, the scene file's
``[probes] K``, the flag ``--probe-K``, the observable ``probe_K`` stored under
``/observables/probes/K``. Wall probes are pressure probes placed by ``wall_probe``: the
scene key ``wall_pressure`` and flag ``--probe-wall-pressure`` place them (in Python, pass
``wall_probe(point, normal, dx)`` among ``Probes(pressure=…)``) and they are read into
``probe_pressure``. The gauge's old spellings (``Probes(gauges=…)``,
``[probes] gauges``, ``--gauge``, the observable ``gauge_height``) still work, with a
DeprecationWarning naming the new one.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .kernels import safe_norm
from .periodic import minimum_image
from .settings import replace_fields

#: The vertical axis (y): the builders' gravity points along −y.
VERTICAL_AXIS = 1
#: The colour-field level that marks the free surface for the gauges.
SURFACE_LEVEL = 0.5
#: Probe points evaluated per block: each block is a (block, N) kernel matrix, so the
#: memory of a probe evaluation stays ~this × N numbers however many gauge samples there are.
BLOCK_ELEMENTS = 2**22
#: A pressure probe within this fraction of dx of a wall face counts as on it
#: (``with_probes`` warns): a face coordinate typed in, or computed from one, to round-off.
ON_FACE_TOLERANCE = 1e-6
#: What a gauge reads (``Probes.gauge_mode``); the first is the default. 'wetted': the
#: total wet length of the line; 'top': the height of its highest wet point.
GAUGE_MODES = ("wetted", "top")
#: The mode of gauges recorded before the mode existed (files whose metadata names the
#: gauges ``gauges``): they read the top.
LEGACY_GAUGE_MODE = "top"


def _points(name: str, value, dim: int | None, width: str) -> tuple:
    """``value`` as a tuple of points (tuples of finite floats), else ValueError."""
    if value is None:
        return ()
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"{name}={value!r} must be a list of points ({width}), m")
    out = []
    for k, pt in enumerate(value):
        if isinstance(pt, np.ndarray):
            pt = pt.tolist()
        if isinstance(pt, (int, float, np.floating, np.integer)) and not isinstance(pt, bool):
            pt = [pt]
        try:
            coords = tuple(float(c) for c in pt)
        except (TypeError, ValueError):
            raise ValueError(f"{name}[{k}]={pt!r} must be a point ({width}), m") from None
        if not coords or not all(math.isfinite(c) for c in coords):
            raise ValueError(f"{name}[{k}]={pt!r} must be {width} finite coordinates, m")
        if dim is not None and len(coords) != dim:
            raise ValueError(f"{name}[{k}]={list(coords)} has {len(coords)} coordinates: give "
                             f"{width}, m")
        out.append(coords)
    return tuple(out)


def _old_spelling(cls):
    """``cls.__init__`` also taking ``gauges=`` (the gauge's old name) with a
    DeprecationWarning: the dataclass's own ``__init__`` knows only ``gauge``."""
    generated = cls.__init__

    @functools.wraps(generated)
    def __init__(self, *args, **kwargs):
        if "gauges" in kwargs:
            if "gauge" in kwargs:
                raise TypeError("Probes: give gauge= only (gauges= is its old name)")
            warnings.warn("Probes(gauges=...) is deprecated: use Probes(gauge=...)",
                          DeprecationWarning, stacklevel=2)
            kwargs["gauge"] = kwargs.pop("gauges")
        generated(self, *args, **kwargs)

    cls.__init__ = __init__
    return cls


@_old_spelling
@dataclasses.dataclass(frozen=True)
class Probes:
    """Where a run records pressure, velocity and water height (static: part of ``Config``).

    Attributes:
        pressure: points (x, y[, z]) of the pressure probes, m: P points (wall probes too:
            ``wall_probe`` places them).
        velocity: points of the velocity probes, m: Q points.
        gauge: horizontal positions of the water-height gauges, m: x in 2D, (x, z) in 3D
            (a vertical line each): G gauges. (``gauges=``: its old name, deprecated.)
        gauge_mode: what a gauge reads (``GAUGE_MODES``): 'wetted' (default), the total
            length of the line where the colour field is ≥ 0.5, m; or 'top', the height of
            the highest such point above ``gauge_floor``, m.
        gauge_floor, gauge_top: y of the lowest and highest sample of every gauge line, m;
            heights are measured from ``gauge_floor``. None: the tank's floor and lid,
            filled in by ``with_probes`` (a ``Config`` needs them when there are gauges).

    Each reading is one observable per step: ``probe_pressure`` (P,) Pa,
    ``probe_velocity`` (Q, D) m/s, ``probe_gauge`` (G,) m — in H5MD under
    ``/observables/probes/{pressure,velocity,gauge}``.
    """

    pressure: tuple = ()
    velocity: tuple = ()
    gauge: tuple = ()
    gauge_floor: float | None = None
    gauge_top: float | None = None
    gauge_mode: str = GAUGE_MODES[0]

    def __post_init__(self):
        replace_fields(self, pressure=_points("pressure", self.pressure, None, "x y [z]"),
                       velocity=_points("velocity", self.velocity, None, "x y [z]"),
                       gauge=_points("gauge", self.gauge, None, "x in 2D, x z in 3D"))
        if not isinstance(self.gauge_mode, str) or self.gauge_mode not in GAUGE_MODES:
            raise ValueError(f"gauge_mode={self.gauge_mode!r}: choose one of "
                             f"{', '.join(GAUGE_MODES)} (the wetted length of the gauge line, "
                             "or the height of its highest wet point)")
        for name in ("gauge_floor", "gauge_top"):
            v = getattr(self, name)
            if v is not None:
                try:
                    v = float(v)
                except (TypeError, ValueError):
                    v = math.nan
                if not math.isfinite(v):
                    raise ValueError(f"{name}={getattr(self, name)!r} must be a finite height, "
                                     "m (or None: the tank's)")
                replace_fields(self, **{name: v})
        if (self.gauge_floor is not None and self.gauge_top is not None
                and not self.gauge_top > self.gauge_floor):
            raise ValueError(f"gauge_top={self.gauge_top:g} m must lie above gauge_floor="
                             f"{self.gauge_floor:g} m")

    @property
    def gauges(self) -> tuple:
        """The old name of ``gauge`` (deprecated)."""
        warnings.warn("Probes.gauges is deprecated: use Probes.gauge", DeprecationWarning,
                      stacklevel=2)
        return self.gauge

    def __bool__(self) -> bool:
        return bool(self.pressure or self.velocity or self.gauge)

    @property
    def counts(self) -> tuple:
        """(P, Q, G): the numbers of pressure probes, velocity probes and gauges."""
        return len(self.pressure), len(self.velocity), len(self.gauge)

    def check(self, dim: int) -> "Probes":
        """This set, checked for ``dim`` dimensions (ValueError naming a bad point)."""
        _points("pressure", self.pressure, dim, "x y" + (" z" if dim == 3 else ""))
        _points("velocity", self.velocity, dim, "x y" + (" z" if dim == 3 else ""))
        _points("gauge", self.gauge, dim - 1, "x" if dim == 2 else "x z")
        return self

    def gauge_samples(self, dx: float) -> int:
        """Samples per gauge line: spacing ≤ dx/2 from ``gauge_floor`` to ``gauge_top``."""
        return int(math.ceil((self.gauge_top - self.gauge_floor) / (0.5 * dx) - 1e-9)) + 1

    def to_dict(self) -> dict:
        """Plain-Python description (trajectory metadata); ``Probes(**d)`` rebuilds it."""
        return {"pressure": [list(p) for p in self.pressure],
                "velocity": [list(p) for p in self.velocity],
                "gauge": [list(p) for p in self.gauge], "gauge_mode": self.gauge_mode,
                "gauge_floor": self.gauge_floor, "gauge_top": self.gauge_top}


def as_probes(value, dim: int, *, need_range: bool = True):
    """``value`` (a ``Probes``, its ``to_dict()``, or None) as a checked ``Probes``, or None
    when it holds no probe (so a run without probes has the Config it always had).

    A dict from a file written before the gauge's rename (key ``gauges``, no
    ``gauge_mode``) reads as it was recorded: its gauges read the top
    (``LEGACY_GAUGE_MODE``); no warning, the user typed nothing.

    ``need_range``: gauges must have their floor and top (a ``Config``'s probes do)."""
    if value is None:
        return None
    if isinstance(value, dict):
        value = dict(value)
        if "gauges" in value and "gauge" not in value:  # trajectory metadata of old files
            value["gauge"] = value.pop("gauges")
            value.setdefault("gauge_mode", LEGACY_GAUGE_MODE)
        unknown = sorted(set(value) - {f.name for f in dataclasses.fields(Probes)})
        if unknown:
            raise ValueError(f"probes: unknown keys {unknown}; allowed: "
                             + ", ".join(f.name for f in dataclasses.fields(Probes)))
        value = Probes(**value)
    if not isinstance(value, Probes):
        raise ValueError(f"probes={value!r} must be a jaxsph Probes (or None)")
    value = value.check(dim)
    if not value:
        return None
    if need_range and value.gauge and (value.gauge_floor is None or value.gauge_top is None):
        raise ValueError("gauges need the floor and top of their lines: give gauge_floor and "
                         "gauge_top (m), or attach the probes with jaxsph.with_probes(case, "
                         "probes), which takes the tank's")
    return value


def wall_probe(point, normal, dx: float) -> list:
    """A pressure-probe position for a point on a wall face: ``point`` moved dx/2 along the
    wall's ``normal`` (pointing into the fluid), where the first fluid layer's centres lie.

    Args: ``point`` (D,) on the wall face, m; ``normal`` (D,) any length; ``dx`` the
    particle spacing, m. Returns the probe point as a list of floats.
    """
    p = np.asarray(point, float).reshape(-1)
    n = np.asarray(normal, float).reshape(-1)
    norm = float(np.linalg.norm(n))
    if n.shape != p.shape or not (math.isfinite(norm) and norm > 0):
        raise ValueError(f"normal={n.tolist()} must be a non-zero vector of {p.size} numbers "
                         "pointing from the wall into the fluid")
    return (p + 0.5 * float(dx) * n / norm).tolist()


#: What one wall-probe entry holds, per dimension (the error messages' words).
WALL_ENTRY = {2: "x, y, nx, ny", 3: "x, y, z, nx, ny, nz"}


def wall_probes(entries, dx: float | None, dim: int | None = None,
                name: str = "wall_pressure") -> tuple:
    """Pressure-probe points of wall-probe entries, each placed as ``wall_probe`` does.

    Args:
        entries: a list of entries ``[x, y, nx, ny]`` (3D ``[x, y, z, nx, ny, nz]``): a point
            on a wall face, m, then the wall's normal pointing into the fluid (any length).
        dx: the particle spacing, m; None only checks the entries (returns ``()``).
        dim: 2 or 3; None: any, from the entries' length (all the same).
        name: what messages call the entries (a scene key or a flag).

    Returns a tuple of points (D floats each), m. Raises ValueError naming the entry and
    what to give: a wrong count of numbers, a non-finite number, a zero normal.
    """
    if isinstance(entries, np.ndarray):
        entries = entries.tolist()
    shape = f"[{WALL_ENTRY[2]}] in 2D, [{WALL_ENTRY[3]}] in 3D"
    if (not isinstance(entries, (list, tuple)) or not entries
            or not all(isinstance(e, (list, tuple, np.ndarray)) for e in entries)):
        raise ValueError(f"{name}={entries!r} must be a list of wall probes, one list each: "
                         f"{shape} (a point on the wall face, m, then the wall's normal "
                         "pointing into the fluid), e.g. [[3.22, 0.12, -1.0, 0.0]]")
    lengths = {2 * dim} if dim is not None else {4, 6}
    out, seen = [], set()
    for k, entry in enumerate(entries):
        entry = list(np.asarray(entry).tolist()) if isinstance(entry, np.ndarray) else list(entry)
        if not all(isinstance(c, (int, float, np.integer, np.floating))
                   and not isinstance(c, bool) for c in entry):  # a bool or a string: no number
            raise ValueError(f"{name}[{k}]={entry!r} must be numbers: {shape}")
        values = [float(c) for c in entry]
        if len(values) not in lengths:
            want = (f"{2 * dim} ({WALL_ENTRY[dim]}) in a {dim}D scene" if dim is not None
                    else f"4 ({WALL_ENTRY[2]}) in 2D or 6 ({WALL_ENTRY[3]}) in 3D")
            raise ValueError(f"{name}[{k}]={values} has {len(values)} number"
                             f"{'' if len(values) == 1 else 's'}: give {want}: a "
                             "point on the wall face, m, then the wall's normal pointing into "
                             "the fluid")
        if not all(math.isfinite(c) for c in values):
            raise ValueError(f"{name}[{k}]={values} must be finite numbers ({shape})")
        d = len(values) // 2
        point, normal = values[:d], values[d:]
        if not any(normal):
            raise ValueError(f"{name}[{k}]={values}: the normal {normal} is zero: give the "
                             "direction from the wall face into the fluid, e.g. "
                             f"{[-1.0] + [0.0] * (d - 1)} on the wall at the tank's far end "
                             "(x = length)")
        seen.add(d)
        out.append((point, normal))
    if len(seen) > 1:
        raise ValueError(f"{name}: mixes 2D and 3D entries ({shape}): give one kind")
    if dx is None:
        return ()
    return tuple(tuple(wall_probe(point, normal, dx)) for point, normal in out)


def probe_points(probes: Probes, dim: int, dx: float, dtype) -> tuple:
    """Every point the probes evaluate, (M, D), and the gauge heights above the floor of
    their samples, (S,): pressure probes, velocity probes, then G lines of S samples."""
    parts = [np.asarray(probes.pressure, float).reshape(-1, dim),
             np.asarray(probes.velocity, float).reshape(-1, dim)]
    heights = np.zeros(0)
    if probes.gauge:
        s = probes.gauge_samples(dx)
        heights = np.linspace(0.0, probes.gauge_top - probes.gauge_floor, s)
        lateral = [a for a in range(dim) if a != VERTICAL_AXIS]
        lines = np.zeros((len(probes.gauge), s, dim))
        lines[:, :, lateral] = np.asarray(probes.gauge, float)[:, None, :]
        lines[:, :, VERTICAL_AXIS] = probes.gauge_floor + heights
        parts.append(lines.reshape(-1, dim))
    return jnp.asarray(np.concatenate(parts), dtype), jnp.asarray(heights, dtype)


def shepard_sums(points, x, volume, values, kernel, h: float, dim: int, period=None):
    """``(Σ_f V_f W(x_k − x_f), Σ_f V_f W(x_k − x_f) values_f)`` at each point: (M,), (M, K).

    Brute force over all N fluid particles (M·N kernel evaluations), in blocks of about
    ``BLOCK_ELEMENTS`` / N points, each rematerialised in reverse mode, so memory stays
    O(block·N) for any M. Args: points (M, D), x (N, D) m; volume (N,) m^D; values (N, K);
    ``period`` (``core.periodic``): point − particle is the minimum image along periodic axes.
    """
    m, n = points.shape[0], x.shape[0]

    def block(pts):
        r = safe_norm(minimum_image(pts[:, None, :] - x[None, :, :], period))
        w = kernel.value(r, h, dim) * volume
        return jnp.sum(w, -1), w @ values

    per_block = max(1, min(m, BLOCK_ELEMENTS // max(n, 1)))
    if per_block >= m:
        return block(points)
    nb = -(-m // per_block)
    pad = jnp.concatenate([points, jnp.broadcast_to(points[:1], (nb * per_block - m,) +
                                                    points.shape[1:])])
    den, num = jax.lax.map(jax.checkpoint(block), pad.reshape(nb, per_block, -1))
    return den.reshape(-1)[:m], num.reshape(nb * per_block, -1)[:m]


def gauge_heights(colour, heights):
    """The highest point of each line where the colour field reaches ``SURFACE_LEVEL``
    (gauge mode 'top').

    Args: ``colour`` (G, S) c at the samples, ``heights`` (S,) their heights above the
    floor, m (increasing). Returns (G,) heights, m: the crossing between the highest wet
    sample k (c_k ≥ ½) and the one above it, interpolated linearly,
    h = h_k + (c_k − ½)/(c_k − c_{k+1})·(h_{k+1} − h_k) — continuous and differentiable
    in c while k stays the same; the line's top if its top sample is wet; 0 if no sample is.
    """
    s = colour.shape[1]
    wet = colour >= SURFACE_LEVEL
    k = s - 1 - jnp.argmax(wet[:, ::-1], axis=1)  # highest wet sample (any sample if none)
    above = jnp.minimum(k + 1, s - 1)
    c_k = jnp.take_along_axis(colour, k[:, None], 1)[:, 0]
    c_up = jnp.take_along_axis(colour, above[:, None], 1)[:, 0]
    drop = c_k - c_up
    inside = (k < s - 1) & (drop > 0)
    frac = jnp.where(inside, (c_k - SURFACE_LEVEL) / jnp.where(inside, drop, 1.0), 0.0)
    h = heights[k] + frac * (heights[above] - heights[k])
    return jnp.where(jnp.any(wet, axis=1), h, 0.0)


def wetted_lengths(colour, heights):
    """The total length of each line where the colour field is ≥ ``SURFACE_LEVEL``
    (gauge mode 'wetted').

    Args: ``colour`` (G, S) c at the samples, ``heights`` (S,) their heights above the
    floor, m (increasing). Returns (G,) lengths, m: Σ over the S − 1 segments of the part
    where the linear interpolant of c between the segment's samples is ≥ ½ — the whole
    segment when both ends are wet, none when both are dry, and up to the crossing,
    (c_wet − ½)/|c_k − c_{k+1}|·(h_{k+1} − h_k) from the wet end, where one is (the same
    interpolation as ``gauge_heights``). Over one column of water from the floor up it is
    ``gauge_heights``; spray above it adds its own thickness only. A continuous,
    piecewise-smooth function of c: a wet stretch that appears or vanishes has zero length
    then, so the reading never jumps.
    """
    a = colour[:, :-1] - SURFACE_LEVEL  # (G, S − 1): each segment's lower end …
    b = colour[:, 1:] - SURFACE_LEVEL  # … and upper end, relative to the surface level
    span = jnp.diff(heights)  # (S − 1,) m
    both = (a >= 0) & (b >= 0)
    cross = (a >= 0) != (b >= 0)  # then |a − b| > 0: one end ≥ 0 > the other
    gap = jnp.where(cross, jnp.abs(a - b), 1.0)  # (the other branches' 1: finite gradients)
    frac = jnp.where(both, 1.0, jnp.where(cross, jnp.maximum(a, b) / gap, 0.0))
    return jnp.sum(frac * span, axis=1)


#: Gauge mode → the reading of the colour on the gauge lines: f(colour (G, S), heights (S,)).
GAUGE_READINGS = {"wetted": wetted_lengths, "top": gauge_heights}


def probe_readings(probes: Probes, kernel, h: float, dx: float, x, v, rho, p, mass,
                   period=None) -> dict:
    """The probes' readings for the fluid state given, as ``Observables`` fields.

    Args: ``x`` (N, D) positions, m; ``v`` (N, D) velocities, m/s; ``rho`` (N,) densities,
    kg/m^D; ``p`` (N,) pressures, Pa; ``mass`` the particle mass, kg (per m in 2D);
    ``kernel``, ``h`` (support, m) and ``dx`` (spacing, m) of the run; ``period`` the
    static period of periodic axes (``core.periodic``; None: none).

    Returns {'probe_pressure': (P,) Pa, 'probe_velocity': (Q, D) m/s, 'probe_gauge': (G,)
    m (``probes.gauge_mode``: wetted length or top, ``GAUGE_READINGS``)}. Cost: (P + Q + G·S)·N kernel evaluations per step, S = 2·(top − floor)/dx + 1
    (e.g. 4 gauges on a 1 m line at dx = 0.01 with N = 10⁵: 8·10⁷, about a tenth of a
    step's pair work at that size); memory O(BLOCK_ELEMENTS) per block.
    """
    dim = x.shape[1]
    n_p, n_v, n_g = probes.counts
    points, heights = probe_points(probes, dim, dx, x.dtype)
    volume = mass / rho
    values = jnp.concatenate([p[:, None], v], axis=1)
    den, num = shepard_sums(points, x, volume, values, kernel, h, dim, period)
    # Shepard normalisation; where no fluid lies within H the reading is 0.
    some = den > 0
    mean = jnp.where(some[:, None], num / jnp.where(some, den, 1.0)[:, None], 0.0)
    out = {"probe_pressure": mean[:n_p, 0],
           "probe_velocity": mean[n_p:n_p + n_v, 1:]}
    out["probe_gauge"] = jnp.zeros((0,), x.dtype)
    if n_g:
        read = GAUGE_READINGS[probes.gauge_mode]
        out["probe_gauge"] = read(den[n_p + n_v:].reshape(n_g, -1), heights)
    return out
