"""Particle shifting: a small displacement after each position update that keeps the
particle distribution near-isotropic (Fickian shifting; Lind et al. 2012, Skillen et al. 2013).

Plain SPH advects particles exactly with the flow, so along the outgoing streamlines of a
stagnation point they string out into lines and the neighbourhoods lose their isotropy:
the discrete operators lose consistency and a Taylor–Green vortex breaks up within a
fraction of its decay time, whatever the viscosity, solver or stiffness (measured:
experiments/taylor_green.py). Shifting moves each particle down the gradient of the SPH
colour (concentration) field C_i = Σ_j V_j W_ij,

    δx_i = −A·H²·∇C_i,        ∇C_i = Σ_j V_j ∇_i W_ij,        V_j = m_j/ρ0,

with A = ``Config.shifting`` (dimensionless, per step; Lind et al.'s D = A·H² with H the
support radius) — a diffusion of particle concentration that spreads clusters into voids.
Boundary samples count in C with their Akinci volume Ψ_b/ρ0, so walls look full and
nothing is shifted into them. On a uniform lattice ∇C = 0 by symmetry: nothing moves.

The particles' velocities are corrected to their new places by the first-order Taylor
term, v_i ← v_i + (δx_i·∇)v_i with the SPH gradient ∇v_i = Σ_j V_j (v_j − v_i) ⊗ ∇_i W_ij
(Lind et al. 2012), so that shifting moves particles through the velocity field instead
of carrying their velocity along (that would add a numerical viscosity).

Free surface (Lind et al. 2012, §3.3): a particle whose colour is below
``SURFACE_COLOUR`` (it misses a good part of its neighbourhood) is at the surface; it
keeps only the part of δx tangential to the surface (normal n = −∇C/|∇C|), so shifting
never pushes the fluid out through its surface. Shifting is applied after the position
update of every step (``core.step``), from the pairs of that step; it is differentiable
(a smooth function of positions and velocities, apart from the surface test, which
selects one of two smooth branches).
"""
from __future__ import annotations

import jax.numpy as jnp

from .kernels import safe_norm
from .pairs import Pairs

#: Colour C_i = Σ_j V_j W_ij below which a particle counts as at the free surface (about 1
#: inside the fluid: 0.99–1.01 on a full lattice for both kernels; about 0.5–0.7 at a flat
#: surface). 0.9 marks the surface layer and a little more.
SURFACE_COLOUR = 0.9
#: Largest shift per step as a fraction of the support H: at a splash or a surface
#: ∇C ~ 1/H, and an unbounded shift there could throw a particle past its neighbours.
MAX_SHIFT_FRACTION = 0.05


def colour(pairs: Pairs, mass, w0, rest_density):
    """C_i = V_i W(0) + Σ_j V_j W_ij with V_j = m_j/ρ0 (fluid: m/ρ0; boundary: Ψ_b/ρ0),
    dimensionless, (N,): the summation density over ρ0."""
    return (mass * w0 + jnp.sum(pairs.m_j * pairs.w, axis=1)) / rest_density


def colour_gradient(pairs: Pairs, rest_density):
    """∇C_i = Σ_j V_j ∇_i W_ij, 1/m, (N, D) (every neighbour, boundary samples included)."""
    return pairs.grad_sum / rest_density


def velocity_gradient(pairs: Pairs, v_f, v_all, rest_density):
    """∇v_i = Σ_j V_j (v_j − v_i) ⊗ ∇_i W_ij, 1/s, (N, D, D) with [i, a, b] = ∂v_a/∂x_b;
    boundary samples enter with their own velocity (``v_all`` in ``physics`` order)."""
    dv = v_all[pairs.j] - v_f[:, None, :]
    return jnp.einsum("nk,nka,nkb->nab", pairs.m_j / rest_density, dv, pairs.grad_w)


def displacement(pairs: Pairs, coefficient: float, h: float, mass, w0, rest_density):
    """The shift δx_i = −A·H²·∇C_i (m, (N, D)), tangential only at the free surface
    (C_i < ``SURFACE_COLOUR``) and at most ``MAX_SHIFT_FRACTION``·H long.

    Args: ``coefficient`` A (dimensionless, ≥ 0); ``h`` the support radius H, m; ``mass``
    the fluid particle mass (kg, kg/m in 2D); ``w0`` = W(0); ``rest_density`` ρ0.
    """
    grad = colour_gradient(pairs, rest_density)
    shift = -(coefficient * h * h) * grad
    g = safe_norm(grad)[:, None]
    normal = grad / jnp.where(g > 0, g, 1.0)
    tangential = shift - jnp.sum(shift * normal, -1, keepdims=True) * normal
    surface = colour(pairs, mass, w0, rest_density) < SURFACE_COLOUR
    shift = jnp.where(surface[:, None], tangential, shift)
    # A smooth saturation rather than a clip: |δx| → cap for large shifts, δx for small.
    cap = MAX_SHIFT_FRACTION * h
    length = safe_norm(shift)[:, None]
    return shift / jnp.sqrt(1.0 + (length / cap) ** 2)


def shift(pairs: Pairs, x_new, v_new, v_all, coefficient: float, h: float, mass, w0,
          rest_density):
    """Positions and velocities after shifting: (x_new + δx, v_new + (δx·∇)v_new).

    ``x_new``, ``v_new``: (N, D) fluid positions (m) and velocities (m/s) after the step's
    update; ``v_all``: the velocities of every particle in ``physics`` order (fluid rows
    replaced by ``v_new``), for ∇v. The pairs are the step's (positions at its start):
    the shift is small next to H, so their geometry serves for both.
    """
    dx = displacement(pairs, coefficient, h, mass, w0, rest_density)
    v_all = jnp.concatenate([v_new, v_all[v_new.shape[0]:]])
    grad_v = velocity_gradient(pairs, v_new, v_all, rest_density)
    return x_new + dx, v_new + jnp.einsum("nab,nb->na", grad_v, dx)
