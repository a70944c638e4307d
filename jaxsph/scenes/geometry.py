"""Particle sampling: fluid blocks, layered tank walls, Akinci boundary volumes."""
from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from ..core.rigid import RigidBody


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


#: Row spacing of a hexagonal lattice of area dx² per point, over dx: rows √3/2 of the
#: column spacing apart, so b = dx·(√3/2)^½ and a = dx²/b.
HEXAGONAL_ROW = (3.0 ** 0.5 / 2.0) ** 0.5


def hexagonal_lattice(cols: int, rows: int, a: float, b: float, first_row: int = 0):
    """Points (cols·rows, 2), m, of a hexagonal lattice: row j at y = (j + ½)b, its points
    at x = (i + ¼ + ½(j mod 2))a for i < ``cols`` (odd rows shifted by half a column);
    rows ``first_row`` … ``first_row + rows − 1`` (negative rows continue the lattice below
    y = 0, e.g. a wall's samples). Ordered column by column."""
    i, j = np.meshgrid(np.arange(cols), np.arange(first_row, first_row + rows), indexing="ij")
    return np.stack([((i + 0.25 + 0.5 * (j % 2)) * a).ravel(), ((j + 0.5) * b).ravel()], -1)


def bucketed(fn, r, *args):
    """``fn(r, *args)`` of a row-wise ``fn`` (each row of the result depends on that row of
    ``r`` only), evaluated on ``r`` padded with zero rows to the next power of two and cut
    back: each row is what ``fn`` gives it alone, but eager JAX compiles one program per
    array shape, and so a builder compiles one per power of two instead of one per geometry
    (seconds per case in the test suite). Returns a numpy array."""
    r = np.asarray(r)
    n = r.shape[0]
    padded = np.zeros((1 << max(n - 1, 0).bit_length(),) + r.shape[1:], r.dtype)
    padded[:n] = r
    return np.asarray(fn(padded, *args))[:n]


def akinci_volumes(x_boundary, kernel, h, dim):
    """V_b = 1 / Σ_k W_bk over the samples of one body (b included), m^D; Ψ_b = ρ0·V_b.

    Akinci et al. (2012), "Versatile rigid-fluid coupling for incompressible SPH".
    """
    x = np.asarray(x_boundary, float)
    total = np.full(x.shape[0], float(kernel.host_value(0.0, h, dim)))
    pairs = cKDTree(x).query_pairs(h, output_type="ndarray")
    if pairs.size:
        r = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
        w = kernel.host_value(r, h, dim)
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


def rigid_body(samples, axle, kernel, h: float, dim: int, dtype=None) -> RigidBody:
    """A ``RigidBody`` from body-frame samples (M_w, D) and its axle (D,); volumes per
    Akinci et al. 2012 (``akinci_volumes`` over the body's own samples)."""
    samples = np.asarray(samples, float)
    if samples.ndim != 2 or samples.shape[1] != dim or samples.shape[0] == 0:
        raise ValueError(f"rigid-body samples must have shape (M>0, {dim}), got {samples.shape}")
    dtype = jnp.result_type(float) if dtype is None else dtype
    return RigidBody(samples=jnp.asarray(samples, dtype),
                     volume=jnp.asarray(akinci_volumes(samples, kernel, h, dim), dtype),
                     axle=jnp.asarray(np.asarray(axle, float), dtype))


def _ring(radius, dx, phase=0.0):
    n = max(1, int(round(2.0 * math.pi * radius / dx)))
    a = phase + 2.0 * math.pi * np.arange(n) / n
    return radius * np.stack([np.cos(a), np.sin(a)], -1)


def hub_samples(dx: float, hub_radius: float) -> np.ndarray:
    """The hub of a paddle wheel in its plane: concentric rings of samples at spacing dx, the
    outer ring dx/2 inside the surface (radius ``hub_radius``, m); (M_h, 2), m."""
    rings = []
    r = hub_radius - 0.5 * dx
    while hub_radius >= dx and r > 0.25 * dx:
        rings.append(_ring(r, dx))
        r -= dx
    if hub_radius < dx or r > -0.25 * dx:  # a hub thinner than dx is one centre sample
        rings.append(np.zeros((1, 2)))
    return np.concatenate(rings)


