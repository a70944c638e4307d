"""Calibrated viscosity, no-slip walls (Adami ghost velocity) and the channel start-up flows
(experiments/viscous_flows.py runs the full comparison with Morris et al. 1997)."""
import itertools
import math

import jax.numpy as jnp
import numpy as np
import pytest

from jaxsph.core import physics
from jaxsph.core.kernels import CubicSpline, WendlandC2, viscous_response
from jaxsph.core.pairs import build_pairs
from jaxsph.run.rollout import rollout
from jaxsph.scenes.channels import couette, couette_profile, poiseuille, poiseuille_profile
from jaxsph.scenes.scenefile import parse_scene

RHO0 = 1000.0


def _pairs(x_f, x_b, volume_b, kernel, h, mass, period=None):
    """The library's ``Pairs`` of the fluid ``x_f`` (N, D) with the fluid and the boundary
    samples ``x_b`` (M, D) within H, found by brute force (minimum image along the axes
    where ``period`` (D floats, 0 = open) is > 0)."""
    n = len(x_f)
    x_all = np.concatenate([x_f, x_b])
    d = x_f[:, None, :] - x_all[None, :, :]
    if period is not None:
        p = np.asarray(period)
        d -= np.where(p > 0, p, 0.0) * np.round(d / np.where(p > 0, p, 1.0))
    near = (np.linalg.norm(d, axis=-1) < h) & ~np.eye(n, len(x_all), dtype=bool)
    rows = np.full((n, int(near.sum(1).max())), len(x_all))
    for i in range(n):
        idx = np.flatnonzero(near[i])
        rows[i, :len(idx)] = idx
    weights = physics.sender_weights(n, mass, jnp.asarray(volume_b), RHO0)
    return build_pairs(None, jnp.asarray(x_f), jnp.asarray(x_b), weights, kernel, h,
                       x_f.shape[1], rows=jnp.asarray(rows), period=period)


def _lattice_response(kernel, dim, support_factor, offsets):
    """Response to ν∇²v of the raw operator on a lattice of unit density, averaged over
    the shear directions: −(1/d) Σ_j F(r)/(r² + ηH²)·r⁴ with F = W'(r)/r (the isotropic
    part of the fourth moment; ``viscous_response`` is its integral)."""
    h = support_factor
    r = np.linalg.norm(offsets, axis=1)
    keep = (r > 1e-12) & (r < h)
    r = r[keep]
    f = np.asarray(kernel.derivative(r, h, dim)) / r
    return float(-np.sum(f * r**4 / (r**2 + physics.VISCOSITY_REGULARISER * h * h)) / dim)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", [CubicSpline(), WendlandC2()], ids=lambda k: k.name)
def test_viscous_response_quadrature_matches_a_fine_lattice(kernel, dim):
    # On a lattice 4× finer than the default support (H = 4·factor·spacing) the discrete sum
    # is the integral to ~0.1 %; the quadrature is exact for η = 0 (the normalisation).
    kappa = physics.viscous_calibration(kernel, dim)
    assert 0.93 < kappa < 0.97
    assert viscous_response(kernel, dim, 0.0) == pytest.approx(1.0, abs=1e-12)
    span = int(4 * kernel.support_factor) + 1
    offsets = np.array(list(itertools.product(range(-span, span + 1), repeat=dim)), float)
    fine = _lattice_response(kernel, dim, 4 * kernel.support_factor, offsets)
    assert fine == pytest.approx(kappa, rel=3e-3)


