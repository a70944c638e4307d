"""The isotropic pair weights of the viscous term (``core.isotropy``): the same response to
a shear in every direction on ordered lattices, momentum and angular momentum exact."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsph.core import physics
from jaxsph.core.isotropy import isotropy_weights
from jaxsph.core.kernels import CubicSpline, WendlandC2
from jaxsph.core.pairs import Pairs, build_pairs


_weights = jax.jit(isotropy_weights, static_argnums=(1, 2, 3))


def _lattice(kind, dim, n=6):
    rng = np.random.default_rng(0)
    pts = []
    layers = range(-n, n + 1) if dim == 3 else [0]
    for k in layers:
        for j in range(-n, n + 1):
            for i in range(-n, n + 1):
                p = {"square": (i, j, k), "staggered": (i + 0.5 * (j % 2), j, k),
                     "hexagonal": ((i + 0.5 * (j % 2)) / 0.9306, j * 0.9306, k),
                     "bcc": ((i + 0.5 * (k % 2)) * 1.26, (j + 0.5 * (k % 2)) * 1.26,
                             k * 0.63)}[kind]
                pts.append(p[:dim])
    p = np.array(pts, float)
    return p[np.linalg.norm(p, axis=1) > 1e-9]


def _responses(kernel, dim, kind, corrected):
    """Response of the operator at the origin to v = (y'², 0, …) in the frame of the
    lattice turned by 7 angles, in units of κ·(continuum)."""
    h = kernel.support_factor
    x0 = _lattice(kind, dim)
    r = np.linalg.norm(x0, axis=1)
    x0, r = x0[r < h], r[r < h]
    kappa = physics.viscous_calibration(kernel, dim)
    out = []
    for th in np.linspace(0, np.pi / 2, 7):
        rot = np.eye(dim)
        rot[:2, :2] = [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
        x = x0 @ rot.T
        x_ij = -x
        grad = np.asarray(kernel.gradient(jnp.asarray(x_ij), h, dim, r=jnp.asarray(r)))
        k = len(r)
        pairs = Pairs(j=jnp.ones((1, k), int), jf=jnp.ones((1, k), int),
                      fluid_j=jnp.zeros((1, k), bool), x_ij=jnp.asarray(x_ij)[None],
                      r=jnp.asarray(r)[None], w=kernel.value(jnp.asarray(r), h, dim)[None],
                      grad_w=jnp.asarray(grad)[None], m_j=jnp.ones((1, k)), m_grad_w=None,
                      m_grad_w_fluid=None, grad_sum=None, grad_sum_boundary=None)
        g = np.asarray(_weights(pairs, h, dim, 1))[0] if corrected else 1.0
        v_ij = np.zeros_like(x)
        v_ij[:, 0] = -x[:, 1] ** 2
        c = 2 * (dim + 2) * np.sum(v_ij * x_ij, 1) / (r**2 + 0.01 * h * h)
        out.append(np.sum(g * c * grad[:, 0]) / 2 / kappa)
    return np.array(out)


@pytest.mark.parametrize("kernel", [CubicSpline(), WendlandC2()], ids=lambda k: k.name)
@pytest.mark.parametrize("dim, kind", [(2, "square"), (2, "staggered"), (2, "hexagonal"),
                                       (3, "square"), (3, "bcc")])
def test_response_is_the_same_in_every_direction(kernel, dim, kind):
    raw = _responses(kernel, dim, kind, False)
    fixed = _responses(kernel, dim, kind, True)
    np.testing.assert_allclose(fixed, fixed.mean(), rtol=1e-6)
    # the lattice's mean response is left as it was (the calibration's business)
    assert fixed.mean() == pytest.approx(raw.mean(), rel=0.06)
    if kind == "square" and kernel.name == "cubic":
        assert raw.max() / raw.min() > 1.9  # what it corrects: 0.68 … 1.38 (2D)


def test_pair_forces_stay_central_equal_and_opposite():
    # Viscous forces among a random blob of fluid: zero net force and zero net torque.
    rng = np.random.default_rng(3)
    kernel, h, n = CubicSpline(), 0.2, 120
    x = rng.uniform(0, 1, (n, 2))
    v = rng.normal(size=(n, 2))
    d = x[:, None] - x[None]
    near = (np.linalg.norm(d, axis=-1) < h) & ~np.eye(n, dtype=bool)
    rows = np.full((n, int(near.sum(1).max())), n)
    for i in range(n):
        idx = np.flatnonzero(near[i])
        rows[i, :len(idx)] = idx
    mass = 1000.0 * 0.01
    weights = physics.sender_weights(n, mass, jnp.zeros((0,)), 1000.0)
    pairs = build_pairs(None, jnp.asarray(x), jnp.zeros((0, 2)), weights, kernel, h, 2,
                        rows=jnp.asarray(rows))
    rho = physics.density(pairs, mass, float(kernel.value(0.0, h, 2)))
    g = isotropy_weights(pairs, h, 2, n)
    assert float(jnp.max(jnp.abs(g - 1))) > 0.05  # a disordered blob is corrected
    v_all = jnp.concatenate([jnp.asarray(v), jnp.zeros((1, 2))])
    a = physics.viscosity_acceleration(pairs, jnp.asarray(v), v_all, rho, 1e-3, h, 2,
                                       kernel=kernel, weights=g)
    f = mass * np.asarray(a)
    assert np.abs(f.sum(0)).max() < 1e-12 * np.abs(f).max() * n
    torque = np.sum(x[:, 0] * f[:, 1] - x[:, 1] * f[:, 0])
    assert abs(torque) < 1e-12 * np.abs(f).max() * n
