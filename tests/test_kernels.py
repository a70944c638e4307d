import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsph.core.kernels import CubicSpline, Kernel, WendlandC2, get_kernel, safe_norm

KERNELS = [CubicSpline(), WendlandC2()]


def lattice(dim, n):
    ax = np.arange(-n, n + 1, dtype=float)
    return np.stack(np.meshgrid(*[ax] * dim, indexing="ij"), -1).reshape(-1, dim)


@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: k.name)
@pytest.mark.parametrize("dim", [2, 3])
def test_lattice_sum_is_one_at_default_support(kernel, dim):
    # Σ_j W(x_j) dx^d over a unit lattice at the kernel's default support: the density of a
    # rest lattice in units of ρ0.
    x = lattice(dim, 4)
    h = kernel.support_factor
    total = float(np.sum(kernel.value(jnp.asarray(np.linalg.norm(x, axis=1)), h, dim)))
    assert abs(total - 1.0) < 0.01


@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: k.name)
@pytest.mark.parametrize("dim", [2, 3])
def test_normalisation_converges_with_finer_lattice(kernel, dim):
    # With H = 6 dx the lattice sum approximates ∫W dV = 1 closely: checks σ.
    x = lattice(dim, 7)
    total = float(np.sum(kernel.value(jnp.asarray(np.linalg.norm(x, axis=1)), 6.0, dim)))
    assert abs(total - 1.0) < 2e-3


@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: k.name)
@pytest.mark.parametrize("dim", [2, 3])
def test_gradient_matches_autodiff_of_value(kernel, dim):
    h = 0.7
    rng = np.random.default_rng(0)
    pts = jnp.asarray(rng.uniform(-h, h, size=(50, dim)))

    def w_of_x(x):
        return kernel.value(safe_norm(x), h, dim)

    auto = jax.vmap(jax.grad(w_of_x))(pts)
    ours = kernel.gradient(pts, h, dim)
    np.testing.assert_allclose(ours, auto, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: k.name)
@pytest.mark.parametrize("dim", [2, 3])
def test_gradient_finite_and_zero_at_origin(kernel, dim):
    zero = jnp.zeros((dim,))
    g = kernel.gradient(zero, 1.0, dim)
    assert np.all(np.asarray(g) == 0.0)
    # Differentiating *through* the gradient at r = 0 (as jax.grad of a loss does) stays finite.
    jac = jax.jacfwd(lambda x: kernel.gradient(x, 1.0, dim))(zero)
    assert np.all(np.isfinite(np.asarray(jac)))
    hess_rev = jax.grad(lambda x: jnp.sum(kernel.gradient(x, 1.0, dim)))(zero)
    assert np.all(np.isfinite(np.asarray(hess_rev)))


@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: k.name)
def test_compact_support_and_positive(kernel):
    r = jnp.linspace(0.0, 2.0, 201)
    w = np.asarray(kernel.value(r, 1.0, 2))
    assert np.all(w[np.asarray(r) >= 1.0] == 0.0)
    assert np.all(w[np.asarray(r) < 1.0] > 0.0)
    assert np.all(np.asarray(kernel.derivative(r, 1.0, 2)) <= 0.0)


def test_unknown_kernel_lists_choices():
    with pytest.raises(ValueError, match="cubic.*wendland"):
        get_kernel("gaussian")


@pytest.mark.parametrize("x64", [True, False], ids=["float64", "float32"])
@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: k.name)
@pytest.mark.parametrize("dim", [2, 3])
def test_host_evaluation_is_the_eager_jax_one_bit_for_bit(kernel, dim, x64):
    """A case's build evaluates the kernel in NumPy (``host_value``, ``host_derivative``):
    its volumes and default stiffness must be the numbers eager JAX gave, bit for bit, in
    both dtypes — at the piece boundaries and the support's edge too."""
    h = 0.1234567
    rng = np.random.default_rng(1)
    r = np.concatenate([[0.0, 0.5 * h, np.nextafter(0.5 * h, 0), np.nextafter(0.5 * h, h), h,
                         np.nextafter(h, 0), 1.5 * h], rng.uniform(0.0, 1.2 * h, 20000)])
    before = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", x64)
    try:
        with jax.disable_jit():  # op by op, as a build evaluated them
            value, derivative = np.asarray(kernel.value(r, h, dim)), np.asarray(
                kernel.derivative(r, h, dim))
            w0 = float(kernel.value(0.0, h, dim))
        host_value, host_derivative = kernel.host_value(r, h, dim), kernel.host_derivative(r, h, dim)
        assert host_value.dtype == value.dtype == np.dtype("float64" if x64 else "float32")
        np.testing.assert_array_equal(host_value, value)
        np.testing.assert_array_equal(host_derivative, derivative)
        assert float(kernel.host_value(0.0, h, dim)) == w0
    finally:
        jax.config.update("jax_enable_x64", before)


def test_a_kernel_without_host_shapes_is_evaluated_by_jax():
    @dataclasses.dataclass(frozen=True)
    class Quadratic(CubicSpline):
        name = "quadratic"

        def _shape(self, q):
            return (1.0 - q) ** 2

        def _dshape(self, q):
            return -2.0 * (1.0 - q)

        _host_shape = Kernel._host_shape  # none of its own: JAX evaluates it
        _host_dshape = Kernel._host_dshape

    k, r = Quadratic(), np.linspace(0.0, 1.2, 13)
    np.testing.assert_array_equal(k.host_value(r, 1.0, 2), np.asarray(k.value(r, 1.0, 2)))
    np.testing.assert_array_equal(k.host_derivative(r, 1.0, 2),
                                  np.asarray(k.derivative(r, 1.0, 2)))


def test_cached_constants_follow_the_float_mode():
    """The constants cached per kernel (viscous response κ, lattice gradient sum S̃) are
    evaluated in JAX's default float dtype: each mode gets its own, so a float32 case built
    first in a process leaves a later float64 case's numbers as in a fresh process (a
    float32 κ reused once changed the float64 regression runs after 190 steps)."""
    import jax

    from jaxsph.core.config import lattice_gradient_sum
    from jaxsph.core.kernels import get_kernel, viscous_response

    kernel, x64 = get_kernel("cubic"), jax.config.jax_enable_x64

    def constants(mode):
        jax.config.update("jax_enable_x64", mode)
        return viscous_response(kernel, 2, 0.01), lattice_gradient_sum(kernel, 2, 2.0)

    try:
        double, single, again = constants(True), constants(False), constants(True)
    finally:
        jax.config.update("jax_enable_x64", x64)
    # cached per kernel alone, whichever mode came first, the other would get its values
    assert single != double and again == double