def test_calibrated_operator_gives_nu_laplacian_on_hexagonal_lattice():
    # u_x = y² ⇒ ν∇²u = 2ν. On the hexagonal lattice (isotropic response) at the default
    # support the calibrated operator gives 2ν within 2 %, the raw one κ·2ν.
    kernel = CubicSpline()
    b = 0.1
    a = 2 * b / math.sqrt(3)
    dx = math.sqrt(a * b)
    h = kernel.support_factor * dx
    i, j = np.meshgrid(np.arange(13), np.arange(13), indexing="ij")
    x = np.stack([((i + 0.5 * (j % 2)) * a).ravel(), (j * b).ravel()], -1)
    m = RHO0 * dx**2
    pairs = _pairs(x, np.zeros((0, 2)), np.zeros(0), kernel, h, m)
    rho = physics.density(pairs, m, float(kernel.value(0.0, h, 2)))
    v = np.zeros_like(x)
    v[:, 0] = x[:, 1] ** 2
    v = jnp.asarray(v)
    v_all = jnp.concatenate([v, jnp.zeros((1, 2))])
    inner = np.all((x > h + a) & (x < x.max(0) - h - a), axis=1)
    nu = 1e-3
    calibrated = np.asarray(physics.viscosity_acceleration(pairs, v, v_all, rho, nu, h, 2,
                                                           kernel=kernel))[inner, 0]
    raw = np.asarray(physics.viscosity_acceleration(pairs, v, v_all, rho, nu, h, 2))[inner, 0]
    np.testing.assert_allclose(calibrated, 2 * nu, rtol=0.02)
    np.testing.assert_allclose(raw / calibrated, physics.viscous_calibration(kernel, 2),
                               rtol=1e-9)


@pytest.fixture(scope="module")
def couette_case():
    """A 20-row Couette channel (cubic, defaults; the kdtree search: no compile)."""
    return couette(dx=1e-3 / 20, kernel="cubic", neighbour_backend="kdtree")


def test_adami_ghost_velocity_reproduces_linear_couette_profile_at_the_wall(couette_case):
    # Steady Couette u = γ̇y (walls at rest at y = 0, at V0 at y = L): each wall sample b
    # takes 2v_b − ṽ_b, ṽ_b the Shepard mean of the fluid around it, so the straight line
    # through ṽ_b and the ghost value passes the wall's own velocity v_b at the wall (V0
    # on the moving wall). The viscous residual of the exact profile next to the walls is
    # then half what the samples' own velocity leaves (measured 0.19 vs 0.40 ν·γ̇/dx at
    # 20 rows: Adami's Shepard mean sits ~b/2 inside the fluid for the deeper samples, so
    # the ghost is first order, not exact), and the interior residual is round-off.
    case = couette_case
    x = np.asarray(case.state.fluid.x)
    h = case.config.support_radius
    width = case.geometry["channel_width"]
    rate = 2.5e-5 / width
    v = np.zeros_like(x)
    v[:, 0] = rate * x[:, 1]
    xb = np.asarray(case.state.boundary.x)
    vb = np.asarray(case.state.boundary.v)
    mass = RHO0 * case.config.dx**2
    pairs = _pairs(x, xb, np.asarray(case.state.boundary.volume), CubicSpline(), h, mass,
                   period=(case.geometry["channel_length"], 0.0))
    rho = physics.density(pairs, mass, float(CubicSpline().value(0.0, h, 2)))
    v_all = jnp.asarray(np.concatenate([v, vb, np.zeros((1, 2))]))
    ghost = physics.adami_wall_velocity(pairs, jnp.asarray(v), v_all, len(x))
    nu = float(case.params.viscosity)
    accel = {rule: np.asarray(physics.viscosity_acceleration(
        pairs, jnp.asarray(v), va, rho, nu, h, 2, kernel=CubicSpline()))[:, 0]
        for rule, va in (("adami", ghost), ("sample", v_all))}
    # The ghost velocity of a sample: twice its own minus the Shepard mean of the fluid.
    b0 = int(np.argmin(np.abs(xb[:, 1] + 0.5 * h)))
    dxb = xb[b0] - x
    dxb[:, 0] -= case.geometry["channel_length"] * np.round(dxb[:, 0] / case.geometry["channel_length"])
    w = np.asarray(CubicSpline().value(np.linalg.norm(dxb, axis=1), h, 2))
    assert float(ghost[len(x) + b0, 0]) == pytest.approx(
        2 * vb[b0, 0] - np.sum(w * v[:, 0]) / np.sum(w), rel=1e-10)
    seen = np.asarray(ghost[len(x):len(x) + len(xb)])
    shepard = 2 * vb - seen  # ṽ_b back from the ghost
    np.testing.assert_allclose(0.5 * (seen + shepard), vb, atol=1e-18)
    assert np.all(seen[xb[:, 1] < 0, 0] <= 0) and np.all(seen[xb[:, 1] > width, 0] >= 2.5e-5)
    assert np.any(seen[:, 0] < 0) and np.any(seen[:, 0] > 2.5e-5)
    # the fluid within H of a wall sample (the first sample row is b/2 beyond the face)
    near = (x[:, 1] < h + 0.5 * case.config.dx) | (x[:, 1] > width - h - 0.5 * case.config.dx)
    scale = nu * rate / case.config.dx  # ν·γ̇/dx, the residual of a kink in the profile
    adami = np.abs(accel["adami"][near]).max() / scale
    sample = np.abs(accel["sample"][near]).max() / scale
    assert adami < 0.5 * sample, (adami, sample)
    assert np.abs(accel["adami"][~near]).max() < 1e-6 * scale


