"""One time step: neighbours → pairs → density → viscosity + gravity → pressure solve
(``config.solver``, fluid ⇄ wheel) → integrate fluid and wheel → observables.

The step knows no solver and no wheel: the solver owns the pressure loop
(``solvers.PressureProblem``), and ``coupling`` owns every rigid-body term (a case without a
wheel carries the empty body, whose terms ``coupling`` leaves out statically)."""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import coupling, isotropy, open_boundary as open_boundary_, physics, probes as probes_
from . import body_coupling, contact as contact_, rigid, shifting, transport
from . import wall_pressure as wall_pressure_
from .checkpoints import checkpoint_scheme
from .config import Config, adaptive_dt
from .pairs import build_pairs
from .periodic import wrap_positions
from .solvers import PressureProblem, PressureResult
from .state import Observables, Params, State


def make_step(config: Config, neighbours, update_neighbours: bool = True,
              checkpoint=False):
    """Return ``step(state, nbrs, params, t_stop=None) -> (state, nbrs, Observables)``,
    pure and jit-able.

    ``update_neighbours=False`` keeps the given list as is (for profiling the neighbour
    search share only: results are wrong once particles move past the skin).
    ``checkpoint``: a ``core.checkpoints`` scheme (or True/False, or 'step'/'nested'); any
    but ``NoCheckpoint()`` (False) rematerialises the physics of the step in reverse mode
    but not the neighbour update: the list is integer data the backward pass only reads,
    and rebuilding it again would cost about half a step.

    With ``config.time_step='adaptive'`` each step takes ``config.adaptive_dt`` of the
    state at its start (deterministic: a resumed run repeats it bit for bit), the time
    advances by compensated summation (``State.time_residual``) and the observables hold
    each step's ``time_step``. ``t_stop`` (s, a scalar of
    the time's dtype; adaptive only) ends the run exactly there: the step that would pass
    it is shortened to land on it (the one before it halved when less than two steps are
    left, so that no sliver of a step remains), and later steps do nothing (``time_step``
    0, state and list unchanged). The adaptive dt depends on the flow's largest speed, a
    non-smooth function of the state: differentiating through it raises ValueError.

    With ``config.probes`` the observables also hold the probes' readings of the state at
    the end of each step (``Observables.probe_*``; ``core.probes.probe_readings``), computed
    inside the checkpointed part, so reverse mode keeps no (probes × particles) matrix.
    """
    dim, h = config.dim, config.support_radius
    kernel, solver = config.kernel, config.solver
    adaptive = config.adaptive
    n_fluid = neighbours.n_fluid
    with jax.ensure_compile_time_eval():  # a constant, even when built under an outer jit
        w0 = float(kernel.value(0.0, h, dim))
    box_lo = neighbours.origin
    box_hi = neighbours.origin + neighbours.box
    # Periodic axes: pairs take the minimum image, positions are wrapped into the period
    # after each step, and a particle cannot leave the domain along them.
    period = getattr(neighbours, "period", None)
    if period is not None:
        open_axis = np.asarray(period) == 0
        box_lo = np.where(open_axis, box_lo, -np.inf)
        box_hi = np.where(open_axis, box_hi, np.inf)
    probes = config.probes
    ob = config.open_boundary

    def step(state: State, nbrs, params: Params, t_stop=None):
        n_free = 0 if state.bodies is None else state.bodies.n_samples
        if state.wheel_body.n_samples + n_free != neighbours.n_moving:
            raise ValueError(f"the state's wheel and free bodies have "
                             f"{state.wheel_body.n_samples + n_free} samples but the neighbour "
                             f"system expects {neighbours.n_moving}: build both with the same "
                             "scenario")
        if n_free and config.boundary_pressure in physics.EXTRAPOLATED_PRESSURE:
            raise ValueError(f"boundary_pressure={config.boundary_pressure!r} is not built for "
                             "free bodies (their samples' pressure would need the bodies' "
                             "accelerations): use 'akinci' (the default) or 'mirror'")
        if not adaptive:
            if t_stop is not None:
                raise ValueError("t_stop is for time_step='adaptive' runs: a fixed-step run "
                                 "ends after its number of steps")
            # Time from the integer step count: no float32 drift over long runs.
            t_new = (state.step + 1).astype(state.time.dtype) * config.dt
            return take(state, nbrs, params, config.dt, t_new, state.time_residual)
        dt, t_new, residual, idle = _adaptive_clock(config, state, params, t_stop)
        if idle is None:
            return take(state, nbrs, params, dt, t_new, residual)
        # Past t_stop: skip the whole step (neighbour search included), not compute and drop.
        shapes = jax.eval_shape(take, state, nbrs, params, dt, t_new, residual)
        return lax.cond(idle, lambda *_: _idle(state, nbrs, shapes),
                        take, state, nbrs, params, dt, t_new, residual)

    def take(state: State, nbrs, params: Params, dt, t_new, residual):
        """One step of length ``dt`` (s) ending at time ``t_new`` (residual ``residual``)."""
        # Indices carry no gradient; keep the list's internals out of AD entirely.
        x_f, x_b = lax.stop_gradient(state.fluid.x), lax.stop_gradient(state.boundary.x)
        x_w = lax.stop_gradient(rigid.moving_positions(state))
        new_nbrs = neighbours.update(nbrs, x_f, x_b, x_moving=x_w) if update_neighbours else nbrs
        rebuilt = jnp.any(new_nbrs.reference_position != nbrs.reference_position)
        # The sums run over this step's pairs within H only (the list holds H + skin).
        rows, new_nbrs = neighbours.within_support(new_nbrs, x_f, x_b, x_moving=x_w)
        new_state, obs, extra = advance(state, new_nbrs, rows, rebuilt, params, dt, t_new)
        new_state = dataclasses.replace(new_state, time=t_new, time_residual=residual)
        obs = dataclasses.replace(obs, time=t_new)
        if adaptive:
            extra = {**extra, "time_step": jnp.asarray(dt, t_new.dtype)}
        if extra:  # the optional observables: the adaptive dt, probes, open boundaries' flows
            obs = dataclasses.replace(obs, **extra)
        return new_state, new_nbrs, obs

    def advance(state: State, new_nbrs, rows, rebuilt, params: Params, dt, t_new):
        """Everything of the step but the neighbour update (the differentiable part):
        (state, ``Observables``, the optional observables of the probes and the open
        boundaries — {} without either); the state's and observables' time are set by
        ``take`` (``t_new``, the step's end, places the prescribed bodies)."""
        fluid, walls, wheel, body = state.fluid, state.boundary, state.wheel, state.wheel_body
        bodies, density_b = state.bodies, params.body_density
        x_w, v_w = coupling.sample_kinematics(body, wheel)
        rho0 = params.rest_density
        mass = rho0 * config.particle_volume
        # Particle order everywhere: [fluid | wheel samples | free bodies' samples |
        # wall samples | dummy] (no free bodies: exactly the ops without them).
        x_move, v_move, vol_move, body_spin = x_w, v_w, body.volume, None
        if bodies is not None:
            x_fb, v_fb = bodies.sample_positions(), bodies.sample_velocities()
            x_move, v_move = jnp.concatenate([x_w, x_fb]), jnp.concatenate([v_w, v_fb])
            vol_move = jnp.concatenate([body.volume, bodies.volume])
            if config.wall_viscosity == "adami":  # the ghosts turn with their own body
                w_b = bodies.angular_velocity[bodies.owner]
                before = jnp.zeros((n_fluid + body.n_samples,) + w_b.shape[1:], w_b.dtype)
                after = jnp.zeros((walls.x.shape[0] + 1,) + w_b.shape[1:], w_b.dtype)
                body_spin = jnp.concatenate([before, w_b, after])
        weight_all = physics.sender_weights(n_fluid, mass,
                                            jnp.concatenate([vol_move, walls.volume]), rho0)
        pairs = build_pairs(new_nbrs, fluid.x, jnp.concatenate([x_move, walls.x]), weight_all,
                            kernel, h, dim, rows=rows, period=period)
        dummy = jnp.zeros((1, dim), fluid.v.dtype)
        v_all = jnp.concatenate([fluid.v, v_move, walls.v, dummy])

        rho = physics.density(pairs, mass, w0)
        # the coupling reuses these same c_ij
        visc = viscous_coefficients(config, pairs, fluid.v, v_all, rho, params.viscosity,
                                    wheel.angular_velocity, body.n_samples, body_spin=body_spin)
        a_ext = jnp.einsum("nk,nkd->nd", visc, pairs.grad_w) + params.gravity
        if ob is not None:  # static: the inflow's hydrostatic head, beside gravity
            a_ext = a_ext + open_boundary_.inlet_head_acceleration(
                ob, pairs, fluid.kind, fluid.x, rho, params.gravity, rho0)
        if config.transport_velocity:  # static: off, the step has exactly the ops it had
            # Transport velocity (Adami et al. 2013): the particles will move with
            # ṽ = v_new + dv; the momentum gains (1/ρ)∇·(ρ v ⊗ dv), fluid pairs only.
            dv_transport, a_transport = transport.transport_correction(
                pairs, fluid.v, rho, config.transport_velocity * params.stiffness, dt)
            a_ext = a_ext + a_transport
        wall = None
        if config.boundary_pressure in physics.EXTRAPOLATED_PRESSURE:  # static
            # The samples' pressure (Adami et al. 2012): its head acts once, here, beside
            # gravity; its part linear in p acts with each pressure iterate (the solver).
            accel = wall_pressure_.sample_accelerations(n_fluid, x_w, body.axle,
                                                        wheel.angular_velocity, walls.x.shape[0])
            wall = wall_pressure_.wall_pressure(pairs, rho, params.gravity, accel)
            a_ext = a_ext + wall_pressure_.pair_acceleration(pairs, wall.head, rho)
        rigid_body = coupling.couple(body, wheel, pairs, visc, fluid.x, mass, params, dt,
                                     config.boundary_pressure, config.wheel_motion,
                                     period=period, wall=wall, rho=rho)
        solver_body = rigid_body
        if bodies is not None:  # static
            walls_c = bodies.wall_contacts
            force_c, torque_c, wheel_c = contact_.body_contacts(
                bodies, x_fb, v_fb, walls.x[walls_c], walls.v[walls_c],
                wheel_x=x_w if body.n_samples else None, wheel_v=v_w, wheel_axle=body.axle,
                distance=config.dx)
            if body.n_samples and rigid_body.free:  # the bodies push the wheel round too
                rigid_body = dataclasses.replace(
                    rigid_body,
                    omega_star=rigid_body.omega_star + dt * wheel_c / rigid_body.inertia_friction)
            free = body_coupling.couple_free(bodies, density_b, pairs, visc, fluid.x, mass,
                                             params.gravity, dt, config.boundary_pressure,
                                             n_fluid + body.n_samples, (force_c, torque_c),
                                             period=period)
            solver_body = body_coupling.JointCoupling(wheel=rigid_body, free=free)
        # The moving samples' velocities enter the divergence through the bodies' motion
        # (ω·t_w; V·g + ω·t: updated inside the pressure loop), the walls' through their own.
        v_walls = jnp.concatenate([fluid.v, jnp.zeros_like(v_move), walls.v, dummy])
        problem = PressureProblem(
            pairs=pairs, rho=rho, v_star=fluid.v + dt * a_ext,
            div_walls=physics.boundary_divergence(pairs, v_walls), stiffness=params.stiffness,
            rest_density=rho0, body=solver_body, dt=dt, boundary_pressure=config.boundary_pressure,
            pressure_clamp=config.pressure_clamp, clamp_width=config.pressure_clamp_width,
            adjoint=config.adjoint, wall=wall, mass=mass, p_previous=fluid.p)
        result = solver.solve(problem)
        new_bodies = None
        if bodies is not None:  # static: the loop's "ω" was (ω_wheel, (V, ω_bodies))
            omega_wheel, (v_b, w_b) = result.omega
            result = dataclasses.replace(result, omega=omega_wheel)
            new_bodies = bodies.advanced(v_b, w_b, density_b, dt, t_new)

        x_moved, v_new = fluid.x + dt * result.v, result.v
        if config.transport_velocity:
            x_moved = x_moved + dt * dv_transport
        if config.shifting:  # static: a run without shifting has exactly the ops it had
            x_moved, v_new = shifting.shift(pairs, x_moved, v_new, v_all, config.shifting, h,
                                            mass, w0, rho0)
            result = dataclasses.replace(result, v=v_new)
        x_new = wrap_positions(x_moved, neighbours.origin, period)
        kind, extra = fluid.kind, {}  # the optional observables
        if ob is not None:  # static: a closed case has exactly the ops it had
            # the buffers' motion is prescribed, then the particles change kinds
            x_new, v_new = open_boundary_.prescribe(ob, kind, fluid.x, fluid.v, x_new,
                                                    result.v, dt, params.inflow_speed,
                                                    params.gravity)
            kind, x_new, v_new, moved = open_boundary_.transitions(ob, kind, x_new, v_new,
                                                                   params.inflow_speed)
            result = dataclasses.replace(result, v=v_new)
            extra = {"open_mass_in": moved.n_in.astype(mass.dtype) * mass,
                     "open_mass_out": moved.n_out.astype(mass.dtype) * mass,
                     "open_mass_back": moved.n_back.astype(mass.dtype) * mass,
                     "open_spare_exhausted": moved.spare_exhausted}
        if new_bodies is not None:
            force_p, torque_p = free.pressure_force_torque(result.p, rho)
            extra.update(body_position=new_bodies.position, body_velocity=new_bodies.velocity,
                         body_orientation=new_bodies.orientation,
                         body_angular_velocity=new_bodies.angular_velocity,
                         body_force=force_p + free.force_visc,
                         body_torque=torque_p + free.torque_visc, body_contact_force=force_c)
        new_wheel = rigid_body.advance(wheel, result.omega)
        obs = _observables(result, rigid_body, rho, x_new, state.time, new_wheel, mass, rho0,
                           new_nbrs, rebuilt, box_lo, box_hi,
                           problem.sample_pressure(result.p) if body.n_samples else None,
                           fluid_only=None if ob is None else kind == open_boundary_.FLUID)
        if new_bodies is not None:
            obs = dataclasses.replace(obs, finite=obs.finite & jnp.all(
                jnp.isfinite(new_bodies.position)) & jnp.all(jnp.isfinite(new_bodies.velocity)))
        new_fluid = dataclasses.replace(fluid, x=x_new, v=result.v, rho=rho, p=result.p,
                                        kind=kind)
        new_state = dataclasses.replace(state, fluid=new_fluid, step=state.step + 1,
                                        wheel=new_wheel, bodies=new_bodies)
        if probes is not None:
            # What the frame of this step stores: x_new, v_new, and the ρ and p that acted.
            extra.update(probes_.probe_readings(probes, kernel, h, config.dx, x_new,
                                                result.v, rho, result.p, mass,
                                                period=period))
        return new_state, obs, extra

    if checkpoint_scheme(checkpoint).rematerialises_step:
        advance = jax.checkpoint(advance)
    return step


