"""Periodic axes: the minimum-image displacement and the wrap of positions into the period.

A *period* is a static tuple of D floats: the period L_a (m) along each periodic axis, 0.0
along the others; None means no periodic axis at all (then every function here returns its
input unchanged, so non-periodic runs do exactly what they did before periodic axes
existed). The period's lower bound along each axis is the search box's origin
(``NeighbourSystem.origin``): [origin_a, origin_a + L_a) holds the particles.

Both maps are differentiable with derivative 1 (the integer image shift carries no
gradient), so a periodic rollout differentiates like a closed one.
"""
from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np


def check_periodic(periodic, dim: int) -> tuple:
    """``periodic`` as a tuple of ``dim`` bools (None or () → all False), else ValueError."""
    if periodic is None or (isinstance(periodic, (tuple, list)) and len(periodic) == 0):
        return (False,) * dim
    if isinstance(periodic, (str, bytes)) or not hasattr(periodic, "__len__"):
        raise ValueError(f"periodic={periodic!r} must be a tuple of {dim} bools, one per axis "
                         "(e.g. (True, False): periodic along x)")
    values = tuple(periodic)
    if len(values) != dim or not all(isinstance(v, (bool, np.bool_)) for v in values):
        raise ValueError(f"periodic={periodic!r} must be a tuple of {dim} bools, one per axis "
                         "(e.g. (True, False): periodic along x)")
    return tuple(bool(v) for v in values)


def period_of(periodic, box) -> tuple | None:
    """The static period (see the module doc) of a search box with edges ``box`` (D,), m,
    periodic along the axes where ``periodic`` is True; None if no axis is."""
    if not any(periodic):
        return None
    return tuple(float(b) if p else 0.0 for p, b in zip(periodic, np.asarray(box, float)))


def minimum_image(d, period):
    """Displacements (..., D), m, moved to their nearest image along the periodic axes:
    d_a − L_a·round(d_a/L_a). Exact for |d_a| < 1.5·L_a; the identity when ``period`` is
    None. Works on numpy and jax arrays alike (numpy in, numpy out)."""
    if period is None:
        return d
    xp = np if isinstance(d, np.ndarray) else jnp
    mask = np.asarray(period, float) > 0
    length = xp.asarray(np.where(mask, period, 1.0), d.dtype)
    return d - xp.where(mask, length * xp.round(d / length), 0.0).astype(d.dtype)


def wrap_positions(x, origin, period):
    """Positions (N, D), m, that left the period [origin, origin + L) by less than one
    period brought back into it (x ± L on that axis; the others untouched, bit for bit).

    One conditional shift rather than a modulo: a particle inside the period keeps its
    coordinate exactly (a modulo would round it every step). ``period`` None: ``x`` itself.
    """
    if period is None:
        return x
    mask = np.asarray(period, float) > 0
    lo = jnp.asarray(np.where(mask, origin, -np.inf), x.dtype)
    hi = jnp.asarray(np.where(mask, np.asarray(origin, float) + np.asarray(period, float),
                              np.inf), x.dtype)
    length = jnp.asarray(np.where(mask, period, 0.0), x.dtype)
    return jnp.where(x < lo, x + length, jnp.where(x >= hi, x - length, x))


def wrap_host(x, period):
    """Host: search-box coordinates (P, D) (float64 numpy) folded into [0, L_a) along the
    periodic axes by a modulo (what the host searches and cKDTree's ``boxsize`` need:
    a rounding to L itself is folded to 0)."""
    if period is None:
        return x
    x = np.array(x, np.float64, copy=True)
    for a, length in enumerate(period):
        if length > 0:
            col = np.mod(x[:, a], length)
            col[col >= length] = 0.0
            x[:, a] = col
    return x


def wrap_device(x, period):
    """``wrap_host`` inside jit: (P, D) search-box coordinates folded into [0, L_a)."""
    if period is None:
        return x
    mask = np.asarray(period, float) > 0
    length = jnp.asarray(np.where(mask, period, 1.0), x.dtype)
    folded = jnp.mod(x, length)
    folded = jnp.where(folded >= length, 0.0, folded)
    return jnp.where(mask, folded, x)


def minimum_period(reach: float) -> float:
    """The shortest period a search of reach H + skin (m) accepts: 2·reach, so that no
    pair has two images within reach."""
    return 2.0 * reach


def check_period(period_lengths, periodic, reach: float, what: str = "the period") -> None:
    """ValueError naming the axis, L and the minimum if a periodic axis is shorter than
    ``minimum_period(reach)``."""
    names = "xyz"
    for a, (p, length) in enumerate(zip(periodic, np.asarray(period_lengths, float))):
        if p and not (math.isfinite(length) and length >= minimum_period(reach) * (1 - 1e-12)):
            raise ValueError(
                f"{what} along the periodic axis {names[a]} is L = {length:g} m, shorter than "
                f"2·(H + skin) = {minimum_period(reach):g} m: a particle would meet two images "
                "of one neighbour; lengthen the period (tank_upper − tank_lower) or lower the "
                "support radius / skin")