def test_coarse_poiseuille_start_up_matches_the_series():
    # 16 rows, cubic, iterative SESPH, defaults: at τ = 0.045 every particle is within
    # 1 % of u_max of Morris's series (measured 0.35 %; 40 rows: 0.25 %; the samples'
    # own velocity at the walls instead: 3.6 %).
    probe = poiseuille(dx=1e-3 / 16)
    n = int(math.ceil(0.045 / probe.config.dt))
    case = poiseuille(dx=1e-3 / 16, dt=0.045 / n)
    state, obs = rollout(case, case.params, n, checkpoint=False)
    assert bool(np.all(np.asarray(obs.finite)))
    x, v = np.asarray(state.fluid.x), np.asarray(state.fluid.v)
    u = v[:, 0] / case.geometry["steady_speed"]
    tau = float(case.params.viscosity) * float(state.time) / 1e-3**2
    assert tau == pytest.approx(0.045)
    assert np.abs(u - poiseuille_profile(x[:, 1] / 1e-3, tau)).max() < 0.01


def test_channel_builders_and_scene_file(couette_case):
    case = poiseuille(dx=1e-3 / 10, neighbour_backend="kdtree")
    assert case.config.periodic == (True, False)
    assert case.geometry["lattice"] == "hexagonal"
    assert case.geometry["steady_speed"] == pytest.approx(2.5e-5)
    assert np.allclose(np.asarray(case.params.gravity), [2e-4, 0.0])
    vb = np.asarray(couette_case.state.boundary.v)[:, 0]
    assert set(np.unique(vb)) == {0.0, 2.5e-5}
    assert np.all((vb > 0) == (np.asarray(couette_case.state.boundary.x)[:, 1] > 1e-3))
    square = poiseuille(dx=1e-3 / 10, lattice="square", neighbour_backend="kdtree")
    assert square.geometry["lattice"] == "square" and square.n_fluid == 10 * round(
        square.geometry["channel_length"] / 1e-4)
    with pytest.raises(ValueError, match="hexagonal"):
        poiseuille(dim=3, dx=1e-3 / 8, lattice="hexagonal")
    with pytest.raises(ValueError, match="wall_velocity=0"):
        couette(dx=1e-3 / 10, wall_velocity=0.0)
    scene = parse_scene('[scene]\nbuilder = "couette"\ndx = 1e-4\n[channel]\n'
                        'wall_velocity = 2e-5\n[numerics]\nwall_viscosity = "sample"\n'
                        'neighbour_backend = "kdtree"\n')
    built = scene.build()
    assert built.config.wall_viscosity == "sample"
    assert float(np.max(np.asarray(built.state.boundary.v))) == pytest.approx(2e-5)
    assert couette_profile(np.array([0.0, 1.0]), 0.1) == pytest.approx([0.0, 1.0], abs=1e-6)
