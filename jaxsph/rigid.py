"""Rigid bodies on a fixed horizontal axle (the waterwheel): state, sampling, kinematics.

A body is a set of boundary samples given in its own frame (offsets ``s_b`` from the
axle at angle 0). At angle θ the samples sit at ``x_b = c + R(θ) s_b`` and move with
``v_b = ω ẑ × (x_b − c)``. The axle is the z axis through ``c`` in 3D and the normal of
the plane in 2D, so one angle and one angular velocity describe the motion in both.
"""
from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ._pytree import pytree_dataclass
from .geometry import akinci_volumes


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
    def from_samples(cls, samples, axle, kernel, h: float, dim: int, dtype=None):
        """A body from body-frame samples (M_w, D) and its axle (D,); volumes per Akinci 2012."""
        samples = np.asarray(samples, float)
        if samples.ndim != 2 or samples.shape[1] != dim or samples.shape[0] == 0:
            raise ValueError(f"rigid-body samples must have shape (M>0, {dim}), got {samples.shape}")
        dtype = jnp.result_type(float) if dtype is None else dtype
        return cls(samples=jnp.asarray(samples, dtype),
                   volume=jnp.asarray(akinci_volumes(samples, kernel, h, dim), dtype),
                   axle=jnp.asarray(np.asarray(axle, float), dtype))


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


def _ring(radius, dx, phase=0.0):
    n = max(1, int(round(2.0 * math.pi * radius / dx)))
    a = phase + 2.0 * math.pi * np.arange(n) / n
    return radius * np.stack([np.cos(a), np.sin(a)], -1)


def paddle_wheel_samples(dim: int, dx: float, paddles: int, hub_radius: float,
                         paddle_length: float, paddle_thickness: float,
                         width: float | None = None, phase: float = 0.0) -> np.ndarray:
    """Body-frame samples of a hub plus ``paddles`` flat radial paddles: (M_w, D), m.

    The hub (radius ``hub_radius``) is filled with concentric rings of samples at spacing
    dx, the outer ring dx/2 inside its surface. Each paddle is a lattice of samples at
    spacing dx filling the rectangle r ∈ [hub_radius, hub_radius + paddle_length],
    |t| ≤ paddle_thickness/2, sample centres dx/2 inside its faces (as for the tank walls).
    Paddle k points at angle phase + 2πk/paddles. In 3D the 2D cross-section is repeated
    at spacing dx over z ∈ [−width/2, width/2] (faces dx/2 beyond the outer samples).
    """
    rings = []
    r = hub_radius - 0.5 * dx
    while hub_radius >= dx and r > 0.25 * dx:
        rings.append(_ring(r, dx))
        r -= dx
    if hub_radius < dx or r > -0.25 * dx:  # a hub thinner than dx is one centre sample
        rings.append(np.zeros((1, 2)))
    n_r = max(1, int(round(paddle_length / dx)))
    n_t = max(1, int(round(paddle_thickness / dx)))
    radial = hub_radius + (np.arange(n_r) + 0.5) * paddle_length / n_r
    across = (np.arange(n_t) - 0.5 * (n_t - 1)) * dx
    rr, tt = (a.ravel() for a in np.meshgrid(radial, across, indexing="ij"))
    blades = []
    for k in range(int(paddles)):
        a = phase + 2.0 * math.pi * k / paddles
        e, n = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
        blades.append(rr[:, None] * e + tt[:, None] * n)
    xy = np.concatenate(rings + blades)
    if dim == 2:
        return xy
    n_z = max(1, int(round(width / dx)))
    z = (np.arange(n_z) - 0.5 * (n_z - 1)) * dx
    return np.concatenate([np.column_stack([xy, np.full(len(xy), zk)]) for zk in z])


def paddle_wheel_inertia(dim: int, density: float, paddles: int, hub_radius: float,
                         paddle_length: float, paddle_thickness: float,
                         width: float | None = None) -> float:
    """Moment of inertia about the axle of a solid hub disk plus flat paddles, from a density.

    I = ρ_w·w·[π r_h⁴/2 + N·L·t·(L²/12 + t²/12 + (r_h + L/2)²)]: a disk plus N thin
    rectangles by the parallel-axis theorem. ``density`` is in kg/m^dim (like the fluid's
    rest density); in 2D w = 1 (per unit depth, kg·m²/m), in 3D w = ``width`` (kg·m²).
    """
    d = hub_radius + 0.5 * paddle_length
    area_moment = (0.5 * math.pi * hub_radius**4 + paddles * paddle_length * paddle_thickness
                   * (paddle_length**2 / 12 + paddle_thickness**2 / 12 + d * d))
    return density * area_moment * (1.0 if dim == 2 else float(width))


def moving_positions(state):
    """World positions of the wheel samples of a ``State``, (M_w, D), or None without a wheel."""
    if state.wheel_body is None:
        return None
    return sample_positions(state.wheel_body, state.wheel.angle)
