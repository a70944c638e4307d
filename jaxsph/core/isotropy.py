"""Pair weights that make the viscous operator's response the same in every direction on any
particle arrangement (``Config.viscosity_correction='isotropic'``).

The SPH-tutorial viscous term (``physics.viscosity_coefficients``) has pair forces along
x_ij, which is what conserves angular momentum and makes its stress symmetric. Its response
to a shear is a *fourth* moment of the neighbourhood, T = Σ_j w_j e⊗e⊗e⊗e over the pair
directions e = x_ij/r with w_j = −V_j W'(r) r³/(r² + ηH²). On an ordered lattice T is not
isotropic: its traceless (l = 4 harmonic) part makes the response vary with the shear's
direction as cos 4θ — a square lattice sheared along its rows reads 0.68 κ, along its
diagonals 1.38 κ (cubic spline, H = 2dx); the staggered rings of a Taylor–Couette start
0.86–1.14 κ. A shear along the rings of a rotating cylinder then feels too little viscosity
and the cylinder's torque reads 0.78 of the exact one.

The correction scales each pair's term by g_ij = ½(g_i(e_ij) + g_j(e_ij)) with
g_i(e) = s_i (1 + q_i·Y(e)), Y the real harmonic polynomials of degree 4 on the unit
vector (2 in 2D: cos 4φ, sin 4φ; 9 in 3D), q_i the least-squares solution of
Σ_j w_j (1 + q_i·Y(e_j)) Y(e_j) = 0 (the weighted fourth moment has no l = 4 part left),
averaged with the kernel over the fluid neighbours (a lattice's anisotropy is shared by
the neighbourhood and kept; a disordered one's averages out), and s_i keeping
Σ_j w_j g_i(e_j) = Σ_j w_j (the isotropic response is left as calibrated). g is
even in e and symmetric in i, j, so the pair forces stay central, equal and opposite:
linear and angular momentum stay exact. Measured on a single neighbourhood, the response
to a shear in 9 directions becomes constant to round-off on square, staggered, hexagonal
and jittered lattices (``tests/test_isotropy.py``). Boundary neighbours count in the
moments (they complete a wall particle's neighbourhood) and take g_i alone.

Where a neighbourhood is truncated (a free surface) the fourth moment is strongly
anisotropic and the exact correction would be large: |q_i·Y| is capped at ``LIMIT`` (g ≥
1 − LIMIT > 0), so the correction never reverses a pair's term.

Where it helps and where not (measured, ``experiments/taylor_couette.py`` and the
Taylor–Green vortex at 30 × 30, cubic, shifting 0.03): on the Taylor–Couette rings the
torque goes from 0.78 to 1.00–1.04 of the exact one; in a disordered flow it adds
dissipation — the Taylor–Green decay rate over 0.2–0.6 s goes 1.19 → 1.29 (hexagonal
start) and 1.20 → 1.29 (square start) of the exact one, the same before the disorder
grows. Hence an option (``Config.viscosity_correction``, default 'none'), the default of
the ``taylor_couette`` builder, not of every flow.
"""
from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from .pairs import Pairs
from .physics import VISCOSITY_REGULARISER

#: Largest |q_i·Y(e)| allowed (so g_i ≥ 1 − LIMIT): the correction of a lattice needs up
#: to ~0.35 (square lattice, cubic spline at H = 2dx), a free-surface particle's far more.
LIMIT = 0.85
#: Ridge of the least-squares solve, relative to Σ w: a lattice whose pair directions
#: cannot tell some harmonics apart (a square lattice at H = 2dx sees only 8 directions)
#: gets the smallest correction that does the job.
RIDGE = 1e-6



def _quartics(x, y, z):
    """The 9 real harmonic polynomials of degree 4 in 3D (m = ±4 … 0), unscaled."""
    r2 = x * x + y * y + z * z
    return [x * y * (x * x - y * y), x**4 - 6 * x * x * y * y + y**4,
            y * z * (3 * x * x - y * y), x * z * (x * x - 3 * y * y),
            x * y * (6 * z * z - x * x - y * y), (x * x - y * y) * (6 * z * z - x * x - y * y),
            y * z * (4 * z * z - 3 * x * x - 3 * y * y),
            x * z * (4 * z * z - 3 * x * x - 3 * y * y),
            35 * z**4 - 30 * z * z * r2 + 3 * r2 * r2]


