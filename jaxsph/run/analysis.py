"""Derived quantities of a flow: surge front, mean water level, reference data."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

#: The validation tables shipped with the package (copies of the project's reference data:
#: source, scaling and caveats in each file's ``#`` header).
REFERENCE_TABLES = (
    "martin_moyce_1952_surge_front.csv", "buchner_2002_dambreak_wall_pressure_P1.csv",
    "kleefsman_2005_spheric_test2_water_heights.csv",
    "ghia_1982_cavity_u_vertical_centreline.csv", "ghia_1982_cavity_v_horizontal_centreline.csv",
    "morris_1997_poiseuille_startup.csv", "morris_1997_couette_startup.csv")


def reference_data(name: str = "") -> Path:
    """Path of the shipped reference table ``name`` (one of ``REFERENCE_TABLES``), or of
    their folder for ``name=""``; ValueError for an unknown name."""
    folder = Path(str(resources.files("jaxsph").joinpath("data")))
    if not name:
        return folder
    if name not in REFERENCE_TABLES:
        raise ValueError(f"no reference table {name!r}: choose one of {list(REFERENCE_TABLES)}")
    return folder / name


def surge_front(x_fluid, dx: float, wall: float = 0.0) -> float:
    """Dam-break front distance from the back wall, m: the foremost particle + dx/2.

    Args:
        x_fluid: (N, D) fluid positions, m.
        dx: particle spacing, m (a particle stands for a cell dx wide).
        wall: x of the back wall's inner face, m.
    """
    return float(np.max(np.asarray(x_fluid)[:, 0]) + 0.5 * dx - wall)


def mean_level(water_volume, tank_lower, tank_upper, body_area: float = 0.0,
               body_bottom: float | None = None) -> float:
    """The mean level of resting water in a tank with straight walls, m: the height its
    volume fills over the tank's cross-section, with a floating body's submerged part
    (a prism of horizontal section ``body_area`` whose bottom is ``body_bottom``) taking
    its share — the level the surface averages to whatever the sloshing, with no need to
    find the free surface (whose particles a kernel-deficient SPH sum pulls down).

    Args:
        water_volume: the water's volume Σ m/ρ_i, m^D (an array: summed).
        tank_lower: (D,) the tank's inner lower corner, m; the floor is tank_lower[1].
        tank_upper: (D,) its inner upper corner, m.
        body_area: the body's horizontal section, m^(D−1) (0 without a body).
        body_bottom: the height of its flat bottom, m (below the level).
    """
    lo, hi = np.asarray(tank_lower, float), np.asarray(tank_upper, float)
    lateral = [0] + ([2] if len(lo) == 3 else [])
    section = float(np.prod(hi[lateral] - lo[lateral]))
    volume = float(np.sum(water_volume))
    if not body_area:
        return float(lo[1] + volume / section)
    if not 0 < body_area < section:
        raise ValueError(f"body_area={body_area!r} must lie between 0 and the tank's "
                         f"section {section:g} m^{len(lo) - 1}")
    # V = (L − y0)·S − A·(L − y_b)  →  L
    return float((volume + lo[1] * section - body_area * body_bottom) / (section - body_area))


def first_crossing(t, y, level: float, after: float = -np.inf) -> float:
    """First time in ``t`` (> ``after``) where the series ``y`` reaches ``level``,
    interpolated linearly between samples; nan if it never does (e.g. a wave's arrival at a
    gauge or a probe)."""
    t, y = np.asarray(t), np.asarray(y)
    idx = np.flatnonzero((y >= level) & (t > after))
    if idx.size == 0:
        return float("nan")
    k = idx[0]
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1]))


def martin_moyce() -> np.ndarray:
    """Martin & Moyce (1952) surge front, (16, 2) array of (T = t√(2g/a), Z = z/a)."""
    text = resources.files("jaxsph").joinpath("data/martin_moyce_1952_surge_front.csv").read_text()
    return np.loadtxt(text.splitlines(), delimiter=",", comments="#", skiprows=3)
