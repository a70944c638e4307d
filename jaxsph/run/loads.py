"""Loads of the fluid on the walls and on the wheel, read from one state: the pressure and
viscous forces on the boundary samples and their torque about a point.

The run's observables carry the wheel's loads every step; the walls' are not summed in the
step (they cost a scatter over every pair and nobody differentiates them), so this module
re-evaluates them from a saved state, e.g. the outer cylinder of ``taylor_couette`` (whose
torque must be equal and opposite to the inner one's in a steady flow), or a tank wall's
net force. The forces are the reactions of the same pair terms the step uses: pressure
m_i((1 + e)p_i + p_b)/ρ_i² Ψ_b∇W_ib (e of ``physics.BOUNDARY_PRESSURE``; p_b the sample's
own pressure with 'adami', ``core.wall_pressure``, else 0) with the state's ρ and p
(those that acted in the step that produced it), at the state's positions; viscosity
−m_i a_ib exactly as the next step applies it (the state's positions and velocities, the
density summed there) (c_ib∇W_ib of ``physics.viscosity_coefficients``, ghost velocities as
configured).
"""
from __future__ import annotations

import functools

import numpy as np

import jax
import jax.numpy as jnp

from ..core import coupling, physics, wall_pressure
from ..core.pairs import build_pairs
from ..core.rigid import cross_z
from ..core.step import viscous_coefficients

__all__ = ["boundary_loads"]


def boundary_loads(case, state=None, params=None, about=None) -> dict:
    """Pressure and viscous loads of the fluid on the wheel's samples and on the walls.

    Args:
        case: the ``Case`` (its config and neighbour system).
        state: the ``State`` to read (default ``case.state``); its fluid ρ and p are those
            that acted in the step that produced it (the pressure loads use them).
        params: ``Params`` (default ``case.params``).
        about: (D,) the point torques are taken about, m (default the wheel's axle, or the
            origin without a wheel).

    Returns a dict with, for ``"wheel"`` and ``"walls"``, a dict of ``force_pressure``,
    ``force_viscous`` ((D,) N, per unit depth in 2D), ``torque_pressure``,
    ``torque_viscous`` and ``torque`` (the z component about ``about``, N·m, per unit depth
    in 2D); numpy values. The wheel's entries are what the step's observables hold
    (``wheel_force``, ``wheel_torque``) when evaluated on the same state.
    """
    state = case.state if state is None else state
    params = case.params if params is None else params
    config, system = case.config, case.neighbour_system
    x_w, _ = coupling.sample_kinematics(state.wheel_body, state.wheel)
    nbrs = system.allocate(state.fluid.x, state.boundary.x, x_moving=x_w)
    if about is None:
        about = state.wheel_body.axle if state.wheel_body.n_samples else np.zeros(config.dim)
    sums = _loads(config, system, state, nbrs, params, jnp.asarray(about, state.fluid.x.dtype))
    return {name: {k: (float(v) if k.startswith("torque") else np.asarray(v))
                   for k, v in part.items()} for name, part in sums.items()}


@functools.partial(jax.jit, static_argnums=(0, 1))
def _loads(config, system, state, nbrs, params, about):
    """The sums of ``boundary_loads`` (one compiled function per config and system)."""
    dim, h, kernel = config.dim, config.support_radius, config.kernel
    fluid, walls, wheel, body = state.fluid, state.boundary, state.wheel, state.wheel_body
    x_w, v_w = coupling.sample_kinematics(body, wheel)
    rows, nbrs = system.within_support(nbrs, fluid.x, walls.x, x_moving=x_w)
    n_fluid, n_moving = fluid.x.shape[0], body.n_samples
    rho0 = params.rest_density
    mass = rho0 * config.particle_volume
    weight_all = physics.sender_weights(n_fluid, mass,
                                        jnp.concatenate([body.volume, walls.volume]), rho0)
    pairs = build_pairs(nbrs, fluid.x, jnp.concatenate([x_w, walls.x]), weight_all, kernel, h,
                        dim, rows=rows, period=getattr(system, "period", None))
    dummy = jnp.zeros((1, dim), fluid.v.dtype)
    v_all = jnp.concatenate([fluid.v, v_w, walls.v, dummy])
    with jax.ensure_compile_time_eval():
        w0 = float(kernel.value(0.0, h, dim))
    rho = physics.density(pairs, mass, w0)  # as the next step's viscous term sees it
    c = viscous_coefficients(config, pairs, fluid.v, v_all, rho, params.viscosity,
                             wheel.angular_velocity, n_moving)
    a_visc = c[..., None] * pairs.grad_w
    own = 1.0 + physics.BOUNDARY_PRESSURE[config.boundary_pressure]
    pr = own * fluid.p / fluid.rho**2
    f_p = mass * pr[:, None, None] * pairs.m_grad_w   # on neighbour j from fluid i
    if config.boundary_pressure in physics.EXTRAPOLATED_PRESSURE:
        # the samples' own pressure, of the state's p with its head (as the step takes it)
        accel = wall_pressure.sample_accelerations(n_fluid, x_w, body.axle,
                                                   wheel.angular_velocity, walls.x.shape[0])
        wall = wall_pressure.wall_pressure(pairs, fluid.rho, params.gravity, accel)
        p_b = wall.sample_pressure(pairs, fluid.p) + wall.head
        f_p = f_p + (mass * p_b[pairs.j] / fluid.rho[:, None] ** 2)[..., None] * pairs.m_grad_w
    f_v = -mass * a_visc
    x_j = fluid.x[:, None, :] - pairs.x_ij  # the neighbour's image next to i
    arm = x_j - about
    out = {}
    for name, lo, hi in (("wheel", n_fluid, n_fluid + n_moving),
                         ("walls", n_fluid + n_moving, n_fluid + n_moving + walls.x.shape[0])):
        on = ((pairs.j >= lo) & (pairs.j < hi))[..., None]
        fp, fv = jnp.where(on, f_p, 0.0), jnp.where(on, f_v, 0.0)
        tp, tv = jnp.sum(cross_z(arm, fp)), jnp.sum(cross_z(arm, fv))
        out[name] = {"force_pressure": jnp.sum(fp, axis=(0, 1)),
                     "force_viscous": jnp.sum(fv, axis=(0, 1)),
                     "torque_pressure": tp, "torque_viscous": tv, "torque": tp + tv}
    return out
