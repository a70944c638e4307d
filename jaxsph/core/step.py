"""One time step: neighbours → pairs → density → viscosity + gravity → pressure solve
(``config.solver``, fluid ⇄ wheel) → integrate fluid and wheel → observables.

The step knows no solver and no wheel: the solver owns the pressure loop
(``solvers.PressureProblem``), and ``coupling`` owns every rigid-body term (a case without a
wheel carries the empty body, whose terms ``coupling`` leaves out statically)."""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import lax

from . import coupling, physics, rigid
from .config import Config
from .pairs import build_pairs
from .solvers import PressureProblem, PressureResult
from .state import Observables, Params, State


def make_step(config: Config, neighbours, update_neighbours: bool = True,
              checkpoint: bool = False):
    """Return ``step(state, nbrs, params) -> (state, nbrs, Observables)``, pure and jit-able.

    ``update_neighbours=False`` keeps the given list as is (for profiling the neighbour
    search share only: results are wrong once particles move past the skin).
    ``checkpoint=True`` rematerialises the physics of the step in reverse mode but not
    the neighbour update: the list is integer data the backward pass only reads, and
    rebuilding it again would cost about half a step.
    """
    dim, h, dt = config.dim, config.support_radius, config.dt
    kernel, solver = config.kernel, config.solver
    n_fluid = neighbours.n_fluid
    with jax.ensure_compile_time_eval():  # a constant, even when built under an outer jit
        w0 = float(kernel.value(0.0, h, dim))
    box_lo = neighbours.origin
    box_hi = neighbours.origin + neighbours.box

    def step(state: State, nbrs, params: Params):
        if state.wheel_body.n_samples != neighbours.n_moving:
            raise ValueError(f"the state's wheel has {state.wheel_body.n_samples} samples but the "
                             f"neighbour system expects {neighbours.n_moving}: build both with "
                             "the same scenario")
        # Indices carry no gradient; keep the list's internals out of AD entirely.
        x_f, x_b = lax.stop_gradient(state.fluid.x), lax.stop_gradient(state.boundary.x)
        x_w = lax.stop_gradient(rigid.moving_positions(state))
        new_nbrs = neighbours.update(nbrs, x_f, x_b, x_moving=x_w) if update_neighbours else nbrs
        rebuilt = jnp.any(new_nbrs.reference_position != nbrs.reference_position)
        # The sums run over this step's pairs within H only (the list holds H + skin).
        rows, new_nbrs = neighbours.within_support(new_nbrs, x_f, x_b, x_moving=x_w)
        new_state, obs = advance(state, new_nbrs, rows, rebuilt, params)
        return new_state, new_nbrs, obs

    def advance(state: State, new_nbrs, rows, rebuilt, params: Params):
        """Everything of the step but the neighbour update (the differentiable part)."""
        fluid, walls, wheel, body = state.fluid, state.boundary, state.wheel, state.wheel_body
        x_w, v_w = coupling.sample_kinematics(body, wheel)
        rho0 = params.rest_density
        mass = rho0 * config.particle_volume
        # Particle order everywhere: [fluid | wheel samples | wall samples | dummy].
        weight_all = physics.sender_weights(n_fluid, mass,
                                            jnp.concatenate([body.volume, walls.volume]), rho0)
        pairs = build_pairs(new_nbrs, fluid.x, jnp.concatenate([x_w, walls.x]), weight_all,
                            kernel, h, dim, rows=rows)
        dummy = jnp.zeros((1, dim), fluid.v.dtype)
        v_all = jnp.concatenate([fluid.v, v_w, walls.v, dummy])

        rho = physics.density(pairs, mass, w0)
        visc = physics.viscosity_coefficients(pairs, fluid.v, v_all, rho, params.viscosity, h, dim)
        a_ext = jnp.einsum("nk,nkd->nd", visc, pairs.grad_w) + params.gravity
        rigid_body = coupling.couple(body, wheel, pairs, visc, fluid.x, mass, params, dt,
                                     config.boundary_pressure, config.wheel_motion)
        # The wheel's sample velocities enter the divergence through ω·t_w (the body
        # updates ω inside the pressure loop), the walls' through their own velocity.
        v_walls = jnp.concatenate([fluid.v, jnp.zeros_like(v_w), walls.v, dummy])
        problem = PressureProblem(
            pairs=pairs, rho=rho, v_star=fluid.v + dt * a_ext,
            div_walls=physics.boundary_divergence(pairs, v_walls), stiffness=params.stiffness,
            rest_density=rho0, body=rigid_body, dt=dt, boundary_pressure=config.boundary_pressure)
        result = solver.solve(problem)

        x_new = fluid.x + dt * result.v
        # Time from the integer step count: no float32 drift over long runs.
        t_new = (state.step + 1).astype(state.time.dtype) * dt
        new_wheel = rigid_body.advance(wheel, result.omega)
        obs = _observables(result, rigid_body, rho, x_new, t_new, new_wheel, mass, rho0,
                           new_nbrs, rebuilt, box_lo, box_hi)
        new_fluid = dataclasses.replace(fluid, x=x_new, v=result.v, rho=rho, p=result.p)
        new_state = dataclasses.replace(state, fluid=new_fluid, time=t_new,
                                        step=state.step + 1, wheel=new_wheel)
        return new_state, obs

    if checkpoint:
        advance = jax.checkpoint(advance)
    return step


def _observables(result: PressureResult, body: coupling.RigidCoupling, rho, x_new, t_new,
                 wheel, mass, rho0, nbrs, rebuilt, box_lo, box_hi) -> Observables:
    """The per-step ``Observables`` of a finished step (see there for units)."""
    v_new = result.v
    force_p, torque_p = body.pressure_force_torque(result.p, rho)
    err = result.rho / rho0 - 1.0
    speed2 = jnp.sum(v_new * v_new, -1)
    return Observables(
        time=t_new,
        density_error_mean=jnp.mean(jnp.maximum(err, 0.0)),
        density_error_max=jnp.max(err),
        kinetic_energy=0.5 * mass * jnp.sum(speed2),
        max_speed=jnp.sqrt(jnp.max(speed2)),
        iterations=result.iterations,
        neighbour_overflow=nbrs.did_buffer_overflow,
        neighbour_rebuilt=rebuilt,
        finite=(jnp.all(jnp.isfinite(x_new)) & jnp.all(jnp.isfinite(v_new))
                & jnp.isfinite(result.omega)),
        in_domain=jnp.all((x_new > box_lo) & (x_new < box_hi)),
        wheel_angle=wheel.angle,
        wheel_angular_velocity=wheel.angular_velocity,
        wheel_torque=torque_p + body.torque_visc,
        wheel_torque_pressure=torque_p,
        wheel_torque_viscous=body.torque_visc,
        wheel_force=force_p + body.force_visc,
    )
