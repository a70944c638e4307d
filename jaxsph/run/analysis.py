"""Derived quantities of a flow: surge front, reference data."""
from __future__ import annotations

from importlib import resources

import numpy as np


def surge_front(x_fluid, dx: float, wall: float = 0.0) -> float:
    """Dam-break front distance from the back wall, m: the foremost particle + dx/2.

    Args:
        x_fluid: (N, D) fluid positions, m.
        dx: particle spacing, m (a particle stands for a cell dx wide).
        wall: x of the back wall's inner face, m.
    """
    return float(np.max(np.asarray(x_fluid)[:, 0]) + 0.5 * dx - wall)


def martin_moyce() -> np.ndarray:
    """Martin & Moyce (1952) surge front, (16, 2) array of (T = t√(2g/a), Z = z/a)."""
    text = resources.files("jaxsph").joinpath("data/martin_moyce_1952_surge_front.csv").read_text()
    return np.loadtxt(text.splitlines(), delimiter=",", comments="#", skiprows=3)
