"""Rigid bodies on a fixed horizontal axle (the waterwheel): state, sampling, kinematics.

A body is a set of boundary samples given in its own frame (offsets ``s_b`` from the
axle at angle 0). At angle θ the samples sit at ``x_b = c + R(θ) s_b`` and move with
``v_b = ω ẑ × (x_b − c)``. The axle is the z axis through ``c`` in 3D and the normal of
the plane in 2D, so one angle and one angular velocity describe the motion in both.

A case without a wheel carries ``RigidBody.empty`` (no samples) and ``WheelState.zero``:
every State has the same structure, and ``has_body`` tells the two apart. How the body
and the fluid act on each other is ``coupling``'s business.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .pytree import pytree_dataclass


@pytree_dataclass
class WheelState:
    """Angle and angular velocity of the wheel about its axle (counter-clockwise positive,
    seen from +z).

    Attributes:
        angle: θ, rad (scalar).
        angular_velocity: ω, rad/s (scalar).
    """

    angle: jax.Array
    angular_velocity: jax.Array

    @classmethod
    def zero(cls, dtype=None) -> "WheelState":
        """θ = 0, ω = 0 (the state of the empty body of a case without a wheel)."""
        dtype = jnp.result_type(float) if dtype is None else dtype
        return cls(angle=jnp.zeros((), dtype), angular_velocity=jnp.zeros((), dtype))


@pytree_dataclass
class RigidBody:
    """Boundary samples of a rigid body that turns about a fixed axle.

    Attributes:
        samples: (M_w, D) body-frame offsets of the samples from the axle at θ = 0, m.
        volume: (M_w,) Akinci volumes 1/Σ_k W_bk over the samples of this body, m^D.
        axle: (D,) a point on the axle, m (in 3D the axle is parallel to z).
    """

    samples: jax.Array
    volume: jax.Array
    axle: jax.Array

    @classmethod
    def empty(cls, dim: int, dtype=None) -> "RigidBody":
        """A body with no samples: what a case without a wheel carries, so that the state
        has the same structure with or without one. It never moves and feels no force
        (``coupling`` decides that statically from ``n_samples``)."""
        dtype = jnp.result_type(float) if dtype is None else dtype
        return cls(samples=jnp.zeros((0, dim), dtype), volume=jnp.zeros((0,), dtype),
                   axle=jnp.zeros((dim,), dtype))

    @property
    def n_samples(self) -> int:
        """M_w, the number of samples (a static shape: usable in Python branches under jit)."""
        return int(self.samples.shape[0])


def has_body(state) -> bool:
    """True if ``state`` (a ``State``) carries a rigid body with samples (a real wheel)."""
    return state.wheel_body is not None and state.wheel_body.n_samples > 0


def rotate(vectors, angle):
    """Rotate the (x, y) components of (M, D) vectors by ``angle`` (rad) about z."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    x, y = vectors[:, 0], vectors[:, 1]
    xy = jnp.stack([c * x - s * y, s * x + c * y], axis=-1)
    return jnp.concatenate([xy, vectors[:, 2:]], axis=-1)


def cross_z(a, b):
    """z component of a × b over the last axis (D = 2 or 3): a_x b_y − a_y b_x."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def sample_positions(body: RigidBody, angle):
    """World positions c + R(θ) s_b of the samples, m, (M_w, D)."""
    return body.axle + rotate(body.samples, angle)


def sample_velocities(body: RigidBody, angle, angular_velocity):
    """Sample velocities ω ẑ × R(θ) s_b, m/s, (M_w, D)."""
    arm = rotate(body.samples, angle)
    v = angular_velocity * jnp.stack([-arm[:, 1], arm[:, 0]], axis=-1)
    return jnp.concatenate([v, jnp.zeros_like(arm[:, 2:])], axis=-1)


def moving_positions(state):
    """World positions of the moving samples of a ``State``, m, (M_w + M_f, D): the wheel's
    (none without a wheel: the empty body), then the free bodies' (``State.bodies``), the
    order of the neighbour list."""
    wheel = wheel_positions(state)
    bodies = getattr(state, "bodies", None)
    if bodies is None:
        return wheel
    return jnp.concatenate([wheel, bodies.sample_positions()])


def wheel_positions(state):
    """World positions of the wheel's samples only, m, (M_w, D)."""
    return sample_positions(state.wheel_body, state.wheel.angle)
