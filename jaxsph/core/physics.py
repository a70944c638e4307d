"""SPH sums over the dense neighbour rows of the fluid particles.

Conventions: ``*_f`` arrays are per fluid particle (N, ...); ``*_all`` arrays are per
fluid+boundary particle plus one dummy row (N + M + 1, ...), gathered with ``pairs.j``.
Boundary neighbours take the pressure rule of ``BOUNDARY_PRESSURE``; the rigid-body terms
(wheel moments, reactions) live in ``coupling``.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .kernels import viscous_response
from .pairs import Pairs

#: Extra own-pressure weight of a boundary neighbour, by boundary pressure rule:
#: "mirror" (p_b = p_i, ρ_b = ρ_i → 2p_i/ρ_i²), "akinci" (p_i/ρ_i², Akinci et al. 2012) or
#: "adami" (p_i/ρ_i² + p_b/ρ_i², the sample's own pressure p_b extrapolated from the fluid
#: by ``wall_pressure``, Adami, Hu & Adams 2012).
BOUNDARY_PRESSURE = {"mirror": 1.0, "akinci": 0.0, "adami": 0.0}
#: The rules whose samples carry a pressure of their own (``core.wall_pressure``).
EXTRAPOLATED_PRESSURE = ("adami",)


def sender_weights(n_fluid, mass, boundary_volume, rest_density):
    """Per-neighbour 'mass': m for fluid, Ψ_b = ρ0·V_b for boundary (Akinci 2012); (N+M+1,)."""
    return jnp.concatenate([
        jnp.full((n_fluid,), mass, dtype=boundary_volume.dtype),
        rest_density * boundary_volume,
        jnp.zeros((1,), boundary_volume.dtype),
    ])


def pad(values_f, fill=0.0):
    """Append one row of ``fill`` so ``pad(a)[pairs.jf]`` is defined for non-fluid neighbours."""
    return jnp.concatenate([values_f, jnp.full((1,) + values_f.shape[1:], fill, values_f.dtype)])


def density(pairs: Pairs, mass, w0):
    """ρ_i = m W(0) + Σ_f m_f W_if + Σ_b Ψ_b W_ib, kg/m^D, (N,)."""
    return mass * w0 + jnp.sum(pairs.m_j * pairs.w, axis=1)


def boundary_divergence(pairs: Pairs, v_all):
    """Σ_b Ψ_b v_b·∇W_ib, the boundary velocities' part of the divergence, (N,)."""
    v_b = jnp.where(pairs.fluid_j[..., None], 0.0, v_all[pairs.j])
    return jnp.einsum("nkd,nkd->n", v_b, pairs.m_grad_w)


def velocity_divergence_rate(pairs: Pairs, v_f, boundary_part):
    """Σ_j m_j (v_i − v_j)·∇W_ij (= Dρ/Dt), kg/(m^D s), (N,).

    Split as v_i·Σ_j m_j∇W_ij − Σ_f m_f v_f·∇W_if − Σ_b Ψ_b v_b·∇W_ib; the last term is
    ``boundary_part`` from ``boundary_divergence`` (boundary samples use their own velocity).
    """
    fluid_part = jnp.einsum("nkd,nkd->n", pad(v_f)[pairs.jf], pairs.m_grad_w_fluid)
    return jnp.sum(v_f * pairs.grad_sum, -1) - fluid_part - boundary_part


def pressure_acceleration(pairs: Pairs, p_f, rho_f, boundary_pressure: str = "mirror"):
    """a_i = −Σ_f m_f (p_i/ρ_i² + p_f/ρ_f²)∇W − Σ_b Ψ_b (2 p_i/ρ_i²)∇W, m/s², (N, D).

    Pressure mirroring (p_b = p_i, ρ_b = ρ_i) makes the boundary term 2 p_i/ρ_i², so
    a_i = −(p_i/ρ_i²)(Σ_j m_j∇W_ij + Σ_b Ψ_b∇W_ib) − Σ_f (p_f/ρ_f²) m_f ∇W_if.
    With ``boundary_pressure="akinci"`` the boundary term is Ψ_b p_i/ρ_i² ∇W_ib instead:
    the gradient of the boundary part of the internal energy, so walls do no net work.
    """
    pr_f = p_f / rho_f**2
    extra = BOUNDARY_PRESSURE[boundary_pressure]
    own = pr_f[:, None] * (pairs.grad_sum + extra * pairs.grad_sum_boundary)
    return -own - jnp.einsum("nk,nkd->nd", pad(pr_f)[pairs.jf], pairs.m_grad_w_fluid)


