"""The transport-velocity formulation (TVF) of Adami, Hu & Adams 2013 ("A transport-velocity
formulation for smoothed particle hydrodynamics", J. Comput. Phys. 241, 292–307), for flows
without a free surface (``Config.transport_velocity``).

Particles are advected not with their momentum velocity v but with a transport velocity

    ṽ_i = v_i + Δt·a_b,i,    a_b,i = −p_b Σ_j m_j (1/ρ_i² + 1/ρ_j²) ∇_i W_ij,

the acceleration a constant background pressure p_b would give (Adami et al.'s eq. 13,
−(p_b/m_i) Σ_j (V_i² + V_j²) ∇W_ij, in this code's symmetric form with V = m/ρ: the two are
equal for equal masses). On a uniform distribution Σ_j m_j∇W_ij = ∇ρ_i = 0 and nothing
changes; where particles crowd or thin out, a_b ≈ −(2p_b/ρ0²)∇ρ moves them from the crowded
into the sparse places, which keeps the distribution near-isotropic in flows with stagnation
points (Taylor–Green), like shifting (``core.shifting``) but without touching the velocity.
Boundary samples count with their mirrored density (ρ_b = ρ_i, the ``mirror`` pressure rule
whatever ``Config.boundary_pressure`` says) so that a wall looks like more fluid at rest and
nothing is pushed into it. A free surface is a neighbourhood cut in half: there a_b pushes
the particles out through it, which is why the option requires ``pressure_clamp='none'``.

Because particles move with ṽ, the momentum equation (written along ṽ) gains the term
(1/ρ)∇·A with A = ρ v ⊗ (ṽ − v) (Adami et al.'s eq. 8), discretised in the same symmetric
form as the pressure gradient,

    a_A,i = Σ_f m_f (A_i/ρ_i² + A_f/ρ_f²)·∇_i W_if,    (A·∇W)_a = Σ_b A_ab ∂_b W,

over fluid neighbours only: its pair forces are then equal and opposite, so it conserves the
fluid's momentum exactly and exchanges none with walls or a rigid body (whose A would be
zero: they do not take the transport velocity), which keeps the fluid + body momentum
balance of ``core.coupling`` exact.

Where in the step (``core.step``): both are computed from the step's pairs and summation
density at its start; a_A joins the non-pressure accelerations (viscosity, gravity) that
form v* before the pressure loop, so the pressure solver sees it, and the position update
is x ← x + Δt (v_new + Δt a_b) with v_new the solver's velocity. The paper's velocity-Verlet
scheme adds Δt/2·a_b to the half-step velocity; here the step is symplectic Euler and the
full Δt is used, so the paper's p_b corresponds to twice this code's. ``p_b`` is
``Config.transport_velocity`` × the stiffness k (the analogue of the paper's p_b = ρ0c²
for this state equation p = k(ρ/ρ0 − 1)): a traced value, so gradients with respect to the
stiffness include its effect. The paper's dt is the explicit sound-speed limit 0.25h/c;
iterative SESPH's is about four times longer, and the displacement Δt²·a_b grows as Δt², so
a fraction of k, not k itself, is the sensible p_b here (``DEFAULT_TRANSPORT_VELOCITY``).
"""
from __future__ import annotations

import jax.numpy as jnp

from .pairs import Pairs
from .physics import pad

#: A measured choice of p_b/k (``Config.transport_velocity``) for the Taylor–Green vortex
#: (Re = 100, 50 × 50, no shifting; experiments/taylor_green_tvf.py): the energy decay rate
#: over 0.2–0.6 s is 1.033× theory with Wendland C2 and 3 SESPH iterations (1.108× without
#: TVF, 1.057× with shifting 0.03 instead), 1.096× with the cubic spline and the basic
#: solver (1.289× without), 1.25× with the cubic spline and the default 10-iteration SESPH
#: (1.42× without). Larger values relax the particles faster but, from 0.12–0.2 on (cubic
#: basic, cubic SESPH), feed energy into the flow; Wendland SESPH blows up at 0.15.
DEFAULT_TRANSPORT_VELOCITY = 0.1


def background_acceleration(pairs: Pairs, rho_f, background_pressure):
    """a_b,i = −p_b Σ_j m_j (1/ρ_i² + 1/ρ_j²)∇_i W_ij (boundary: ρ_b = ρ_i), m/s², (N, D).

    Args: ``rho_f`` (N,) the summation density, kg/m^D; ``background_pressure`` p_b, Pa (a
    scalar, traced).
    """
    inv2 = 1.0 / (rho_f * rho_f)
    # own part over every neighbour, boundary ones twice (their mirrored 1/ρ_b² = 1/ρ_i²)
    own = inv2[:, None] * (pairs.grad_sum + pairs.grad_sum_boundary)
    other = jnp.einsum("nk,nkd->nd", pad(inv2)[pairs.jf], pairs.m_grad_w_fluid)
    return -background_pressure * (own + other)


def transport_acceleration(pairs: Pairs, v_f, dv_f, rho_f):
    """(1/ρ_i)∇·A_i ≈ Σ_f m_f (A_i/ρ_i² + A_f/ρ_f²)·∇_i W_if with A = ρ v ⊗ (ṽ − v), over
    fluid neighbours only, m/s², (N, D).

    Args: ``v_f`` (N, D) the momentum velocity v, m/s; ``dv_f`` (N, D) ṽ − v, m/s;
    ``rho_f`` (N,) the density, kg/m^D.
    """
    b = v_f[:, :, None] * dv_f[:, None, :] / rho_f[:, None, None]  # A/ρ² = v ⊗ δv / ρ
    own = jnp.einsum("nab,nb->na", b, jnp.sum(pairs.m_grad_w_fluid, axis=1))
    other = jnp.einsum("nkab,nkb->na", pad(b)[pairs.jf], pairs.m_grad_w_fluid)
    return own + other


def transport_correction(pairs: Pairs, v_f, rho_f, background_pressure, dt):
    """(ṽ − v, a_A): the transport velocity's offset Δt·a_b (m/s, (N, D)) and the momentum
    term (1/ρ)∇·A (m/s², (N, D)) of one step of length ``dt`` (s), from the step's pairs,
    velocities ``v_f`` and summation density ``rho_f`` at its start."""
    dv = dt * background_acceleration(pairs, rho_f, background_pressure)
    return dv, transport_acceleration(pairs, v_f, dv, rho_f)
