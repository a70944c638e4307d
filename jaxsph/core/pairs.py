"""Kernel values and gradients of every listed (fluid, neighbour) pair of one step."""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .kernels import safe_norm
from .periodic import minimum_image
from .pytree import pytree_dataclass


@pytree_dataclass
class Pairs:
    """Neighbour table of the fluid particles for one configuration (K = row capacity).

    The pressure loop touches only the fields below ``m_grad_w``; they are precomputed
    once per step so each iteration is a gather plus a contraction (``einsum`` lowers to
    a fast batched dot on CPU, unlike a fused multiply-and-reduce).

    Attributes:
        j: (N, K) neighbour index into fluid+boundary arrays; padding → dummy row N + M.
        jf: (N, K) neighbour index into fluid arrays, or N for boundary/padding (zero row).
        fluid_j: (N, K) True if the neighbour is a fluid particle.
        x_ij: (N, K, D) x_i − x_j, m.
        r: (N, K) |x_ij|, m.
        w: (N, K) W(r_ij), 0 for padding, 1/m^D.
        grad_w: (N, K, D) ∇_i W_ij, 0 for padding, 1/m^(D+1).
        m_j: (N, K) neighbour 'mass' (m for fluid, Ψ_b for boundary), kg (kg/m in 2D).
        m_grad_w: (N, K, D) m_j ∇_i W_ij.
        m_grad_w_fluid: (N, K, D) the same with boundary neighbours zeroed.
        grad_sum: (N, D) Σ_j m_j ∇W_ij over all neighbours.
        grad_sum_boundary: (N, D) Σ_b Ψ_b ∇W_ib over boundary neighbours.
    """

    j: jax.Array
    jf: jax.Array
    fluid_j: jax.Array
    x_ij: jax.Array
    r: jax.Array
    w: jax.Array
    grad_w: jax.Array
    m_j: jax.Array
    m_grad_w: jax.Array
    m_grad_w_fluid: jax.Array
    grad_sum: jax.Array
    grad_sum_boundary: jax.Array


def build_pairs(nbrs, x_fluid, x_boundary, weight_all, kernel, h, dim,
                rows=None, period=None) -> Pairs:
    """Evaluate kernel values and gradients for every listed (fluid, neighbour) pair.

    Args:
        nbrs: ``Neighbours`` (the merged rows are used).
        x_fluid: (N, D) positions, m.
        x_boundary: (M_w + M, D) boundary positions in list order: moving samples, then walls.
        weight_all: (N + M + 1,) per-particle 'mass' (see ``physics.sender_weights``).
        rows: (N, K) neighbour rows to use (default ``nbrs.merged``), e.g. from
            ``NeighbourSystem.within_support``.
        period: the static period (``core.periodic``; ``NeighbourSystem.period``): x_ij is
            then the minimum image along the periodic axes. None: no periodic axis.
    """
    n_fluid = x_fluid.shape[0]
    n_total = n_fluid + x_boundary.shape[0]
    j = nbrs.merged if rows is None else rows
    valid = j < n_total
    fluid_j = j < n_fluid
    x_all = jnp.concatenate([x_fluid, x_boundary, jnp.zeros((1, dim), x_fluid.dtype)])
    x_ij = minimum_image(x_fluid[:, None, :] - x_all[j], period)
    r = safe_norm(x_ij)
    w = jnp.where(valid, kernel.value(r, h, dim), 0.0)
    grad_w = jnp.where(valid[..., None], kernel.gradient(x_ij, h, dim, r=r), 0.0)
    m_j = weight_all[j]
    m_grad_w = m_j[..., None] * grad_w
    m_grad_w_fluid = jnp.where(fluid_j[..., None], m_grad_w, 0.0)
    return Pairs(
        j=j, jf=jnp.where(fluid_j, j, n_fluid), fluid_j=fluid_j, x_ij=x_ij, r=r,
        w=w, grad_w=grad_w, m_j=m_j, m_grad_w=m_grad_w, m_grad_w_fluid=m_grad_w_fluid,
        grad_sum=jnp.sum(m_grad_w, axis=1),
        grad_sum_boundary=jnp.sum(m_grad_w - m_grad_w_fluid, axis=1),
    )
