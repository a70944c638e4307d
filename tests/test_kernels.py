import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsph.core.kernels import CubicSpline, WendlandC2, get_kernel, safe_norm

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