def paddle_wheel_samples(dim: int, dx: float, paddles: int, hub_radius: float,
                         paddle_length: float, paddle_thickness: float,
                         width: float | None = None, phase: float = 0.0) -> np.ndarray:
    """Body-frame samples of a hub plus ``paddles`` flat radial paddles: (M_w, D), m.

    The hub (radius ``hub_radius``) is filled with concentric rings of samples at spacing
    dx, the outer ring dx/2 inside its surface. Each paddle is a lattice of samples at
    spacing dx filling the rectangle r ∈ [hub_radius, hub_radius + paddle_length],
    |t| ≤ paddle_thickness/2, sample centres dx/2 inside its faces (as for the tank walls).
    Paddle k points at angle phase + 2πk/paddles. In 3D the 2D cross-section is repeated
    at spacing dx over z ∈ [−width/2, width/2] (faces dx/2 beyond the outer samples).
    """
    rings = [hub_samples(dx, hub_radius)]
    n_r = max(1, int(round(paddle_length / dx)))
    n_t = max(1, int(round(paddle_thickness / dx)))
    radial = hub_radius + (np.arange(n_r) + 0.5) * paddle_length / n_r
    across = (np.arange(n_t) - 0.5 * (n_t - 1)) * dx
    rr, tt = (a.ravel() for a in np.meshgrid(radial, across, indexing="ij"))
    blades = []
    for k in range(int(paddles)):
        a = phase + 2.0 * math.pi * k / paddles
        e, n = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
        blades.append(rr[:, None] * e + tt[:, None] * n)
    xy = np.concatenate(rings + blades)
    if dim == 2:
        return xy
    n_z = max(1, int(round(width / dx)))
    z = (np.arange(n_z) - 0.5 * (n_z - 1)) * dx
    return np.concatenate([np.column_stack([xy, np.full(len(xy), zk)]) for zk in z])


def paddle_wheel_inertia(dim: int, density: float, paddles: int, hub_radius: float,
                         paddle_length: float, paddle_thickness: float,
                         width: float | None = None, pitch=0.0) -> float:
    """Moment of inertia about the axle of a solid hub disk plus flat paddles, from a density.

    I = ρ_w·w·[π r_h⁴/2 + N·L·t·(L²/12 + t²/12 + d²)]: a disk plus N thin rectangles by the
    parallel-axis theorem, d² = (r_h + L/2)² − r_h·L·(1 − cos β) the squared distance of a
    paddle's centroid from the axle when it is tilted by ``pitch`` β (rad) about its root
    (``wheel_design``). ``density`` is in kg/m^dim (like the fluid's rest density); in 2D
    w = 1 (per unit depth, kg·m²/m), in 3D w = ``width`` (kg·m²). Every argument but dim,
    paddles and width may be a traced JAX value (the inertia then follows the design).
    """
    d = hub_radius + 0.5 * paddle_length
    # A plain number stays on the host (the builders' value unchanged to the bit).
    cos = math.cos(pitch) if isinstance(pitch, (int, float)) else jnp.cos(pitch)
    area_moment = (0.5 * math.pi * hub_radius**4 + paddles * paddle_length * paddle_thickness
                   * (paddle_length**2 / 12 + paddle_thickness**2 / 12
                      + d * d - hub_radius * paddle_length * (1.0 - cos)))
    return density * area_moment * (1.0 if dim == 2 else float(width))


def exposed_samples(x_walls, dx: float):
    """The wall samples (M, D) with an empty side, and their outward normals: a sample is
    exposed when its neighbour site one dx along some axis holds no sample (the nearest
    farther than dx/2): the walls' outermost layers, the ones a body can touch. Returns
    (indices (C,) int32, normals (C, D): the unit sum of the empty sides' directions)."""
    x = np.asarray(x_walls, float)
    dim = x.shape[1] if x.ndim == 2 else 2
    if not len(x):
        return np.zeros((0,), np.int32), np.zeros((0, dim))
    tree = cKDTree(x)
    normal = np.zeros_like(x)
    for axis in range(dim):
        for sign in (-1.0, 1.0):
            probe = x.copy()
            probe[:, axis] += sign * dx
            d, _ = tree.query(probe)
            normal[:, axis] += np.where(d > 0.5 * dx, sign, 0.0)
    length = np.linalg.norm(normal, axis=1)
    exposed = np.flatnonzero(length > 0)
    return exposed.astype(np.int32), normal[exposed] / length[exposed, None]
