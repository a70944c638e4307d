"""Two-way coupling of the fluid with a rigid body on a fixed axle (the waterwheel).

Every term through which the body and the fluid act on each other lives here:

- the samples' kinematics ``x_b = c + R(θ) s_b``, ``v_b = ω ẑ × (x_b − c)`` (``rigid``);
- per fluid particle, the samples' ``g_w = Σ_b Ψ_b ∇W_ib`` and its moment about the axle
  ``t_w = Σ_b ((x_b − c) × Ψ_b ∇W_ib)_z`` (``wheel_moments``);
- the viscous reaction force and torque on the body, and the prediction ω* of its angular
  velocity after viscosity, load and (implicit) axle friction;
- inside the pressure loop: the body's part ``ω·t_w`` of the predicted density and the
  update ``ω += Δt·τ/(I + Δt·c_f)`` from the torque τ of each pressure iterate;
- after the loop: the pressure force and torque of the pressure that acted;
- with ``boundary_pressure='adami'`` (``wall_pressure``), the samples' own extrapolated
  pressure: its head part once per step (in ω*), its part linear in p in each iterate.

The body obeys ``I ω̇ = τ − c_f ω − τ_load`` (Params); forces on the samples are minus
what they do to the fluid, so fluid + body conserve momentum to round-off.

A case without a wheel carries the *empty* body (``RigidBody.empty``, no samples). It gets
an ``EmptyCoupling``, decided statically from the sample count, whose methods do nothing:
every term above is left out of the computation (not multiplied by zero), so such a case
runs exactly the floating-point operations it ran before bodies became always present,
and the body never moves, whatever ``wheel_load`` or ``wheel_motion`` say.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from . import physics, rigid
from . import wall_pressure as wall_pressure_
from .pairs import Pairs
from .periodic import minimum_image
from .pytree import pytree_dataclass, static_field


def sample_kinematics(body: rigid.RigidBody, wheel: rigid.WheelState):
    """World positions (M_w, D), m, and velocities (M_w, D), m/s, of the body's samples."""
    x_w = rigid.sample_positions(body, wheel.angle)
    v_w = rigid.sample_velocities(body, wheel.angle, wheel.angular_velocity)
    return x_w, v_w


def wheel_moments(pairs: Pairs, x_f, axle, n_fluid: int, n_moving: int, period=None):
    """Per fluid particle, the wheel samples' Σ_b Ψ_b ∇W_ib and its moment about the axle.

    Wheel samples are the neighbours n_fluid ≤ j < n_fluid + n_moving. Returns
    ``(on_wheel (N, K) mask, arm (N, K, D) = x_b − c, g_w (N, D), t_w (N,))`` with
    g_w = Σ_b Ψ_b∇W_ib, kg/m^(D+1), and t_w = Σ_b ((x_b − c) × Ψ_b∇W_ib)_z, kg/m^D.
    A wheel turning at ω about z adds ω·t_w to Σ_b Ψ_b v_b·∇W_ib (since
    (ω ẑ × r)·G = ω (r × G)_z). With a ``period`` (``core.periodic``) x_f − x_ij is the
    sample's image next to the fluid particle: the arm is taken as the minimum image (the
    wheel's swept circle lies inside the period, so |x_b − c| < L/2).
    """
    on_wheel = (pairs.j >= n_fluid) & (pairs.j < n_fluid + n_moving)
    arm = minimum_image(x_f[:, None, :] - pairs.x_ij - axle, period)
    mg_w = jnp.where(on_wheel[..., None], pairs.m_grad_w, 0.0)
    return on_wheel, arm, jnp.sum(mg_w, axis=1), jnp.sum(rigid.cross_z(arm, mg_w), axis=1)