def viscous_coefficients(config: Config, pairs, v_f, v_all, rho, viscosity, omega,
                         n_moving: int, body_spin=None):
    """The step's viscous pair factors c_ij (N, K) (``physics.viscosity_coefficients``) under
    ``config``'s rules: walls and wheel show their no-slip ghost velocity (or, with
    wall_viscosity='sample', their own; the wheel's ghost about its rotation ``omega``,
    rad/s, over its ``n_moving`` samples; the free bodies' about their own ω, ``body_spin``
    per row as ``physics.adami_wall_velocity`` takes it), and the isotropic pair weights
    when viscosity_correction='isotropic'. ``v_all``: (N + M + 1, D) velocities, m/s."""
    n_fluid = v_f.shape[0]
    h, dim = config.support_radius, config.dim
    v_visc = (physics.adami_wall_velocity(pairs, v_f, v_all, n_fluid, omega=omega,
                                          n_moving=n_moving, body_spin=body_spin)
              if config.wall_viscosity == "adami" else v_all)
    weights = (isotropy.isotropy_weights(pairs, h, dim, n_fluid)
               if config.viscosity_correction == "isotropic" else None)
    return physics.viscosity_coefficients(pairs, v_f, v_visc, rho, viscosity, h, dim,
                                          kernel=config.kernel, weights=weights)


