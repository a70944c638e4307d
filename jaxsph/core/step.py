"""One time step: neighbours → density → viscosity + gravity → pressure solve (fluid ⇄ wheel)
→ integrate fluid and wheel."""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import lax

from . import physics, rigid
from .config import Config
from .pairs import build_pairs
from .solvers import BasicSESPH, IterativeSESPH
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
        n_samples = 0 if state.wheel_body is None else state.wheel_body.samples.shape[0]
        if n_samples != neighbours.n_moving:
            raise ValueError(f"the state's wheel has {n_samples} samples but the neighbour system "
                             f"expects {neighbours.n_moving}: build both with the same scenario")
        # Indices carry no gradient; keep the list's internals out of AD entirely.
        x_f, x_b = lax.stop_gradient(state.fluid.x), lax.stop_gradient(state.boundary.x)
        x_w = rigid.moving_positions(state)
        x_w = None if x_w is None else lax.stop_gradient(x_w)
        new_nbrs = neighbours.update(nbrs, x_f, x_b, x_moving=x_w) if update_neighbours else nbrs
        rebuilt = jnp.any(new_nbrs.reference_position != nbrs.reference_position)
        # The sums run over this step's pairs within H only (the list holds H + skin).
        rows, new_nbrs = neighbours.within_support(new_nbrs, x_f, x_b, x_moving=x_w)
        new_state, obs = advance(state, new_nbrs, rows, rebuilt, params)
        return new_state, new_nbrs, obs

    def advance(state: State, new_nbrs, rows, rebuilt, params: Params):
        """Everything of the step but the neighbour update (the differentiable part)."""
        fluid, walls = state.fluid, state.boundary
        wheel, body = state.wheel, state.wheel_body
        has_wheel = body is not None
        x_f = fluid.x
        if has_wheel:
            x_w = rigid.sample_positions(body, wheel.angle)
            v_w = rigid.sample_velocities(body, wheel.angle, wheel.angular_velocity)
            vol_w = body.volume
        else:
            x_w = jnp.zeros((0, dim), x_f.dtype)
            v_w, vol_w = x_w, jnp.zeros((0,), x_f.dtype)
        rho0, k = params.rest_density, params.stiffness
        mass = rho0 * config.particle_volume
        # Particle order everywhere: [fluid | wheel samples | wall samples | dummy].
        weight_all = physics.sender_weights(n_fluid, mass, jnp.concatenate([vol_w, walls.volume]),
                                            rho0)
        pairs = build_pairs(new_nbrs, x_f, jnp.concatenate([x_w, walls.x]), weight_all,
                            kernel, h, dim, rows=rows)
        dummy = jnp.zeros((1, dim), fluid.v.dtype)
        v_all = jnp.concatenate([fluid.v, v_w, walls.v, dummy])

        rho = physics.density(pairs, mass, w0)
        visc = physics.viscosity_coefficients(pairs, fluid.v, v_all, rho, params.viscosity, h, dim)
        a_visc = jnp.einsum("nk,nkd->nd", visc, pairs.grad_w)
        a_ext = a_visc + params.gravity

        zero = jnp.zeros((), x_f.dtype)
        if has_wheel:
            # Per fluid particle, the wheel samples' Σ_b Ψ_b ∇W_ib (g_w) and its moment about
            # the axle Σ_b (x_b − c) × Ψ_b ∇W_ib (t_w). They give both directions of the
            # coupling: the pressure force/torque on the wheel is m Σ_i (1+e) p_i/ρ_i² (g_w, t_w)
            # — minus what the samples do to the fluid — and a wheel turning at ω adds
            # ω·t_w to Σ_b Ψ_b v_b·∇W_ib in the predicted density.
            on_wheel, arm, g_w, t_w = physics.wheel_moments(pairs, x_f, body.axle, n_fluid,
                                                            neighbours.n_moving)
            # Viscous reaction: each sample feels −m c_ib ∇W_ib.
            f_visc = -mass * jnp.where(on_wheel[..., None], visc[..., None] * pairs.grad_w, 0.0)
            force_visc = jnp.sum(f_visc, axis=(0, 1))
            torque_visc = jnp.sum(rigid.cross_z(arm, f_visc))
            own = 1.0 + physics.BOUNDARY_PRESSURE[config.boundary_pressure]
            free = config.wheel_motion == "free"
            inertia = params.wheel_inertia
            # Axle friction is taken implicitly (at the new ω): stable for any c_f·dt/I.
            denom = inertia + dt * params.wheel_friction
            omega_n = wheel.angular_velocity
            omega_star = ((inertia * omega_n + dt * (torque_visc - params.wheel_load)) / denom
                          if free else omega_n)
            # Wheel velocities enter the divergence through ω·t_w, walls through v_walls.
            v_div = jnp.concatenate([fluid.v, jnp.zeros_like(v_w), walls.v, dummy])
        else:
            g_w = t_w = None
            force_visc = jnp.zeros((dim,), x_f.dtype)
            torque_visc = zero
            omega_star = zero
            v_div = v_all

        div_walls = physics.boundary_divergence(pairs, v_div)

        def predicted_density(v_f, omega):
            div_b = div_walls + omega * t_w if has_wheel else div_walls
            return rho + dt * physics.velocity_divergence_rate(pairs, v_f, div_b)

        def correct(v_f, omega, rho_star):
            """One pressure correction of fluid and wheel; returns the pressure used too."""
            p = physics.state_equation(rho_star, k, rho0)
            a_p = physics.pressure_acceleration(pairs, p, rho, config.boundary_pressure)
            if has_wheel and free:
                torque = mass * own * jnp.sum(p / rho**2 * t_w)
                omega = omega + dt * torque / denom
            return v_f + dt * a_p, omega, p

        if isinstance(solver, BasicSESPH):
            v_new, omega_new, p = correct(fluid.v + dt * a_ext, omega_star, rho)
            rho_report = rho
            iterations = jnp.asarray(1, jnp.int32)
        elif isinstance(solver, IterativeSESPH):
            v_star = fluid.v + dt * a_ext
            rho_star = predicted_density(v_star, omega_star)
            p0 = jnp.zeros_like(rho)

            # Each iteration's pressure only removes the remaining error, so the pressure
            # that acted over the step is the sum of the iterates (a_p is linear in p for
            # the fixed ρ_i of this step): that sum is what we store and report. The wheel
            # is corrected in the same iterations, so fluid and wheel see each other's
            # latest velocity (two-way coupling inside the pressure loop).
            def body_fn(carry):
                v_s, om, rho_s, p_sum, it = carry
                v_s, om, p = correct(v_s, om, rho_s)
                return v_s, om, predicted_density(v_s, om), p_sum + p, it + 1

            carry0 = (v_star, omega_star, rho_star, p0, jnp.asarray(0, jnp.int32))
            if solver.tolerance is None:
                carry = lax.fori_loop(0, solver.iterations, lambda _, c: body_fn(c), carry0)
            else:
                tol = solver.tolerance

                def keep_going(carry):
                    rho_s, it = carry[2], carry[4]
                    err = jnp.mean(jnp.maximum(rho_s / rho0 - 1.0, 0.0))
                    return (it < solver.iterations) & ((it == 0) | (err > tol))

                carry = lax.while_loop(keep_going, body_fn, carry0)
            v_new, omega_new, rho_report, p, iterations = carry
        else:  # pragma: no cover - get_solver only hands out the two above
            raise TypeError(f"unsupported solver {solver!r}")

        x_new = x_f + dt * v_new
        # Time from the integer step count: no float32 drift over long runs.
        t_new = (state.step + 1).astype(state.time.dtype) * dt
        if has_wheel:
            # a_p is linear in p for this step's ρ_i: the summed pressure gives the step's
            # pressure force and torque exactly.
            pr = p / rho**2
            force_p = mass * own * jnp.sum(pr[:, None] * g_w, axis=0)
            torque_p = mass * own * jnp.sum(pr * t_w)
            new_wheel = rigid.WheelState(angle=wheel.angle + dt * omega_new,
                                         angular_velocity=omega_new)
            wheel_angle = new_wheel.angle
        else:
            force_p, torque_p, new_wheel, wheel_angle = jnp.zeros((dim,), x_f.dtype), zero, None, zero
        err = rho_report / rho0 - 1.0
        speed2 = jnp.sum(v_new * v_new, -1)
        obs = Observables(
            time=t_new,
            density_error_mean=jnp.mean(jnp.maximum(err, 0.0)),
            density_error_max=jnp.max(err),
            kinetic_energy=0.5 * mass * jnp.sum(speed2),
            max_speed=jnp.sqrt(jnp.max(speed2)),
            iterations=iterations,
            neighbour_overflow=new_nbrs.did_buffer_overflow,
            neighbour_rebuilt=rebuilt,
            finite=(jnp.all(jnp.isfinite(x_new)) & jnp.all(jnp.isfinite(v_new))
                    & jnp.isfinite(omega_new)),
            in_domain=jnp.all((x_new > box_lo) & (x_new < box_hi)),
            wheel_angle=wheel_angle,
            wheel_angular_velocity=omega_new if has_wheel else zero,
            wheel_torque=torque_p + torque_visc,
            wheel_torque_pressure=torque_p,
            wheel_torque_viscous=torque_visc,
            wheel_force=force_p + force_visc,
        )
        new_fluid = dataclasses.replace(fluid, x=x_new, v=v_new, rho=rho, p=p)
        new_state = dataclasses.replace(state, fluid=new_fluid, time=t_new,
                                        step=state.step + 1, wheel=new_wheel)
        return new_state, obs

    if checkpoint:
        advance = jax.checkpoint(advance)
    return step