@pytree_dataclass
class RigidCoupling:
    """The rigid body as one step's pressure solve sees it (N fluid particles, D dims).

    Built by ``couple`` once per step, after the viscous forces; a solver only calls its
    methods (``divergence``, ``update_omega``) and reads ``omega_star``.

    Attributes:
        g_w: (N, D) Σ_b Ψ_b ∇W_ib over the body's samples, kg/m^(D+1) (Ψ_b a mass like
            m: per unit depth in 2D).
        t_w: (N,) Σ_b ((x_b − c) × Ψ_b ∇W_ib)_z, its moment about the axle, kg/m^D.
        omega_star: ω* after viscous torque, load and implicit friction, before pressure,
            rad/s (scalar): the start of the pressure loop.
        inertia_friction: I + Δt·c_f, kg·m² (scalar): the implicit-friction denominator.
        mass: fluid particle mass m, kg (kg/m in 2D) (scalar).
        force_visc: (D,) viscous force of the fluid on the body, N.
        torque_visc: viscous torque of the fluid about the axle, N·m (scalar).
        dt: time step, s (a float, or a traced scalar with an adaptive time step).
        own: 1 + e, the boundary-pressure weight of the pressure force ('akinci': 1,
            'mirror': 2) (static).
        free: True if ω follows the torque ('free' wheel motion); False for a
            'prescribed' wheel (static).
        n_samples: M_w ≥ 1, the body's sample count (static; a body without samples gets
            ``EmptyCoupling``).
        sample_force, sample_torque: (M_w, D), N/Pa, and (M_w,), N·m/Pa: each sample's
            force and torque per unit of its own pressure (``wall_pressure.sample_moments``);
            None unless the samples carry an extrapolated pressure ('adami').
        head_force, head_torque: (D,), N, and scalar, N·m: those of the samples' head
            (``WallPressure.head``), already in ``omega_star``; None unless 'adami'.
    """

    g_w: jax.Array
    t_w: jax.Array
    omega_star: jax.Array
    inertia_friction: jax.Array
    mass: jax.Array
    force_visc: jax.Array
    torque_visc: jax.Array
    dt: jax.Array
    own: float = static_field()
    free: bool = static_field()
    n_samples: int = static_field()
    sample_force: jax.Array | None = None
    sample_torque: jax.Array | None = None
    head_force: jax.Array | None = None
    head_torque: jax.Array | None = None

    def _own_pressure(self, p_samples):
        """The body's samples' slice of ``p_samples`` (N + M + 1,), Pa, or None."""
        if self.sample_torque is None or p_samples is None:
            return None
        n_fluid = self.t_w.shape[0]
        return p_samples[n_fluid:n_fluid + self.n_samples]

    def divergence(self, div_walls, omega):
        """Σ_b Ψ_b v_b·∇W_ib of walls and body, (N,): ``div_walls`` plus the body's ω·t_w."""
        return div_walls + omega * self.t_w

    def update_omega(self, omega, p, rho, p_samples=None):
        """ω + Δt·τ/(I + Δt·c_f) for the pressure torque τ = m(1+e) Σ_i p_i/ρ_i² t_w,i of
        pressure ``p`` (N,), Pa, at density ``rho`` (N,), plus Σ_b p_b T_b of the samples'
        own pressure ``p_samples`` ((N + M + 1,) by list index; 'adami' only); ω itself if
        the body is held."""
        if not self.free:
            return omega
        torque = self.mass * self.own * jnp.sum(p / rho**2 * self.t_w)
        own = self._own_pressure(p_samples)
        if own is not None:
            torque = torque + jnp.sum(own * self.sample_torque)
        return omega + self.dt * torque / self.inertia_friction

    def pressure_force_torque(self, p, rho, p_samples=None):
        """Force (D,), N, and torque about the axle, N·m, of pressure ``p`` (N,) on the body
        (with 'adami', also of the samples' pressure: ``p_samples``, the part linear in
        ``p``, and the head).

        a_p is linear in p for this step's ρ_i, so the summed pressure of an iterative
        solve gives the step's pressure force and torque exactly."""
        pr = p / rho**2
        force = self.mass * self.own * jnp.sum(pr[:, None] * self.g_w, axis=0)
        torque = self.mass * self.own * jnp.sum(pr * self.t_w)
        own = self._own_pressure(p_samples)
        if own is not None:
            force = force + jnp.sum(own[:, None] * self.sample_force, axis=0) + self.head_force
            torque = torque + jnp.sum(own * self.sample_torque) + self.head_torque
        return force, torque

    def advance(self, wheel: rigid.WheelState, omega) -> rigid.WheelState:
        """The wheel after the step: ω_{n+1} = ``omega``, θ_{n+1} = θ_n + Δt ω_{n+1}
        (semi-implicit Euler)."""
        return rigid.WheelState(angle=wheel.angle + self.dt * omega, angular_velocity=omega)


