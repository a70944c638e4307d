"""Particle sampling: fluid blocks, layered tank walls, Akinci boundary volumes."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def cells(lower, upper, dx):
    """Number of lattice cells of size ``dx`` per axis in [lower, upper] (rounded)."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    return np.maximum(np.rint((upper - lower) / dx).astype(int), 0)


def fluid_block(lower, upper, dx):
    """Lattice of particle centres filling the box [lower, upper]: (N, D), m.

    Centres sit at lower + (i + ½)dx, so the block's faces are dx/2 beyond the outer
    particles and its volume is N·dx^D.
    """
    lower = np.asarray(lower, float)
    n = cells(lower, upper, dx)
    axes = [lower[k] + (np.arange(n[k]) + 0.5) * dx for k in range(lower.size)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, lower.size)


def tank_walls(lower, upper, dx, layers=3, lid=True):
    """Layered boundary samples enclosing the box [lower, upper] (inner faces): (M, D), m.

    ``layers`` rows of uniform samples at spacing ``dx`` lie outside every face, offset by
    dx/2 so the inner faces are exactly at ``lower`` and ``upper``. With ``lid=False`` the
    top (+y) face is left open.
    """
    if int(layers) != layers or layers < 1:
        raise ValueError(f"layers={layers!r} must be a positive integer (default 3)")
    lower = np.asarray(lower, float)
    n = cells(lower, upper, dx)
    dim = lower.size
    idx = [np.arange(-layers, n[k] + layers) for k in range(dim)]
    grid = np.stack(np.meshgrid(*idx, indexing="ij"), -1).reshape(-1, dim)
    outside = np.any((grid < 0) | (grid >= n), axis=1)
    if not lid:
        outside &= grid[:, 1] < n[1]
    return lower + (grid[outside] + 0.5) * dx


def akinci_volumes(x_boundary, kernel, h, dim):
    """V_b = 1 / Σ_k W_bk over the samples of one body (b included), m^D; Ψ_b = ρ0·V_b.

    Akinci et al. (2012), "Versatile rigid-fluid coupling for incompressible SPH".
    """
    x = np.asarray(x_boundary, float)
    total = np.full(x.shape[0], float(kernel.value(0.0, h, dim)))
    pairs = cKDTree(x).query_pairs(h, output_type="ndarray")
    if pairs.size:
        r = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
        w = np.asarray(kernel.value(r, h, dim))
        np.add.at(total, pairs[:, 0], w)
        np.add.at(total, pairs[:, 1], w)
    return 1.0 / total


def min_distance(a, b):
    """Smallest distance between point sets a (N, D) and b (M, D), m."""
    if len(a) == 0 or len(b) == 0:
        return np.inf
    d, _ = cKDTree(np.asarray(b)).query(np.asarray(a), k=1)
    return float(np.min(d))


def remove_overlap(fluid_x, solid_x, clearance):
    """Drop the fluid particles (N, D) closer than ``clearance`` (m) to any solid sample (M, D).

    For carving a body's place out of a fluid lattice: with samples dx/2 inside the body's
    faces, a clearance of ~dx leaves the fluid dx/2 outside them.
    """
    fluid_x = np.asarray(fluid_x, float)
    if len(solid_x) == 0:
        return fluid_x
    d, _ = cKDTree(np.asarray(solid_x, float)).query(fluid_x, k=1)
    return fluid_x[d >= clearance]