#: η of the viscous Laplacian's denominator r² + ηH²: keeps it finite as r → 0 (SPH tutorial).
VISCOSITY_REGULARISER = 0.01
#: Which velocity a wall or wheel sample shows the viscous term: "adami" (the no-slip ghost
#: velocity 2v_b − ṽ_b of Adami, Hu & Adams 2012, ``adami_wall_velocity``: the default) or
#: "sample" (the sample's own velocity v_b, the earlier rule: a weaker wall, see there).
WALL_VISCOSITY = ("adami", "sample")
#: Per-pair weights of the viscous term: "isotropic" (``isotropy.isotropy_weights``: the
#: same response to a shear in every direction on any particle arrangement) or "none".
VISCOSITY_CORRECTIONS = ("isotropic", "none")


def viscous_calibration(kernel, dim) -> float:
    """κ of ``kernels.viscous_response`` for this operator's regulariser: the operator with
    viscosity ν gives κ·ν∇²v in a uniform medium, so ν/κ is what it is handed."""
    return viscous_response(kernel, int(dim), VISCOSITY_REGULARISER)


def sample_shepard(pairs: Pairs, n_all: int):
    """The fluid around each boundary sample, read from the fluid's rows: ``w`` (N, K), the
    pairs' W_ib on boundary neighbours only (0 for fluid neighbours and padding), and
    ``den`` (N + M + 1,), Σ_f W_bf per list index (0 on fluid rows and lone samples) — the
    Shepard denominator of a sample's mean of the fluid (``adami_wall_velocity``,
    ``wall_pressure``)."""
    w = jnp.where(pairs.fluid_j, 0.0, pairs.w)  # padding has w = 0
    return w, jax.ops.segment_sum(w.reshape(-1), pairs.j.reshape(-1), n_all)


