"""SPH operators on a regular lattice against analytic fields."""
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsph.core import physics
from jaxsph.scenes.geometry import fluid_block
from jaxsph.core.kernels import CubicSpline, WendlandC2
from jaxsph.core.pairs import build_pairs
from jaxsph.neighbours.system import make_neighbour_system

RHO0 = 1000.0


def lattice_pairs(dim, kernel, dx=0.1, n=12, h_factor=None):
    h = (h_factor or kernel.support_factor) * dx
    x = fluid_block([0.0] * dim, [n * dx] * dim, dx)
    nsys = make_neighbour_system(x, np.zeros((0, dim)), h, 0.0, 1.2)
    nbrs = nsys.allocate(x, np.zeros((0, dim)))
    m = RHO0 * dx**dim
    weights = physics.sender_weights(len(x), m, jnp.zeros((0,)), RHO0)
    pairs = build_pairs(nbrs, jnp.asarray(x), jnp.zeros((0, dim)), weights, kernel, h, dim)
    # interior: a full kernel support away from the block faces
    interior = np.all((x > h + 0.5 * dx) & (x < n * dx - h - 0.5 * dx), axis=1)
    return x, pairs, m, interior, h


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", [CubicSpline(), WendlandC2()], ids=lambda k: k.name)
def test_rest_lattice_density(dim, kernel):
    x, pairs, m, interior, h = lattice_pairs(dim, kernel)
    rho = physics.density(pairs, m, float(kernel.value(0.0, h, dim)))
    np.testing.assert_allclose(np.asarray(rho)[interior], RHO0, rtol=0.01)


@pytest.mark.parametrize("dim", [2, 3])
def test_viscosity_laplacian_of_quadratic_profile(dim):
    # u_x = y² ⇒ ν∇²u = (2ν, 0, …). The raw operator (no calibration: kernel=None) on a
    # square lattice sheared along its rows converges slowly in H/dx (cubic, 2D: 0.65·2ν at
    # H = 2dx, 0.91 at 3dx, 0.93 at 4dx; the no-lattice limit is κ = 0.951), so check at
    # H = 4dx. The lattice's direction dependence: test_viscosity_lattice_anisotropy.
    kernel = CubicSpline()
    x, pairs, m, interior, h = lattice_pairs(dim, kernel, n=14 if dim == 2 else 11, h_factor=4.0)
    v = np.zeros_like(x)
    v[:, 0] = x[:, 1] ** 2
    v = jnp.asarray(v)
    v_all = jnp.concatenate([v, jnp.zeros((1, dim))])
    nu = 1e-3
    a = physics.viscosity_acceleration(pairs, v, v_all, jnp.full(len(x), RHO0), nu, h, dim)
    a = np.asarray(a)[interior]
    np.testing.assert_allclose(a[:, 0], 2 * nu, rtol=0.1)
    assert np.max(np.abs(a[:, 1:])) < 0.05 * 2 * nu


@pytest.mark.parametrize("kernel, aligned, diagonal",
                         [(CubicSpline(), 0.683, 1.380), (WendlandC2(), 0.906, 1.110)],
                         ids=["cubic", "wendland"])
def test_viscosity_lattice_anisotropy(kernel, aligned, diagonal):
    # The calibrated operator (ν/κ) at the default support on a 2D square lattice: a shear
    # along the lattice rows reads only 0.68 ν (cubic), one along the diagonal 1.38 ν; the
    # lattice's response is A + B·cos 4θ in the shear direction θ, and the mean of the two
    # (A, the direction average) is ν to 3 % — the calibration is right for flows that are
    # not aligned with a square lattice (hexagonal lattices are isotropic:
    # tests/test_viscous_flows.py).
    x, pairs, m, interior, h = lattice_pairs(2, kernel, n=14)
    readings = []
    for direction in ("aligned", "diagonal"):
        v = np.zeros_like(x)
        if direction == "aligned":
            v[:, 0] = x[:, 1] ** 2  # ν∇²u = 2ν along x
        else:
            s = (x[:, 1] - x[:, 0]) / np.sqrt(2)  # u = s²·(1, 1)/√2: |ν∇²u| = 2ν
            v[:, 0] = v[:, 1] = s**2 / np.sqrt(2)
        v = jnp.asarray(v)
        v_all = jnp.concatenate([v, jnp.zeros((1, 2))])
        a = physics.viscosity_acceleration(pairs, v, v_all, jnp.full(len(x), RHO0), 1.0, h, 2,
                                           kernel=kernel)
        readings.append(float(np.mean(np.linalg.norm(np.asarray(a)[interior], axis=1))) / 2)
    assert readings == pytest.approx([aligned, diagonal], abs=0.01)
    assert np.mean(readings) == pytest.approx(1.0, abs=0.035)


@pytest.mark.parametrize("dim", [2, 3])
def test_viscosity_zero_for_rigid_motion(dim):
    kernel = CubicSpline()
    x, pairs, m, _, h = lattice_pairs(dim, kernel)
    omega = np.zeros(3)
    omega[2] = 1.7
    x3 = np.pad(x, ((0, 0), (0, 3 - dim)))
    v = np.cross(omega, x3)[:, :dim] + 0.3  # rotation + translation
    v = jnp.asarray(v)
    v_all = jnp.concatenate([v, jnp.zeros((1, dim))])
    a = physics.viscosity_acceleration(pairs, v, v_all, jnp.full(len(x), RHO0), 0.1, h, dim)
    assert np.max(np.abs(np.asarray(a))) < 1e-10


@pytest.mark.parametrize("dim", [2, 3])
def test_pressure_acceleration_of_hydrostatic_field(dim):
    # p = ρ0 g (Y − y) ⇒ −∇p/ρ0 = (0, +g, 0).
    kernel = CubicSpline()
    x, pairs, m, interior, h = lattice_pairs(dim, kernel)
    g = 9.81
    p = jnp.asarray(RHO0 * g * (2.0 - x[:, 1]))
    rho = physics.density(pairs, m, float(kernel.value(0.0, h, dim)))
    a = np.asarray(physics.pressure_acceleration(pairs, p, rho))[interior]
    np.testing.assert_allclose(a[:, 1], g, rtol=0.05)
    assert np.max(np.abs(a[:, [0] + list(range(2, dim))])) < 0.05 * g


def test_pressure_forces_conserve_momentum():
    # Fluid–fluid pressure forces are antisymmetric: Σ m a = 0 to round-off.
    kernel = CubicSpline()
    x, pairs, m, _, h = lattice_pairs(2, kernel)
    rng = np.random.default_rng(1)
    p = jnp.asarray(rng.uniform(0, 1e4, len(x)))
    rho = jnp.asarray(rng.uniform(990, 1010, len(x)))
    a = np.asarray(physics.pressure_acceleration(pairs, p, rho))
    total = np.abs(np.sum(m * a, axis=0)).max()
    scale = np.abs(m * a).sum()
    assert total < 1e-12 * scale
