"""SPH smoothing kernels with compact support radius ``H`` (W = 0 for r >= H).

All functions take the support radius ``h`` (metres) and the spatial dimension ``dim``
explicitly, so one kernel object serves 2D and 3D. Values have units 1/m^dim, radial
derivatives 1/m^(dim+1).

References: Monaghan (1992) cubic spline written with support radius H as in the SPH
tutorial of Koschier et al. (2019); Wendland (1995) C2.
"""
from __future__ import annotations

import abc
import dataclasses
import functools
import math
from typing import ClassVar

import jax.numpy as jnp
import numpy as np


def safe_norm(x, axis=-1):
    """Euclidean norm whose gradient is 0 (not NaN) at x = 0 (double-``where`` guard)."""
    r2 = jnp.sum(x * x, axis=axis)
    nonzero = r2 > 0
    return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, r2, 1.0)), 0.0)


@dataclasses.dataclass(frozen=True)
class Kernel(abc.ABC):
    """Base class of the smoothing kernels: frozen, field-less dataclasses (like the
    solvers), so a kernel is a value — equal to and hashed like any other instance of its
    class, a valid part of the static ``Config`` — with ``sigma``, ``_shape`` and
    ``_dshape`` of q = r/H defined by each subclass (decorate it the same way); a subclass may
    add ``_host_shape``/``_host_dshape``, the same in NumPy, to make its case builds
    compile less (``host_value``)."""

    #: Its name in configs and files (class attribute, not a field).
    name: ClassVar[str] = "kernel"
    #: Default support radius in units of the particle spacing (H = factor · dx).
    support_factor: ClassVar[float] = 2.0

    @abc.abstractmethod
    def sigma(self, h, dim: int):
        """The normalisation σ of W in ``dim`` dimensions for support ``h``."""

    @abc.abstractmethod
    def _shape(self, q):
        """W/σ as a function of q = r/H ∈ [0, 1]."""

    @abc.abstractmethod
    def _dshape(self, q):
        """d(W/σ)/dq."""

    def value(self, r, h, dim: int):
        """W(r): kernel value, shape of ``r``."""
        q = r / h
        return self.sigma(h, dim) * jnp.where(q < 1.0, self._shape(jnp.minimum(q, 1.0)), 0.0)

    def derivative(self, r, h, dim: int):
        """dW/dr, shape of ``r`` (non-positive)."""
        q = r / h
        return self.sigma(h, dim) / h * jnp.where(q < 1.0, self._dshape(jnp.minimum(q, 1.0)), 0.0)

    def host_value(self, r, h, dim: int):
        """``value(r, h, dim)`` evaluated eagerly for a case's build, in NumPy when the
        kernel has a ``_host_shape`` (the built-in ones), else with JAX: the same numbers
        bit for bit as the eager JAX evaluation, the same operations in the same order in
        JAX's default float dtype, without compiling a dozen one-operation programs per
        array shape (most of a small case's build time). ``r`` (…,) m, NumPy float."""
        return self._host(r, h, dim, self._host_shape, self.value, self.sigma(h, dim))

    def host_derivative(self, r, h, dim: int):
        """``derivative(r, h, dim)`` evaluated eagerly, as ``host_value`` is: NumPy when
        the kernel has a ``_host_dshape``, bit for bit the eager JAX numbers."""
        return self._host(r, h, dim, self._host_dshape, self.derivative,
                          self.sigma(h, dim) / h)

    @staticmethod
    def _host(r, h, dim, host_piece, jax_fn, factor):
        """``factor · where(q < 1, host_piece(min(q, 1)), 0)`` as ``value``/``derivative``
        compute it eagerly, or ``jax_fn`` when ``host_piece`` returns NotImplemented."""
        r = np.asarray(r, float)
        dtype = np.dtype(jnp.result_type(float))
        q = r / h  # as eager JAX: NumPy's float64 division, then the cast
        piece = host_piece(np.minimum(q.astype(dtype), dtype.type(1.0)))
        if piece is NotImplemented:
            return np.asarray(jax_fn(r, h, dim))
        return factor * np.where(q < 1.0, piece, dtype.type(0.0))

    def _host_dshape(self, q):
        """``_dshape`` in NumPy, as ``_host_shape``; NotImplemented: use JAX."""
        return NotImplemented

    def _host_shape(self, q):
        """``_shape`` in NumPy, operation for operation as JAX runs it (``x**n`` as JAX's
        integer_pow multiplies: x·x, x·(x·x), (x·x)·(x·x)); NotImplemented: use JAX."""
        return NotImplemented

    def gradient(self, x, h, dim: int, r=None):
        """∇W(x) for offsets ``x`` of shape (..., dim); exactly 0 at x = 0, never NaN."""
        if r is None:
            r = safe_norm(x)
        r_safe = jnp.where(r > 0, r, 1.0)
        factor = jnp.where(r > 0, self.derivative(r, h, dim) / r_safe, 0.0)
        return factor[..., None] * x


