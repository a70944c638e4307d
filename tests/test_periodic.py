"""Periodic axes (``Config.periodic``, ``make_case(periodic=...)``): every backend finds the
pairs across the period, a periodic rest lattice has no edge, and a periodic run conserves
momentum, differentiates, batches and resumes like a closed one."""
import dataclasses
import itertools
import os

import jax
import jax.numpy as jnp
from pathlib import Path

import numpy as np
import pytest

import jaxsph
from jaxsph.core import physics
from jaxsph.core.pairs import build_pairs
from jaxsph.neighbours.system import BACKENDS, make_neighbour_system

from test_gradients import central_difference
from test_restart import assert_same_file

DX = 0.1  # H = 0.2, skin 0.05: the shortest period is 2·(H + skin) = 0.5 m
#: The pair test's (backend, dim) cases. 3D (x and z periodic) covers both ways a backend
#: wraps (along its first axis and across rows); jax-md compiles slowly: with
#: JAXSPH_ALL_BACKENDS=1 only (as in test_backends.py; passes).
PAIR_CASES = [("numba", 2), ("numba", 3), ("kdtree", 3), ("jax-cells", 3)] + (
    [("jax-md", 2), ("jax-md", 3), ("kdtree", 2), ("jax-cells", 2)]
    if os.environ.get("JAXSPH_ALL_BACKENDS") else [])


def lattice(lower, upper, dx=DX):
    """Cell-centred lattice points filling [lower, upper), (N, D)."""
    axes = [np.arange(lo + 0.5 * dx, hi - 1e-9, dx) for lo, hi in zip(lower, upper)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(lower))


def channel(dim=2, length=0.8, width=0.6, u=2.0, **config):
    """Fluid periodic along x (and z in 3D) between walls of three layers in y, moving at
    ``u`` (m/s) along x, so that particles cross the period within a few steps."""
    hi = [length, width] + ([0.6] if dim == 3 else [])
    fluid = lattice([0.0] * dim, hi)
    layers = lattice([0.0, -3 * DX] + [0.0] * (dim - 2), [length, 0.0] + hi[2:])
    walls = np.concatenate([layers, layers + np.eye(dim)[1] * (width + 3 * DX)])
    periodic = (True, False) + ((True,) if dim == 3 else ())
    cfg = jaxsph.Config(dim=dim, dx=DX, dt=5e-3, pressure_clamp="none", **config)
    params = jaxsph.Params.create(dim, viscosity=1e-2, stiffness=1e4,
                                  gravity=[1.0] + [0.0] * (dim - 1))
    case = jaxsph.make_case(fluid, walls, cfg, params, tank_lower=[0.0] * dim, tank_upper=hi,
                            v_ref=u, periodic=periodic)
    v = np.zeros_like(fluid)
    v[:, 0] = u
    case.state = dataclasses.replace(case.state, fluid=dataclasses.replace(
        case.state.fluid, v=jnp.asarray(v, case.state.fluid.v.dtype)))
    return case


def image_pairs(x_fluid, x_other, period, radius):
    """Brute force: every (i, j) with a minimum-image distance below ``radius``."""
    d = x_fluid[:, None, :] - x_other[None, :, :]
    for a, length in enumerate(period):
        if length:
            d[..., a] -= length * np.round(d[..., a] / length)
    r = np.linalg.norm(d, axis=-1)
    return {(i, j) for i, j in zip(*np.nonzero(r < radius))}


def test_pair_cases_cover_every_backend():
    assert {b for b, _ in PAIR_CASES} | {"jax-md"} == set(BACKENDS)


