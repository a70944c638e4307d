"""Fluid–fluid pair sums of the pressure loop with a fast reverse-mode transpose.

The pressure loop of a step (``solvers``) applies two linear maps of the fluid neighbours
about 2 + 2·iterations times per step (N fluid particles, K row slots, D dims, and
M = ``Pairs.m_grad_w_fluid``, M_ik = m_j ∇_i W_ij for the fluid neighbour j = jf[i, k]):

    divergence  Dv(u)_i = Σ_k u_{j(i,k)} · M_ik      (u: (N, D) → (N,))
    gradient    Gs(s)_i = Σ_k s_{j(i,k)}   M_ik      (s: (N,)   → (N, D))

Each is a gather over the rows followed by a contraction. JAX's own transpose of a
gather is a scatter-add, which on CPUs costs several times the gather; reverse mode of
the loop spends most of its time there. But the fluid rows are symmetric (j is in i's
row ⇔ i is in j's row: both hold every pair closer than H) and M is antisymmetric over
them (M_jk' = m_i ∇_j W_ji = −M_ik for i = j(j, k'): equal fluid masses, and the kernel
gradient is odd in x_ij = −x_ji, exactly in floating point). Summing over j's own row
instead of scattering over the rows that hold j then gives

    Dv^T(λ) = −Gs(λ),    Gs^T(w) = −Dv(w),

the same gathers as the forward maps (the SPH duality of divergence and gradient). The
functions below compute the maps exactly as ``physics`` does (same operations, same
values) and carry these transposes; with ``adjoint='custom'`` (``Config.adjoint``) the pressure
loop uses them, and reverse mode of the whole step goes through them by JAX's own
differentiation of everything else.

How: each map's derivative is ``op(Ṁ, u) + op(M, u̇)``. The first term, in the tangent of
M, is a contraction with the gathered primal u (its transpose is elementwise); the second
is linear in u̇ and is expressed as a ``lax.custom_linear_solve`` whose "solve" is the map
and whose "transpose_solve" is the identity above, so reverse mode applies the gather
instead of a scatter while forward mode (``jax.jvp``) applies the map itself. First
derivatives (grad, vjp, jvp, jacfwd, jacrev, vmap of them) are exact; second derivatives
through these maps are not supported (the linear solve treats M as a constant in its own
derivative) and raise ValueError rather than come out wrong: use ``adjoint='autodiff'``
for Hessians.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from .physics import BOUNDARY_PRESSURE, pad
from .pairs import Pairs

#: How reverse mode goes through the pressure loop (``Config.adjoint``): 'custom' (the
#: transposes above: gathers, no scatter-adds) or 'autodiff' (JAX's own transposes).
ADJOINTS = ("custom", "autodiff")


def checked_adjoint(adjoint) -> str:
    """``adjoint`` (one of ``ADJOINTS``, compared without case), else ValueError."""
    v = adjoint.lower() if isinstance(adjoint, str) else adjoint
    if not isinstance(v, str) or v not in ADJOINTS:
        raise ValueError(f"adjoint={adjoint!r}: choose 'autodiff' (JAX's own transposes, "
                         "the default) or 'custom' (gather transposes of the pressure loop's "
                         "pair sums: first derivatives only)")
    return v


def _div(m, jf, u):
    return jnp.einsum("nkd,nkd->n", pad(u)[jf], m)


def _grad(m, jf, s):
    return jnp.einsum("nk,nkd->nd", pad(s)[jf], m)


def _column(y, d):
    """(N,) → (N, d) with ``y`` in column 0 and zeros elsewhere."""
    return jnp.concatenate([y[:, None], jnp.zeros((y.shape[0], d - 1), y.dtype)], axis=1)


def _identity(x):
    return x


@jax.custom_jvp
def _first_order_only(m):
    """``m`` unchanged; differentiating it raises. The linear parts below hold M as a
    constant, which is right for first derivatives (M's own tangent is the separate
    ``dm`` term) but would make a second derivative silently wrong: under a second
    transform M itself carries a tangent here, and that raises instead."""
    return m


@_first_order_only.defjvp
def _first_order_only_jvp(primals, tangents):
    raise ValueError("second derivatives (jax.hessian, jacfwd of grad, …) through the pressure "
                     "loop are not supported with adjoint='custom': use adjoint='autodiff' "
                     "(Numerics(adjoint='autodiff'), the default) for them")


def _div_linear(m, jf, du):
    """Dv(du) (N,) with the transpose −Gs; computed as column 0 of a square (N, D) map
    (``custom_linear_solve`` maps a space onto itself)."""
    d = du.shape[-1]
    m = _first_order_only(m)
    out = lax.custom_linear_solve(
        _identity, du,
        solve=lambda _, b: _column(_div(m, jf, b), d),
        transpose_solve=lambda _, c: -_grad(m, jf, c[:, 0]))
    return out[:, 0]


def _grad_linear(m, jf, ds):
    """Gs(ds) (N, D) with the transpose −Dv (column 0 of an (N, D) input, the rest zero)."""
    d = m.shape[-1]
    m = _first_order_only(m)
    return lax.custom_linear_solve(
        _identity, _column(ds, d),
        solve=lambda _, b: _grad(m, jf, b[:, 0]),
        transpose_solve=lambda _, c: _column(-_div(m, jf, c), d))


@jax.custom_jvp
def fluid_divergence(m, jf, u):
    """Dv(u)_i = Σ_k u_{jf[i,k]}·m_ik, (N,), for u (N, D) and m (N, K, D) antisymmetric over
    symmetric rows (``Pairs.m_grad_w_fluid``, ``Pairs.jf``; see the module doc)."""
    return _div(m, jf, u)


@fluid_divergence.defjvp
def _fluid_divergence_jvp(primals, tangents):
    m, jf, u = primals
    dm, _, du = tangents
    ug = pad(u)[jf]
    return (jnp.einsum("nkd,nkd->n", ug, m),
            jnp.einsum("nkd,nkd->n", ug, dm) + _div_linear(m, jf, du))


@jax.custom_jvp
def fluid_gradient(m, jf, s):
    """Gs(s)_i = Σ_k s_{jf[i,k]} m_ik, (N, D), for s (N,) (same conditions as
    ``fluid_divergence``)."""
    return _grad(m, jf, s)


@fluid_gradient.defjvp
def _fluid_gradient_jvp(primals, tangents):
    m, jf, s = primals
    dm, _, ds = tangents
    sg = pad(s)[jf]
    return (jnp.einsum("nk,nkd->nd", sg, m),
            jnp.einsum("nk,nkd->nd", sg, dm) + _grad_linear(m, jf, ds))


def velocity_divergence_rate(pairs: Pairs, v_f, boundary_part):
    """``physics.velocity_divergence_rate`` (same formula and values) through
    ``fluid_divergence``: Σ_j m_j (v_i − v_j)·∇W_ij, kg/(m^D s), (N,)."""
    fluid_part = fluid_divergence(pairs.m_grad_w_fluid, pairs.jf, v_f)
    return jnp.sum(v_f * pairs.grad_sum, -1) - fluid_part - boundary_part


def pressure_acceleration(pairs: Pairs, p_f, rho_f, boundary_pressure: str = "mirror"):
    """``physics.pressure_acceleration`` (same formula and values) through
    ``fluid_gradient``: a_p, m/s², (N, D), of pressure ``p_f`` (N,) at density ``rho_f``."""
    pr_f = p_f / rho_f**2
    extra = BOUNDARY_PRESSURE[boundary_pressure]
    own = pr_f[:, None] * (pairs.grad_sum + extra * pairs.grad_sum_boundary)
    return -own - fluid_gradient(pairs.m_grad_w_fluid, pairs.jf, pr_f)