def adami_wall_velocity(pairs: Pairs, v_f, v_all, n_fluid: int, omega=None,
                        n_moving: int = 0, body_spin=None):
    """``v_all`` (N+M+1, D) with each boundary sample's row replaced by its no-slip ghost
    velocity, m/s.

    ṽ_b = Σ_f v_f W_bf / Σ_f W_bf is the Shepard-weighted velocity of the fluid within H of
    the sample (Adami, Hu & Adams 2012, eq. 23-24). The ghost mirrors the fluid's velocity
    *relative to the body's own velocity field* u_B(x) about the sample: 2u_B(x_b) − ṽ_b
    + (ũ_B − u_B(x_b)) with ũ_B = Σ_f u_B(x_f) W_bf / Σ_f W_bf, so it extrapolates the
    fluid's profile through the wall and passes the wall's velocity *at the wall*, not at
    the samples' mean depth. For walls at rest or translating, u_B is uniform and the
    ghost is Adami's 2v_b − ṽ_b. For the wheel (the first ``n_moving`` samples, turning at
    ``omega`` rad/s about z) u_B(x) = ω ẑ × (x − c) varies across the H over which ṽ_b is
    taken, and the correction is ω ẑ × d̃_b, d̃_b = Σ_f (x_f − x_b) W_bf / Σ_f W_bf: without
    it a fluid turning with the body reads a ghost ω·|d̃_b| slower than itself, a drag
    that is not there (measured on the Taylor–Couette cylinder: the first fluid ring
    slipped 2 % of ωR1 behind the wall, ``experiments/taylor_couette.py``).

    With the sample's own velocity instead (no ghost), the layers of samples behave as
    fluid at rest spread over the wall's thickness: a plane Poiseuille flow at H = 2dx
    then reads an effective ν of 0.4–0.6 of the set one. Samples with no fluid neighbour
    keep v_b. One scatter over this step's pairs (the rows list, for every fluid particle,
    the samples within H of it — the fluid within H of each sample).
    Used by the viscous term only; the divergence keeps the samples' own velocity.

    ``body_spin``: optional per-row angular velocity of the body each row belongs to (2D
    (N+M+1,), 3D (N+M+1, 3), rad/s; zero for walls and fluid): the free bodies'
    (``core.free_body``), whose correction is the same ω × d̃_b.
    """
    n_all, dim = v_all.shape
    w, den = sample_shepard(pairs, n_all)
    seg = pairs.j.reshape(-1)
    num = jax.ops.segment_sum((w[..., None] * v_f[:, None, :]).reshape(-1, dim), seg, n_all)
    seen = den > 0
    safe = jnp.where(seen, den, 1.0)[:, None]
    v_tilde = jnp.where(seen[:, None], num / safe, v_all)
    ghost = 2.0 * v_all - v_tilde
    if omega is not None and n_moving:
        # x_ij = x_f − x_b on the rows of the samples (the minimum image if periodic).
        off = jax.ops.segment_sum((w[..., None] * pairs.x_ij).reshape(-1, dim), seg, n_all)
        d = jnp.where(seen[:, None], off / safe, 0.0)
        idx = jnp.arange(n_all)
        on_body = ((idx >= n_fluid) & (idx < n_fluid + n_moving))[:, None]
        spin = omega * jnp.concatenate([-d[:, 1:2], d[:, 0:1], jnp.zeros_like(d[:, 2:])], -1)
        ghost = ghost + jnp.where(on_body, spin, 0.0)
    if body_spin is not None:
        off = jax.ops.segment_sum((w[..., None] * pairs.x_ij).reshape(-1, dim), seg, n_all)
        d = jnp.where(seen[:, None], off / safe, 0.0)
        turn = (body_spin[:, None] * jnp.concatenate([-d[:, 1:2], d[:, 0:1]], -1) if dim == 2
                else jnp.cross(body_spin, d))
        ghost = ghost + turn
    is_fluid = (jnp.arange(n_all) < n_fluid)[:, None]
    return jnp.where(is_fluid, v_all, ghost)


def viscosity_coefficients(pairs: Pairs, v_f, v_all, rho_f, viscosity, h, dim, kernel=None,
                           weights=None):
    """Per-pair factor c_ij of the viscous acceleration a_i = Σ_j c_ij ∇W_ij, 1/s·m^D, (N, K).

    c_ij = 2(d+2)(ν/κ) V_j (v_ij·x_ij)/(r² + 0.01H²) (SPH tutorial, Koschier et al. 2019) with
    V_j = 2 m_j/(ρ_i + ρ_j) for fluid neighbours — the symmetric mean density makes the
    pair forces m_i c_ij ∇W_ij equal and opposite, so viscosity conserves linear and angular
    momentum exactly — and V_b = Ψ_b/ρ_i for boundary samples (mirrored density), with the
    velocity ``v_all`` gives them (their own, or ``adami_wall_velocity``'s ghost velocity).

    The pair forces lie along x_ij, which is what makes the stress symmetric, μ(∇v + ∇vᵀ),
    and a rigid rotation free of viscous torque. Morris et al.'s (1997) form, pair forces
    along v_ij, has a lattice-independent response but the stress μ∇v: on the
    Taylor–Couette cylinder its profile is exact while the torque on the inner cylinder
    reads ½ + R1²/(2R2²) of the true one (0.626 measured at R2 = 2R1, 0.625 predicted),
    because it resists the rigid-rotation part of the flow; a wheel's torque needs this one.

    κ (``viscous_calibration(kernel, dim)``, 0.94–0.96) is the operator's response to
    ν∇²v in a uniform medium: dividing by it makes the effective viscosity the ν the user
    set (measured: plane Poiseuille and Taylor–Green within a few % for both kernels,
    experiments/viscous_flows.py). ``kernel=None`` leaves the raw operator (κ = 1), which
    gives κ·ν∇²v. The response on a lattice depends on the flow's direction: it is a
    fourth moment Σ x²y² W'/r³ of the neighbourhood (square lattice sheared along its
    rows: 0.68 κ with the cubic spline at H = 2dx, 0.91 κ with Wendland C2 at 3dx; the
    staggered rings of a Taylor–Couette start 0.86–1.14 κ, cubic; hexagonal lattices: κ).
    ``weights`` (N, K), optional: a factor per pair, e.g. ``isotropy.isotropy_weights``,
    which removes that direction dependence (``Config.viscosity_correction``).
    """
    if kernel is not None:
        viscosity = viscosity / viscous_calibration(kernel, dim)
    rho_i = rho_f[:, None]
    volume = jnp.where(pairs.fluid_j, 2.0 * pairs.m_j / (rho_i + pad(rho_f, 1.0)[pairs.jf]),
                       pairs.m_j / rho_i)
    v_ij = v_f[:, None, :] - v_all[pairs.j]
    vx = jnp.sum(v_ij * pairs.x_ij, -1) / (pairs.r**2 + VISCOSITY_REGULARISER * h * h)
    if weights is not None:
        vx = vx * weights
    return viscosity * 2.0 * (dim + 2) * volume * vx


