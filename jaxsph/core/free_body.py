"""The motion of a free rigid body under a force and a torque: its state and one time step
(issue 26 groundwork: the integrator a floating or sinking body will use; not yet coupled
to the fluid).

State (``FreeBodyState``): the centre of mass x and its velocity v; the orientation — 2D an
angle θ, 3D a unit quaternion q = (w, x, y, z) taking body axes to world axes — and the
angular momentum about the centre of mass L (2D the scalar L_z = I ω; 3D the world-frame
vector). The body's inertia is given about its centre in its principal axes (``inertia``:
2D I, 3D the principal moments I₁, I₂, I₃ — ``scenes.mass`` gives the tensor, whose
eigen-decomposition fixes the body axes).

One step of length dt with a force F and a torque τ (world frame, about the centre, held
over the step), ``step``:

* translation: symplectic Euler, v ← v + dt·F/m, then x ← x + dt·v;
* rotation: a kick L ← L + dt·τ, then the torque-free motion over dt by the splitting of
  Dullweber, Leimkuhler & McLachlan (1997, *J. Chem. Phys.* 107, 5840–5851): in the body
  frame the free rigid body's Hamiltonian Σ Π_i²/(2I_i) splits into three exactly
  solvable rotations about the principal axes, composed symmetrically
  (1: dt/2, 2: dt/2, 3: dt, 2: dt/2, 1: dt/2), each turning the body-frame momentum Π and
  the orientation by the same angle. 2D: θ ← θ + dt·L/I.

What it conserves: the linear momentum m·v and the angular momentum L exactly (to
round-off) when F = τ = 0 — each sub-rotation leaves the world-frame L unchanged and |Π|
too — and, being symplectic and time-reversible, the kinetic energy up to a bounded
O(dt²) oscillation with no drift (tested: torque-free tumbling, precession of a symmetric
top, the intermediate-axis flip). The quaternion stays unit to round-off (each
sub-rotation is a unit quaternion product; ``step`` also renormalises).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .pytree import pytree_dataclass

__all__ = ["FreeBodyState", "angular_velocity", "kinetic_energy", "quaternion_matrix",
           "step"]


@pytree_dataclass
class FreeBodyState:
    """A free rigid body's state (SI units).

    Attributes:
        position: (D,) centre of mass, m.
        velocity: (D,) its velocity, m/s.
        orientation: 2D: θ, rad (scalar); 3D: (4,) unit quaternion (w, x, y, z), body → world.
        angular_momentum: 2D: L_z, kg·m²/s (per unit depth); 3D: (3,) world frame.
    """

    position: jax.Array
    velocity: jax.Array
    orientation: jax.Array
    angular_momentum: jax.Array


def quaternion_matrix(q):
    """The rotation matrix (3, 3) of the unit quaternion q = (w, x, y, z)."""
    w, x, y, z = q
    return jnp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _product(a, b):
    """The quaternion product a ⊗ b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return jnp.array([aw * bw - ax * bx - ay * by - az * bz,
                      aw * bx + ax * bw + ay * bz - az * by,
                      aw * by - ax * bz + ay * bw + az * bx,
                      aw * bz + ax * by - ay * bx + az * bw])


def angular_velocity(state: FreeBodyState, inertia):
    """ω, rad/s: 2D L/I (scalar); 3D the world-frame vector R diag(1/I) Rᵀ L."""
    if jnp.ndim(state.orientation) == 0:
        return state.angular_momentum / inertia
    r = quaternion_matrix(state.orientation)
    return r @ ((r.T @ state.angular_momentum) / jnp.asarray(inertia))


def kinetic_energy(state: FreeBodyState, mass, inertia):
    """½ m |v|² + ½ L·ω, J (2D: per unit depth)."""
    omega = angular_velocity(state, inertia)
    return 0.5 * mass * jnp.sum(state.velocity ** 2) + 0.5 * jnp.sum(
        state.angular_momentum * omega)


def _about_axis(pi, q, axis: int, angle_rate, dt):
    """The exact free rotation about body axis ``axis`` over dt: Π and q turned by the
    angle dt·Π_axis/I_axis (``angle_rate`` = 1/I_axis)."""
    phi = dt * pi[axis] * angle_rate
    c, s = jnp.cos(phi), jnp.sin(phi)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    # the body-frame momentum turns by −φ about the axis (the body turns by +φ)
    pi = pi.at[i].set(c * pi[i] + s * pi[j]).at[j].set(-s * pi[i] + c * pi[j])
    half = jnp.zeros(4, q.dtype).at[0].set(jnp.cos(0.5 * phi)).at[axis + 1].set(
        jnp.sin(0.5 * phi))
    return pi, _product(q, half)


def step(state: FreeBodyState, mass, inertia, force, torque, dt) -> FreeBodyState:
    """The state after one step dt under ``force`` (D,) N and ``torque`` (2D scalar, 3D (3,)
    world frame) N·m, both held over the step; ``inertia``: 2D I, 3D the principal
    moments (3,), kg·m² (2D per unit depth). See the module doc for the scheme."""
    v = state.velocity + dt * jnp.asarray(force) / mass
    x = state.position + dt * v
    angular = state.angular_momentum + dt * jnp.asarray(torque)
    if jnp.ndim(state.orientation) == 0:
        theta = state.orientation + dt * angular / inertia
        return FreeBodyState(position=x, velocity=v, orientation=theta,
                             angular_momentum=angular)
    q = state.orientation
    pi = quaternion_matrix(q).T @ angular  # body frame
    rate = 1.0 / jnp.asarray(inertia)
    for axis, h in ((0, 0.5), (1, 0.5), (2, 1.0), (1, 0.5), (0, 0.5)):
        pi, q = _about_axis(pi, q, axis, rate[axis], h * dt)
    q = q / jnp.linalg.norm(q)
    return FreeBodyState(position=x, velocity=v, orientation=q,
                         angular_momentum=quaternion_matrix(q) @ pi)