#: An adaptive step may exceed its dt by this fraction to land on ``t_stop`` (the sum of
#: the steps of a segment misses a frame time by round-off, ~1e-5 of a step in float32).
LANDING_TOLERANCE = 1e-4


def _adaptive_clock(config: Config, state: State, params: Params, t_stop):
    """(dt, time after the step, its residual, idle) of an adaptive step from ``state``.

    dt is ``config.adaptive_dt`` of the largest speed now (fluid, and the wheel's samples,
    whose tip speed the fluid near it takes), shortened to land on ``t_stop``; the time is
    summed with Kahan's compensation, so that it is carried to round-off however many
    steps are added, and set to ``t_stop`` exactly on the landing step. ``idle``: a bool
    scalar, True once ``t_stop`` is reached (None without ``t_stop``).
    """
    dtype = state.time.dtype
    _, v_w = coupling.sample_kinematics(state.wheel_body, state.wheel)
    speed2 = jnp.max(jnp.sum(state.fluid.v**2, -1))
    if v_w.shape[0]:
        speed2 = jnp.maximum(speed2, jnp.max(jnp.sum(v_w**2, -1)))
    if state.bodies is not None:
        v_b = state.bodies.sample_velocities()
        speed2 = jnp.maximum(speed2, jnp.max(jnp.sum(v_b**2, -1)))
    dt = _forward_only(adaptive_dt(config, jnp.sqrt(speed2).astype(dtype), params.viscosity,
                                   params.stiffness, params.rest_density).astype(dtype))
    t, r = state.time, state.time_residual
    idle = None
    if t_stop is not None:
        t_stop = jnp.asarray(t_stop, dtype)
        left = (t_stop - t) + r  # the true time is t − r
        idle = left <= 0
        # within round-off of one step: land (a fixed-length segment's last step would
        # otherwise be split in two)
        last = left <= dt * (1 + LANDING_TOLERANCE)
        dt = jnp.where(last, left, jnp.where(left < 2 * dt, 0.5 * left, dt))
    y = dt - r
    t_new = t + y
    r_new = (t_new - t) - y  # what the sum could not absorb (Kahan)
    if t_stop is not None:
        t_new, r_new = jnp.where(last, t_stop, t_new), jnp.where(last, 0.0, r_new).astype(dtype)
    return dt, t_new, r_new, idle