def viscosity_acceleration(pairs: Pairs, v_f, v_all, rho_f, viscosity, h, dim, kernel=None,
                           weights=None):
    """ν∇²v ≈ Σ_j c_ij ∇W_ij (see ``viscosity_coefficients``), m/s², (N, D)."""
    c = viscosity_coefficients(pairs, v_f, v_all, rho_f, viscosity, h, dim, kernel=kernel,
                               weights=weights)
    return jnp.einsum("nk,nkd->nd", c, pairs.grad_w)


#: How the state equation keeps p ≥ 0: "hard" (max(·, 0): exact, with a kink at ρ = ρ0) or
#: "smooth" (a softplus of width ε in density error: C^∞, for gradients; see ``state_equation``);
#: "none" lets p go negative (tension): for flows without a free surface (periodic or closed
#: boxes: Taylor–Green, Poiseuille, the lid-driven cavity), where the clamp would let
#: particles separate into voids wherever the flow expands.
PRESSURE_CLAMPS = ("hard", "smooth", "none")
#: Default width ε of the smooth clamp, as a density-error fraction (0.1 %): a tenth of the
#: mean density error the iterative solver allows (< 1 %), so the flow changes little, and
#: wide enough that a relative parameter step of 1e-4 moves a particle's error by far less
#: than ε (see experiments/gradient_horizon.py for the measured choice).
DEFAULT_CLAMP_WIDTH = 1e-3


def state_equation(rho, stiffness, rest_density, clamp: str = "hard",
                   width: float = DEFAULT_CLAMP_WIDTH):
    """p = k(ρ/ρ0 − 1), kept ≥ 0 (no tension at the free surface), Pa, shape of ``rho``.

    ``clamp="hard"``: p = k·max(e, 0) with e = ρ/ρ0 − 1 — exact, but its derivative jumps
    at e = 0, so every particle crossing ρ0 puts a kink into a loss of the parameters.
    ``clamp="smooth"``: p = k·ε·softplus(e/ε) = k·ε·log(1 + exp(e/ε)) with ε = ``width`` (a
    density-error fraction): infinitely differentiable, ≥ 0, within k·ε·log 2 of the hard
    clamp everywhere (the largest gap, at e = 0; the gap falls as k·ε·exp(−|e|/ε) away
    from it), and equal to it as ε → 0.
    ``clamp="none"``: p = k·e, negative where ρ < ρ0 (no free surface may be present).
    """
    e = rho / rest_density - 1.0
    if clamp == "hard":
        return stiffness * jnp.maximum(e, 0.0)
    if clamp == "smooth":
        return (stiffness * width) * jax.nn.softplus(e / width)
    if clamp == "none":
        return stiffness * e
    raise ValueError(f"pressure clamp {clamp!r}: choose one of {list(PRESSURE_CLAMPS)}")