@dataclasses.dataclass(frozen=True)
class CubicSpline(Kernel):
    """Cubic B-spline: σ(6q³−6q²+1) for q ≤ ½, 2σ(1−q)³ for ½ < q ≤ 1."""

    name = "cubic"

    def sigma(self, h, dim):
        if dim == 2:
            return 40.0 / (7.0 * math.pi * h**2)
        if dim == 3:
            return 8.0 / (math.pi * h**3)
        raise ValueError(f"dim={dim} is not supported: use 2 or 3")

    def _shape(self, q):
        return jnp.where(q <= 0.5, 6.0 * q**3 - 6.0 * q**2 + 1.0, 2.0 * (1.0 - q) ** 3)

    def _dshape(self, q):
        return jnp.where(q <= 0.5, 18.0 * q**2 - 12.0 * q, -6.0 * (1.0 - q) ** 2)

    def _host_shape(self, q):
        u = 1.0 - q
        return np.where(q <= 0.5, 6.0 * (q * (q * q)) - 6.0 * (q * q) + 1.0, 2.0 * (u * (u * u)))

    def _host_dshape(self, q):
        u = 1.0 - q
        return np.where(q <= 0.5, 18.0 * (q * q) - 12.0 * q, -6.0 * (u * u))


@dataclasses.dataclass(frozen=True)
class WendlandC2(Kernel):
    """Wendland C2: σ(1−q)⁴(1+4q)."""

    name = "wendland"
    # Wendland C2 needs a wider support than the cubic spline for the same accuracy on a
    # lattice: at H = 2dx the rest density is 3.8 % high, at H = 3dx 0.5 %.
    support_factor = 3.0

    def sigma(self, h, dim):
        if dim == 2:
            return 7.0 / (math.pi * h**2)
        if dim == 3:
            return 21.0 / (2.0 * math.pi * h**3)
        raise ValueError(f"dim={dim} is not supported: use 2 or 3")

    def _shape(self, q):
        return (1.0 - q) ** 4 * (1.0 + 4.0 * q)

    def _host_shape(self, q):
        u = 1.0 - q
        u2 = u * u
        return (u2 * u2) * (1.0 + 4.0 * q)

    def _host_dshape(self, q):
        u = 1.0 - q
        return -20.0 * q * (u * (u * u))

    def _dshape(self, q):
        return -20.0 * q * (1.0 - q) ** 3


KERNELS = {"cubic": CubicSpline, "wendland": WendlandC2}


def get_kernel(kernel) -> Kernel:
    """Return a kernel object from a name ('cubic', 'wendland') or pass an instance through."""
    if isinstance(kernel, Kernel):
        return kernel
    if isinstance(kernel, str) and kernel.lower() in KERNELS:
        return KERNELS[kernel.lower()]()
    raise ValueError(
        f"unknown kernel {kernel!r}: choose one of {sorted(KERNELS)} or pass a Kernel instance"
    )


#: Gauss–Legendre nodes per piece of the radial quadrature in ``viscous_response`` (the
#: kernels are polynomials in q on [0, ½] and [½, 1]; 64 nodes make the rational
#: integrand's quadrature exact to round-off).
RESPONSE_NODES = 64


def default_float() -> str:
    """The name of JAX's default float dtype now: 'float64' with x64 enabled, else
    'float32'. A cached constant computed in it must have it in its key: a notebook may
    switch x64 between two cases, and a float32 constant reused in a float64 run changes
    its numbers (measured: the float64 regression runs diverged after 190 steps)."""
    return np.dtype(jnp.result_type(float)).name


def viscous_response(kernel: Kernel, dim: int, regulariser: float) -> float:
    """κ: the continuum response of the SPH-tutorial viscous Laplacian to ν∇²v.

    The operator ``a_i = 2(d+2)ν Σ_j V_j (v_ij·x_ij)/(r² + ηH²) ∇W_ij`` (η = ``regulariser``)
    with the sum replaced by its integral over a uniform medium (V_j → dV) and a field
    whose second derivatives are constant gives κ·ν∇²v, with

        κ = −(S_d/d) ∫₀¹ W'(q) q^(d+2)/(q² + η) dq      (H = 1, S_2 = 2π, S_3 = 4π),

    independent of H (η scales with H², so does r²) and of the particle spacing: κ = 1
    for η = 0 (integrate by parts: the kernel's normalisation), and the ηH² term alone
    makes it < 1 (cubic 0.951 in 2D, 0.963 in 3D; Wendland C2 0.942, 0.958). A particle
    lattice deviates from it by a direction-dependent amount (a square lattice sheared
    along its rows reads 0.68 with the cubic spline at H = 2dx, a hexagonal one is
    isotropic and reads κ to ~1 %), which averages out in a disordered flow.

    Computed once per (kernel, dim, η) and default float dtype (``default_float``) by
    Gauss–Legendre quadrature; a float.
    """
    return _viscous_response(kernel, int(dim), float(regulariser), default_float())


@functools.lru_cache(maxsize=None)
def _viscous_response(kernel: Kernel, dim: int, regulariser: float, dtype: str) -> float:
    """``viscous_response`` with the default float dtype it is evaluated in as its key."""
    nodes, weights = np.polynomial.legendre.leggauss(RESPONSE_NODES)
    q = np.concatenate([0.25 * (nodes + 1.0), 0.5 + 0.25 * (nodes + 1.0)])
    wq = 0.25 * np.concatenate([weights, weights])
    # a constant, even when first asked under jit; q in JAX's default float dtype, as the
    # eager JAX evaluation this replaced took it
    dw = np.asarray(kernel.host_derivative(q.astype(dtype), 1.0, dim), dtype=float)
    shell = 2.0 * math.pi if dim == 2 else 4.0 * math.pi
    return float(-shell / dim * np.sum(wq * dw * q ** (dim + 2) / (q * q + regulariser)))
