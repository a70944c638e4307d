"""Boundary samples with a pressure of their own, extrapolated from the fluid: the
generalized wall boundary condition of Adami, Hu & Adams (2012, "A generalized wall
boundary condition for smoothed particle hydrodynamics", J. Comput. Phys. 231, 7057–7075),
``Config.boundary_pressure = 'adami'``.

Each wall or wheel sample b takes (their eq. 27)

    p_b = Σ_f p_f W_bf / Σ_f W_bf  +  (g − a_b)·Σ_f ρ_f (x_b − x_f) W_bf / Σ_f W_bf,

the Shepard mean of the fluid pressure within H of it plus the head between that fluid
and the sample (gravity g, and the sample's own acceleration a_b), and the fluid feels it
through the symmetric pair term −Σ_b Ψ_b (p_i + p_b)/ρ_i² ∇W_ib. The paper's ρ_b (from the
state equation) is taken as the mirrored ρ_i, as the viscous term already does: this keeps
the pressure term linear in p for the step's fixed ρ_i, which the iterative solver needs
(its pressure is a sum of increments, see ``solvers.IterativeSESPH``), and differs from
the paper's by (p_b/k)² ~ 1e-4.

How it enters the step: p_b is linear in the fluid pressure plus a head that does not
depend on it. The pressure loop's increments take the linear part only (``sample_pressure``,
one scatter per iteration); the head acts once per step, before the loop, as the
acceleration ``pair_acceleration(head)`` that joins gravity and viscosity in v* (the
solver then sees it, and the step's total is exactly the rule above with the summed p).

The sample's acceleration: 0 for walls (they are at rest or slide at constant velocity);
for the wheel the centripetal −ω_n²(x_b − c) at the step's start. The angular
acceleration's α ẑ × (x_b − c) is left out: α is what the step solves for (|α r| ≲ 1 m/s²
against g in the waterwheel's spin-up, 0 for a prescribed wheel).

Forces on the wheel are the reactions of the same pair terms (``sample_moments``: per
sample, Σ_i (m/ρ_i²) Ψ_b∇W_ib and its moment), so the fluid + wheel momentum balance stays
exact; walls take theirs as before (``run.loads``).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .pairs import Pairs
from .physics import sample_shepard
from .pytree import pytree_dataclass, static_field
from .rigid import cross_z

__all__ = ["WallPressure", "wall_pressure", "pair_acceleration", "sample_moments",
           "sample_accelerations"]


@pytree_dataclass
class WallPressure:
    """One step's extrapolation of the fluid pressure to the boundary samples.

    Attributes:
        weights: (N, K) W_ib / Σ_f W_fb on the rows of boundary neighbours (the Shepard
            weight of fluid i in sample b's mean), 0 for fluid neighbours and padding.
        head: (N + M + 1,) per list index, (g − a_b)·Σ_f ρ_f (x_b − x_f) W_bf / Σ_f W_bf,
            Pa; 0 on fluid rows, the dummy row and samples without fluid within H.
        n_all: N + M + 1, the list's length (static).
    """

    weights: jax.Array
    head: jax.Array
    n_all: int = static_field()

    def sample_pressure(self, pairs: Pairs, p_f):
        """(N + M + 1,) Σ_f p_f W_bf / Σ_f W_bf on the sample rows (0 elsewhere), Pa, of the
        fluid pressure ``p_f`` (N,), Pa: the part of p_b linear in p."""
        return jax.ops.segment_sum((self.weights * p_f[:, None]).reshape(-1),
                                   pairs.j.reshape(-1), self.n_all)


def wall_pressure(pairs: Pairs, rho_f, gravity, accel_all) -> WallPressure:
    """The ``WallPressure`` of a step.

    Args:
        pairs: the step's ``Pairs`` (order [fluid | wheel samples | walls | dummy]).
        rho_f: (N,) the step's fluid density, kg/m^D.
        gravity: (D,) m/s².
        accel_all: (N + M + 1, D) each sample's acceleration a_b, m/s², by list index
            (``sample_accelerations``; fluid rows are not read).
    """
    n_all = accel_all.shape[0]
    dim = accel_all.shape[1]
    w, den = sample_shepard(pairs, n_all)
    seg = pairs.j.reshape(-1)
    safe = jnp.where(den > 0, den, 1.0)
    # x_b − x_f = −x_ij on the row of fluid i (the minimum image if periodic)
    moment = jax.ops.segment_sum((-(rho_f[:, None] * w)[..., None] * pairs.x_ij)
                                 .reshape(-1, dim), seg, n_all)
    head = jnp.sum((gravity - accel_all) * moment, axis=-1) / safe
    return WallPressure(weights=w / safe[pairs.j], head=head, n_all=n_all)


def pair_acceleration(pairs: Pairs, p_all, rho_f):
    """−Σ_b Ψ_b p_b/ρ_i² ∇W_ib, m/s², (N, D): the samples' pressures ``p_all``
    (N + M + 1,), Pa (0 on fluid rows), acting on the fluid."""
    return -jnp.einsum("nk,nkd->nd", p_all[pairs.j], pairs.m_grad_w) / rho_f[:, None] ** 2


def sample_moments(pairs: Pairs, rho_f, mass, on_wheel, arm, lo: int, n: int):
    """Per wheel sample (list indices lo … lo + n − 1), the force per unit of its
    pressure, G_b = Σ_i (m/ρ_i²) Ψ_b ∇W_ib, (n, D), N/Pa (per unit depth in 2D), and its
    moment about the axle, T_b = ((x_b − c) × G_b)_z, (n,), N·m/Pa: a pressure p_b on the
    samples pushes the body with Σ_b p_b G_b and turns it with Σ_b p_b T_b. ``on_wheel``
    (N, K) and ``arm`` (N, K, D) = x_b − c are ``coupling.wheel_moments``'."""
    on = on_wheel[..., None]
    per_pair = jnp.where(on, (mass / rho_f[:, None, None] ** 2) * pairs.m_grad_w, 0.0)
    seg = jnp.where(on_wheel, pairs.j - lo, n).reshape(-1)  # others → a spare row
    dim = per_pair.shape[-1]
    g = jax.ops.segment_sum(per_pair.reshape(-1, dim), seg, n + 1)[:-1]
    t = jax.ops.segment_sum(cross_z(arm, per_pair).reshape(-1), seg, n + 1)[:-1]
    return g, t


def sample_accelerations(n_fluid: int, x_w, axle, omega, n_walls: int):
    """(N + M + 1, D) a_b by list index: −ω²(x_b − c) on the wheel's samples ``x_w``
    (M_w, D) turning at ``omega`` rad/s about z through ``axle``, 0 elsewhere, m/s²."""
    dim = x_w.shape[1]
    arm = x_w - axle
    spin = -(omega ** 2) * jnp.concatenate([arm[:, :2], jnp.zeros_like(arm[:, 2:])], -1)
    return jnp.concatenate([jnp.zeros((n_fluid, dim), x_w.dtype), spin.astype(x_w.dtype),
                            jnp.zeros((n_walls + 1, dim), x_w.dtype)])