@pytest.mark.parametrize("backend,dim", PAIR_CASES)
def test_every_image_pair_is_found(backend, dim):
    """Random fluid crowded at both ends of the period, walls along them: every pair of
    brute-force minimum-image distance < H is listed (once), none beyond H + skin."""
    rng = np.random.default_rng(dim)
    period = [0.6, 0.0, 0.55][:dim]  # x (and z) periodic, y open
    n = 150 if dim == 2 else 300
    x = rng.uniform(0.0, 1.0, (n, dim)) * np.array([0.6, 0.5, 0.55][:dim])
    ends = rng.uniform(0.0, 0.08, n // 3)  # a third within 0.08 m of either end of x
    x[: n // 3, 0] = np.where(rng.random(n // 3) < 0.5, ends, 0.6 - 1e-9 - ends)
    walls = x[:40].copy()
    walls[:, 1] = -0.05  # a wall plane under the crowded ends
    periodic = [p > 0 for p in period]
    bounds = (np.zeros(dim), np.array([0.6, 0.5, 0.55][:dim]))
    nsys = make_neighbour_system(x, walls, 0.2, 0.05, 1.5, backend=backend,
                                 periodic=periodic, period_bounds=bounds)
    assert nsys.period == tuple(period)
    nbrs = nsys.allocate(jnp.asarray(x), jnp.asarray(walls))
    assert not bool(nbrs.did_buffer_overflow)
    merged = np.asarray(nbrs.merged)
    listed = [(i, int(j)) for i in range(n) for j in merged[i] if j < nsys.n_total]
    assert len(listed) == len(set(listed)), "a pair listed twice"
    everyone = np.concatenate([x, walls])
    near = {p for p in image_pairs(x, everyone, period, 0.2) if p[0] != p[1]}
    assert near <= set(listed), f"{len(near - set(listed))} image pairs missing"
    assert set(listed) <= image_pairs(x, everyone, period, 0.25 * (1 + 1e-9))
    across = [(i, j) for i, j in near if abs(x[i, 0] - everyone[j, 0]) > 0.3]
    assert across and any(j >= n for _, j in across)  # fluid and walls across the period


@pytest.mark.parametrize("kernel", ["cubic", "wendland"])
def test_periodic_rest_lattice_has_uniform_density(kernel, dim=2):
    """A lattice periodic on every axis: every particle has the full lattice's density
    (no deficit at the ends of the period), the infinite-lattice sum m·Σ W."""
    cfg = jaxsph.Config(dim=dim, dx=DX, dt=1e-3, kernel=kernel)
    size = 3 * cfg.support_radius + 0.1  # ≥ 2·(H + skin), not a multiple of H
    size = DX * np.ceil(size / DX)
    fluid = lattice([0.0] * dim, [size] * dim)
    params = jaxsph.Params.create(dim, gravity=0.0)
    case = jaxsph.make_case(fluid, np.zeros((0, dim)), cfg, params, tank_lower=[0.0] * dim,
                            tank_upper=[size] * dim, v_ref=0.1, periodic=(True,) * dim)
    nsys, st = case.neighbour_system, case.state
    mass = 1000.0 * DX**dim
    h = cfg.support_radius

    @jax.jit  # one program, not dozens of op-by-op compiles
    def density(nbrs, x, xb, volume):
        rows, nbrs = nsys.within_support(nbrs, x, xb)
        weights = physics.sender_weights(case.n_fluid, mass, volume, 1000.0)
        pairs = build_pairs(nbrs, x, xb, weights, cfg.kernel, h, dim, rows=rows,
                            period=nsys.period)
        return physics.density(pairs, mass, cfg.kernel.value(0.0, h, dim))

    rho = np.asarray(density(case.neighbours, st.fluid.x, st.boundary.x, st.boundary.volume))
    k = int(np.ceil(h / DX))
    offsets = np.array(list(itertools.product(range(-k, k + 1), repeat=dim)), float) * DX
    full = mass * float(np.sum(np.asarray(cfg.kernel.value(np.linalg.norm(offsets, axis=1),
                                                           h, dim))))
    np.testing.assert_allclose(rho, full, rtol=1e-12)


def test_periodic_box_conserves_momentum():
    """No walls, periodic on both axes, a random velocity field with net momentum: the
    pairwise forces cancel across the period too, so Σ m v stays to round-off while the
    particles cross the period and the list is rebuilt."""
    cfg = jaxsph.Config(dim=2, dx=DX, dt=5e-3, pressure_clamp="none")
    fluid = lattice([0.0, 0.0], [0.6, 0.6])
    params = jaxsph.Params.create(2, viscosity=5e-2, stiffness=1e4, gravity=0.0)
    case = jaxsph.make_case(fluid, np.zeros((0, 2)), cfg, params, tank_lower=[0, 0],
                            tank_upper=[0.6, 0.6], v_ref=3.0, periodic=(True, True))
    v = np.random.default_rng(0).normal(0.0, 0.5, fluid.shape) + [2.0, -1.0]
    state0 = dataclasses.replace(case.state, fluid=dataclasses.replace(
        case.state.fluid, v=jnp.asarray(v)))
    state, obs = jaxsph.rollout(case, n_steps=30, state=state0, checkpoint=False)
    assert np.asarray(obs.neighbour_rebuilt).sum() >= 3
    x = np.asarray(state.fluid.x)
    assert x.min() >= 0.0 and x.max() < 0.6  # wrapped into the period
    assert np.abs(x - fluid).max() > 0.3  # some particles went across
    np.testing.assert_allclose(np.asarray(state.fluid.v).sum(0), v.sum(0), rtol=0, atol=1e-11)
    assert np.all(np.asarray(obs.in_domain)) and np.all(np.asarray(obs.finite))


@pytest.fixture(scope="module")
def flow():
    return channel()


def test_gradient_through_a_periodic_rollout(flow):
    """AD of a periodic channel rollout (particles wrapped, rows rebuilt across the period)
    against central finite differences, float64."""
    def loss(params, checkpoint=True):
        _, obs = jaxsph.rollout(flow, params, n_steps=12, checkpoint=checkpoint)
        return jnp.mean(obs.kinetic_energy[-4:])

    grads = jax.grad(loss)(flow.params)
    for name in ("viscosity", "stiffness"):
        # (the forward runs of the ensemble test's single runs: one compile for both)
        fd = central_difference(lambda p: loss(p, checkpoint=False), flow.params, name)
        ad = float(getattr(grads, name))
        assert np.isfinite(ad) and ad != 0.0
        assert abs(ad - fd) <= 1e-5 * abs(fd), (name, ad, fd)


@pytest.mark.heavy  # 7 s: ensembles = single runs is checked by default
# on the waterwheel; here the periodic repeat
def test_periodic_ensemble_equals_single_runs(flow):
    nus = [1e-3, 5e-2]
    final, obs = jaxsph.ensemble(flow, jaxsph.sweep(flow.params, viscosity=nus), 12)
    for i, nu in enumerate(nus):
        state, single = jaxsph.rollout(
            flow, dataclasses.replace(flow.params, viscosity=jnp.asarray(nu)), 12,
            checkpoint=False)
        np.testing.assert_allclose(np.asarray(final.fluid.x[i]), np.asarray(state.fluid.x),
                                   rtol=0, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(obs.neighbour_rebuilt[i]),
                                      np.asarray(single.neighbour_rebuilt))


@pytest.mark.heavy  # 10 s: resume bit for bit runs by default for every
# backend (test_backends) and for the cavity's moving lid; here the periodic repeat
def test_periodic_resume_is_bit_for_bit(tmp_path):
    import h5py

    def case():
        return channel(chunk_length=6)

    c = case()
    full, part = tmp_path / "full.h5", tmp_path / "part.h5"
    jaxsph.simulate(c, t_end=18 * c.config.dt, out=full, frame_every=6, progress=False)
    jaxsph.simulate(case(), t_end=18 * c.config.dt, out=part, frame_every=6, progress=False)
    jaxsph.resume(part, frame=1, progress=False, overwrite=True)
    assert_same_file(part, full)
    with h5py.File(full) as f:
        box = f["particles/fluid/box"]
        assert [b.decode() for b in box.attrs["boundary"]] == ["periodic", "none"]
        np.testing.assert_allclose(box["edges"][0], 0.8)
    loaded = jaxsph.load_case(part)
    assert loaded.config.periodic == (True, False)
    assert loaded.neighbour_system.period == (0.8, 0.0)
    # OVITO's extended XYZ cell wraps along the periodic axis only
    from jaxsph.io.exporters import export_trajectory
    xyz = export_trajectory(full, "xyz", tmp_path / "xyz", frames="0", progress=False)
    header = Path(xyz[0]).read_text().splitlines()[1]
    assert 'pbc="T F F"' in header


def test_bad_periodic_settings_are_refused():
    with pytest.raises(ValueError, match="2 bools"):
        jaxsph.Config(dim=2, dx=DX, dt=1e-3, periodic=(True,))
    with pytest.raises(ValueError, match="2 bools"):
        jaxsph.Config(dim=2, dx=DX, dt=1e-3, periodic=(1, 0))
    with pytest.raises(ValueError, match=r"axis x is L = 0.4 m, shorter than 2·\(H \+ skin\) "
                                         r"= 0.5 m"):
        channel(length=0.4)
    # A closed tank's side walls lie across the periodic axis: refused, naming the axis.
    from jaxsph.scenes.geometry import fluid_block, tank_walls

    cfg = jaxsph.Config(dim=2, dx=DX, dt=1e-3)
    with pytest.raises(ValueError, match="outside the period 0–1 m along the periodic axis x"):
        jaxsph.make_case(fluid_block([0, 0], [1, 0.5], DX), tank_walls([0, 0], [1, 1], DX),
                         cfg, jaxsph.Params.create(2), tank_lower=[0, 0], tank_upper=[1, 1],
                         v_ref=1.0, periodic=(True, False))