@pytree_dataclass
class EmptyCoupling:
    """The coupling of a case without a wheel (the empty body, no samples): the same
    methods as ``RigidCoupling``, each doing nothing — the body adds nothing to the
    divergence, ω stays, it feels no force and keeps its state — so a case without a
    wheel runs exactly the floating-point operations it ran before bodies existed.

    Attributes:
        omega_star: the body's ω (never changed), rad/s (scalar).
        force_visc: (D,) zeros, N. torque_visc: scalar zero, N·m.
    """

    omega_star: jax.Array
    force_visc: jax.Array
    torque_visc: jax.Array
    n_samples = 0

    def divergence(self, div_walls, omega):
        """``div_walls``: there is no body velocity to add."""
        return div_walls

    def update_omega(self, omega, p, rho, p_samples=None):
        """``omega``: nothing turns."""
        return omega

    def pressure_force_torque(self, p, rho, p_samples=None):
        """Zero force (D,) and torque."""
        return jnp.zeros_like(self.force_visc), jnp.zeros_like(self.torque_visc)

    def advance(self, wheel: rigid.WheelState, omega) -> rigid.WheelState:
        """``wheel`` as it was."""
        return wheel


def couple(body: rigid.RigidBody, wheel: rigid.WheelState, pairs: Pairs, visc, x_f, mass,
           params, dt, boundary_pressure: str, wheel_motion: str,
           period=None, wall=None, rho=None) -> RigidCoupling | EmptyCoupling:
    """The ``RigidCoupling`` of one step (``EmptyCoupling`` for a body without samples).

    Args:
        body, wheel: the body's samples and its (θ, ω).
        pairs: this step's pair table, with the body's samples at list indices
            N … N + M_w − 1 (order [fluid | body samples | walls | dummy]).
        visc: (N, K) viscous pair factors c_ij (``physics.viscosity_coefficients``, with
            the samples' no-slip ghost velocities when ``Config.wall_viscosity='adami'``):
            the sample b feels −m c_ib ∇W_ib (the reaction of the fluid's viscous
            acceleration, whatever velocity b showed it: momentum balances either way).
        x_f: (N, D) fluid positions, m.
        mass: fluid particle mass, kg (kg/m in 2D).
        params: ``Params`` (wheel_inertia, wheel_friction, wheel_load).
        dt: time step, s (a float or a traced scalar).
        boundary_pressure: 'akinci' or 'mirror' (see ``Config``).
        wheel_motion: 'free' or 'prescribed' (ω held).
        period: the static period (``core.periodic``), None without periodic axes.
        wall, rho: with 'adami', the step's ``wall_pressure.WallPressure`` and its fluid
            density (N,), kg/m^D: the samples' head acts on the body in ω*, and the
            coupling keeps the per-sample moments of their pressure.
    """
    n_fluid, n_samples = x_f.shape[0], body.n_samples
    own = 1.0 + physics.BOUNDARY_PRESSURE[boundary_pressure]
    omega_n = wheel.angular_velocity
    if not n_samples:
        # Nothing to couple: no moments to sum, and a body without samples must not move.
        return EmptyCoupling(omega_star=omega_n,
                             force_visc=jnp.zeros((x_f.shape[1],), x_f.dtype),
                             torque_visc=jnp.zeros((), x_f.dtype))
    on_wheel, arm, g_w, t_w = wheel_moments(pairs, x_f, body.axle, n_fluid, n_samples, period)
    f_visc = -mass * jnp.where(on_wheel[..., None], visc[..., None] * pairs.grad_w, 0.0)
    force_visc = jnp.sum(f_visc, axis=(0, 1))
    torque_visc = jnp.sum(rigid.cross_z(arm, f_visc))
    free = wheel_motion == "free"
    extra = {}
    torque_fluid = torque_visc  # the fluid's torque known before the pressure loop
    if wall is not None:
        g_s, t_s = wall_pressure_.sample_moments(pairs, rho, mass, on_wheel, arm, n_fluid,
                                                 n_samples)
        head = wall.head[n_fluid:n_fluid + n_samples]
        torque_head = jnp.sum(head * t_s)
        torque_fluid = torque_visc + torque_head
        extra = dict(sample_force=g_s, sample_torque=t_s,
                     head_force=jnp.sum(head[:, None] * g_s, axis=0), head_torque=torque_head)
    inertia = params.wheel_inertia
    # Axle friction is taken implicitly (at the new ω): stable for any c_f·dt/I.
    denom = inertia + dt * params.wheel_friction
    omega_star = ((inertia * omega_n + dt * (torque_fluid - params.wheel_load)) / denom
                  if free else omega_n)
    return RigidCoupling(g_w=g_w, t_w=t_w, omega_star=omega_star, inertia_friction=denom,
                         mass=mass, force_visc=force_visc, torque_visc=torque_visc, dt=dt,
                         own=own, free=free, n_samples=n_samples, **extra)