def _idle(state: State, nbrs, shapes):
    """The outputs of a step skipped past ``t_stop``: state and list as they are, and
    observables that say so (``time_step`` 0, the current time and wheel state)."""
    _, _, obs_shape = shapes
    obs = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), obs_shape)
    obs = dataclasses.replace(
        obs, time=state.time, finite=jnp.ones((), bool), in_domain=jnp.ones((), bool),
        neighbour_overflow=jnp.asarray(nbrs.did_buffer_overflow, obs.neighbour_overflow.dtype),
        wheel_angle=state.wheel.angle.astype(obs.wheel_angle.dtype),
        wheel_angular_velocity=state.wheel.angular_velocity.astype(
            obs.wheel_angular_velocity.dtype))
    if state.bodies is not None:  # where the bodies are, at rest in time
        obs = dataclasses.replace(obs, body_position=state.bodies.position,
                                  body_orientation=state.bodies.orientation)
    return state, nbrs, obs


@jax.custom_jvp
def _forward_only(dt):
    """The adaptive dt, unchanged; any derivative through it raises (see ``make_step``)."""
    return dt


@_forward_only.defjvp
def _forward_only_jvp(primals, tangents):
    raise ValueError(
        "time_step='adaptive' is forward-only: each step's dt follows the flow's largest "
        "speed (a max, not differentiable, and a derivative through the step sizes is not "
        "what a fit wants). Differentiate a time_step='fixed' run (the default; "
        "time_step='fixed' in the builder or dataclasses.replace(case.config, "
        "time_step='fixed'))")