def _harmonics(e, dim: int):
    """Real harmonic polynomials of degree 4 of unit vectors ``e`` (..., D), each scaled to
    unit mean square over the circle (2D) or the sphere (3D); (..., 2) or (..., 9)."""
    x, y = e[..., 0], e[..., 1]
    if dim == 2:
        return jnp.stack([x**4 - 6 * x * x * y * y + y**4, 4 * x * y * (x * x - y * y)],
                         -1) * math.sqrt(2.0)
    return jnp.stack(_quartics(x, y, e[..., 2]), -1) * jnp.asarray(_SCALE_3D, e.dtype)


def _sphere_scales() -> np.ndarray:
    """1/rms of each 3D harmonic over the unit sphere (a Fibonacci point set: exact enough
    for a cap, which is all the scales serve; the l = 4 polynomials are orthogonal)."""
    n = 20000
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = math.pi * (1 + 5**0.5) * k
    s = np.sqrt(1 - z * z)
    return np.array([1.0 / np.sqrt(np.mean(b * b))
                     for b in _quartics(s * np.cos(phi), s * np.sin(phi), z)])


_SCALE_3D = _sphere_scales()
#: max over unit vectors of |Y(e)| (Σ_m Y_m² is the same for every e when the harmonics are
#: orthonormal: 2 in 2D, 9 in 3D at unit mean square each): |q·Y| ≤ ‖q‖·√(this).
_SUM_SQUARES = {2: 2.0, 3: 9.0}


def isotropy_weights(pairs: Pairs, h, dim: int, n_fluid: int):
    """g_ij (N, K): the factor of each pair's viscous term that removes the l = 4
    anisotropy of every fluid particle's neighbourhood (see the module note); 1 for an
    isotropic neighbourhood, 0 on padding. ``h``: the support H, m."""
    valid = pairs.w > 0
    r = jnp.where(valid, pairs.r, 1.0)
    e = pairs.x_ij / r[..., None]
    dw = jnp.sum(pairs.grad_w * pairs.x_ij, -1) / r  # W'(r) ≤ 0
    wt = jnp.where(valid, -pairs.m_j * dw * r**3 / (r * r + VISCOSITY_REGULARISER * h * h),
                   0.0)
    y = jnp.where(valid[..., None], _harmonics(e, dim), 0.0)          # (N, K, B)
    m0 = jnp.sum(wt, 1)                                               # (N,)
    b = jnp.einsum("nk,nkb->nb", wt, y)                               # (N, B)
    a = jnp.einsum("nk,nkb,nkc->nbc", wt, y, y)                       # (N, B, B)
    nb = y.shape[-1]
    safe_m0 = jnp.where(m0 > 0, m0, 1.0)
    a = a + (RIDGE * safe_m0)[:, None, None] * jnp.eye(nb, dtype=a.dtype)
    q = -jnp.linalg.solve(a, b[..., None])[..., 0]                    # (N, B)
    # The lattice's anisotropy is shared by a neighbourhood; a disordered one's is not:
    # its kernel average over the fluid neighbours (self with the nearest one's
    # weight) keeps the former and lets the latter average out, so that the weights
    # do not vary from pair to pair at random (which adds a spurious force to a
    # linear flow: ∇g ≠ 0).
    wf = jnp.where(pairs.fluid_j, pairs.w, 0.0)
    q_pad0 = jnp.concatenate([q, jnp.zeros((1, nb), q.dtype)])
    w_self = jnp.max(wf, 1)
    den = w_self + jnp.sum(wf, 1)
    q = jnp.where((den > 0)[:, None],
                  (w_self[:, None] * q + jnp.einsum("nk,nkb->nb", wf, q_pad0[pairs.jf]))
                  / jnp.where(den > 0, den, 1.0)[:, None], q)
    bound = jnp.sqrt(jnp.sum(q * q, -1) * _SUM_SQUARES[dim])
    q = q * (LIMIT / jnp.maximum(bound, LIMIT))[:, None]
    s = m0 / (m0 + jnp.sum(q * b, -1))
    s = jnp.where(m0 > 0, s, 1.0)
    g_i = s[:, None] * (1.0 + jnp.einsum("nb,nkb->nk", q, y))
    # The neighbour's own factor for the same (even) direction: fluid neighbours only.
    q_pad = jnp.concatenate([q, jnp.zeros((1, nb), q.dtype)])
    s_pad = jnp.concatenate([s, jnp.ones((1,), s.dtype)])
    g_j = s_pad[pairs.jf] * (
        1.0 + jnp.einsum("nkb,nkb->nk", q_pad[pairs.jf], y))
    g = jnp.where(pairs.fluid_j, 0.5 * (g_i + g_j), g_i)
    return jnp.where(valid, g, 0.0)
