"""Checks shared by every scene builder: the dimension, the physical values, lengths in whole
cells of dx and the number of boundary layers (each raises ValueError naming the value and
what to give instead)."""
from __future__ import annotations

import math

import numpy as np

from ..core.config import floor_digits
from ..core.settings import positive_float, positive_int

__all__ = ["MAX_LAYERS", "MIN_CELLS", "check_dim", "gravity_magnitude", "layer_count",
           "physical_values", "snapper", "whole_cells"]

#: Fewest particles across every dimension of a water column, fluid block and tank: a dx
#: coarser than that would change the geometry (the column rounded to a cell or two).
MIN_CELLS = 4
#: Most boundary sample layers per wall or body (3 cover the cubic spline's support).
MAX_LAYERS = 50
def gravity_magnitude(gravity, dim) -> float:
    """|g| of a magnitude or a (dim,) vector, m/s², checked finite."""
    try:
        g = np.asarray(gravity, float)
    except (TypeError, ValueError):
        g = None
    if g is None or g.ndim > 1 or (g.ndim == 1 and g.shape != (dim,)):
        raise ValueError(f"gravity={gravity!r} must be a magnitude (m/s², along −y) or {dim} "
                         "numbers (a vector)")
    if not np.all(np.isfinite(g)):
        raise ValueError(f"gravity={np.asarray(g).tolist()!r} must be finite (m/s², e.g. 9.81)")
    g = np.abs(np.atleast_1d(g))
    top = float(g.max())
    return top * float(np.linalg.norm(g / top)) if top > 0 else 0.0


def physical_values(dim, viscosity, rest_density, gravity) -> tuple[float, float]:
    """Checked rest density and |g| (viscosity checked too), before anything derives from them."""
    try:
        nu = float(viscosity)
    except (TypeError, ValueError):
        nu = math.nan
    if not (math.isfinite(nu) and nu >= 0):
        raise ValueError(f"viscosity={viscosity!r} must be a finite number >= 0 (kinematic, "
                         "m²/s, e.g. 1e-6)")
    rho = positive_float("rest_density", rest_density, "the rest density, e.g. 1000 kg/m^dim")
    return rho, gravity_magnitude(gravity, dim)


def snapper(dx):
    """v ↦ v rounded to whole cells of dx (at least one), so walls and fluid share a lattice."""
    def snap(v):
        return max(int(round(v / dx)), 1) * dx
    return snap


def whole_cells(name, value, dx) -> int:
    """``value`` (m) in whole cells of dx, at least MIN_CELLS of them, else ValueError."""
    ratio = value / dx
    if not ratio < 1e9:
        raise ValueError(f"{name}={value:g} m is {ratio:.3g}·dx at dx={dx:g} m: far too many "
                         "particles; raise dx")
    n = int(round(ratio))
    if n < MIN_CELLS:
        raise ValueError(
            f"{name}={value:g} m is only {ratio:.3g}·dx at dx={dx:g} m: at least {MIN_CELLS} "
            f"particles are needed across it, so lower dx to ≤ {floor_digits(value / MIN_CELLS)} m "
            f"or enlarge {name}")
    return n


def layer_count(layers) -> int:
    """``layers`` checked: boundary sample layers per wall, 1 … MAX_LAYERS."""
    return positive_int("layers", layers, "boundary sample layers per wall (default 3)",
                        MAX_LAYERS)


def check_dim(dim):
    """ValueError unless ``dim`` is the integer 2 or 3."""
    if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim not in (2, 3):
        raise ValueError(f"dim={dim!r} is not supported: use 2 or 3")