def _observables(result: PressureResult, body, rho, x_new, t_new,
                 wheel, mass, rho0, nbrs, rebuilt, box_lo, box_hi,
                 p_samples=None, fluid_only=None) -> Observables:
    """The per-step ``Observables`` of a finished step (see there for units); ``body``: the
    step's ``coupling.RigidCoupling`` or ``EmptyCoupling``; ``p_samples``: the samples'
    pressure of the summed p ('adami'), else None; ``fluid_only``: with open boundaries,
    (N,) True for the FLUID particles, the ones the fluid's statistics are taken over."""
    v_new = result.v
    force_p, torque_p = body.pressure_force_torque(result.p, rho, p_samples)
    err = result.rho / rho0 - 1.0
    speed2 = jnp.sum(v_new * v_new, -1)
    if fluid_only is None:
        err_mean, err_max = jnp.mean(jnp.maximum(err, 0.0)), jnp.max(err)
    else:  # the buffers and the parked particles left out
        count = jnp.maximum(jnp.sum(fluid_only), 1).astype(err.dtype)
        err_mean = jnp.sum(jnp.where(fluid_only, jnp.maximum(err, 0.0), 0.0)) / count
        err_max = jnp.max(jnp.where(fluid_only, err, -jnp.inf))
        speed2 = jnp.where(fluid_only, speed2, 0.0)
    return Observables(
        time=t_new,
        density_error_mean=err_mean,
        density_error_max=err_max,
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
