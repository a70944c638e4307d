"""Every registered neighbour backend passes the same tests.

A backend is one line in ``neighbours.system.BACKENDS``; these tests are parametrised over
that registry, so a new backend is covered the moment it is registered: the same pairs as
brute force (fluid, moving wheel samples and walls, 2D and 3D), bit-for-bit resume, AD
against central finite differences (float64), and an ensemble equal to its single runs.
Overflow recovery per backend is in ``test_neighbours.py`` (parametrised the same way).

'jax-md' (no longer a default anywhere) compiles slowly, and 'kdtree' (a default nowhere
either) repeats numba's host-side path: their resume tests are marked heavy
(``pytest -m heavy``); ``JAXSPH_ALL_BACKENDS=1 pytest tests/test_backends.py`` runs every
test on them (all pass; about 75 s more for jax-md, 90 s for kdtree, on one core).
The default suite checks the pairs of the two defaults once per dimension (jax-cells in
2D, numba in 3D) and leaves out numba's gradient and resume, which repeat
``test_gradients.py`` and ``test_restart.py`` on that very backend; ``pytest -m heavy``
runs them all.
"""
import os

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import cKDTree

import jaxsph
from jaxsph.core.rigid import moving_positions
from jaxsph.neighbours.system import BACKENDS as REGISTRY

from test_gradients import central_difference
from test_restart import assert_same_file

#: The backends left out of the default suite (see the doc): jax-md's compiles are slow;
#: kdtree (scipy on the host, a default nowhere) repeats numba's host-side path and is
#: still checked at round-off by test_regression.py, which its data were made with.
HEAVY = () if os.environ.get("JAXSPH_ALL_BACKENDS") else ("jax-md", "kdtree")
EVERY_BACKEND = pytest.mark.parametrize("backend", [
    b if b not in HEAVY else pytest.param(b, marks=pytest.mark.skip(
        reason=f"{b}: heavy compile; JAXSPH_ALL_BACKENDS=1 runs it")) for b in REGISTRY])
# Runs of the whole step (gradient, ensemble, resume) repeat on jax-cells, the GPU default,
# with `pytest -m heavy` only: its list compiles for ~20 s a test on 2 CPU cores, and its
# rows are checked here pair by pair (test_no_pair_lost_with_a_turning_wheel) and under
# jit, vmap and grad in test_jax_cells.py. (JAXSPH_ALL_BACKENDS=1 runs them by default.)
def _step_backend(b, heavy_marks=pytest.mark.heavy, default_repeats=False):
    """``b`` as a parameter of a whole-step test: jax-cells heavy (unless
    JAXSPH_ALL_BACKENDS), the HEAVY ones as ``heavy_marks`` says; with
    ``default_repeats`` the CPU default (numba) heavy too: the test repeats one of the
    default suite on that very backend."""
    if b in HEAVY:
        return pytest.param(b, marks=heavy_marks)
    if b == "jax-cells" and not os.environ.get("JAXSPH_ALL_BACKENDS"):
        return pytest.param(b, marks=pytest.mark.heavy)
    if default_repeats and b == "numba" and not os.environ.get("JAXSPH_ALL_BACKENDS"):
        return pytest.param(b, marks=pytest.mark.heavy)
    return b


SKIP_HEAVY = pytest.mark.skip(reason="heavy compile; JAXSPH_ALL_BACKENDS=1 runs it")
STEP_BACKENDS = pytest.mark.parametrize("backend", [_step_backend(b, SKIP_HEAVY)
                                                    for b in REGISTRY])
# numba's gradient and resume here are test_gradients.py's FD check (the same case, loss and
# steps) and test_restart.py's bit-for-bit resume on the default backend: heavy repeats
STEP_BACKENDS_REPEATS = pytest.mark.parametrize(
    "backend", [_step_backend(b, SKIP_HEAVY, default_repeats=True) for b in REGISTRY])
RESUME_REPEATS = pytest.mark.parametrize(
    "backend", [_step_backend(b, default_repeats=True) for b in REGISTRY])


def pairs_of(case, nbrs):
    """(i, j) pairs of the merged rows, j in particle order [fluid | moving | walls]."""
    merged = np.asarray(nbrs.merged)
    n_total = case.neighbour_system.n_total
    return {(i, int(j)) for i in range(case.n_fluid) for j in merged[i] if j < n_total}


def brute_force(case, state, radius):
    """Every pair closer than ``radius`` of a fluid particle, in the same particle order."""
    x = np.concatenate([np.asarray(state.fluid.x), np.asarray(moving_positions(state)),
                        np.asarray(state.boundary.x)])
    out = set()
    for i, nb in enumerate(cKDTree(x).query_ball_point(x[: case.n_fluid], radius)):
        out.update((i, j) for j in nb if j != i)
    return out


def _turning_wheel_params():
    """(backend, dim) for test_no_pair_lost_with_a_turning_wheel: every backend in 2D and
    3D, the HEAVY ones skipped as elsewhere; of the two defaults, jax-cells in 2D and numba
    in 3D run by default, their other dimension with ``pytest -m heavy`` (each dimension
    and each default backend is checked once; a repeat costs 10–25 s of compiles)."""
    out = []
    for b in REGISTRY:
        for dim in (2, 3):
            marks = ()
            if b in HEAVY:
                marks = pytest.mark.skip(reason=f"{b}: heavy compile; JAXSPH_ALL_BACKENDS=1 "
                                                "runs it")
            elif (b, dim) in (("jax-cells", 3), ("numba", 2)):
                marks = pytest.mark.heavy
            out.append(pytest.param(b, dim, marks=marks, id=f"{dim}-{b}"))
    return out


@pytest.mark.parametrize("backend, dim", _turning_wheel_params())
def test_no_pair_lost_with_a_turning_wheel(backend, dim):
    """After the flow moved (rebuilds happened), the list holds every pair within H of
    brute force — fluid, wheel samples and walls — and nothing beyond H + skin."""
    dx = 0.05 if dim == 2 else 0.1
    # The axle moved up to the column: paddles (from x ≈ 1.01 m) within reach of the water
    # (to x ≈ 0.98 m) from the first step.
    axle = (1.45, 0.6) if dim == 2 else (1.5, 0.6, 0.5)
    case = jaxsph.waterwheel(dim=dim, dx=dx, axle=axle, wheel_omega=4.0,
                             neighbour_backend=backend)
    assert case.config.neighbour_backend == backend
    assert case.neighbour_system.n_moving > 0
    state, obs = jaxsph.rollout(case, n_steps=30)  # the wheel's tip moves skin/2 in ~3
    assert bool(np.any(np.asarray(obs.neighbour_rebuilt)))
    assert not bool(np.any(np.asarray(obs.neighbour_overflow)))
    nsys = case.neighbour_system
    nbrs = nsys.update(case.neighbours, state.fluid.x, state.boundary.x,
                       x_moving=moving_positions(state))
    # Rebuild at exactly these positions, so the listed pairs are those within H + skin now.
    here = nsys.listed_positions(state.fluid.x, moving_positions(state))
    nbrs = nsys.restore(here, nbrs.capacities, 0, state.boundary.x)
    listed = pairs_of(case, nbrs)
    needed = brute_force(case, state, case.config.support_radius)
    assert needed <= listed, f"{len(needed - listed)} pairs within H missing"
    reach = brute_force(case, state, nsys.reach * (1 + 1e-6))
    assert listed <= reach, f"{len(listed - reach)} listed pairs beyond H + skin"
    assert any(case.n_fluid <= j < case.n_fluid + nsys.n_moving for _, j in listed)


@RESUME_REPEATS
def test_resume_is_bit_for_bit(backend, tmp_path):
    def case():
        return jaxsph.waterwheel(dim=2, dx=0.05, chunk_length=10, wheel_omega=4.0,
                                 neighbour_backend=backend)

    c = case()
    full, part = tmp_path / "full.h5", tmp_path / "part.h5"
    jaxsph.simulate(c, t_end=40 * c.config.dt, out=full, frame_every=20, progress=False)
    c = case()
    jaxsph.simulate(c, t_end=40 * c.config.dt, out=part, frame_every=20, progress=False)
    jaxsph.resume(part, frame=1, progress=False, overwrite=True)
    assert_same_file(part, full)
    assert jaxsph.load_case(part).config.neighbour_backend == backend


@STEP_BACKENDS_REPEATS
def test_gradient_matches_finite_differences(backend):
    import jax

    case = jaxsph.dambreak(dim=2, dx=0.1, viscosity=1e-3, neighbour_backend=backend)

    def loss(params):
        _, obs = jaxsph.rollout(case, params, n_steps=30)
        return jnp.mean(obs.kinetic_energy[-10:])

    grads = jax.grad(loss)(case.params)
    for name in ("viscosity", "stiffness"):
        fd = central_difference(loss, case.params, name)
        ad = float(getattr(grads, name))
        assert np.isfinite(ad) and ad != 0.0
        assert abs(ad - fd) <= 1e-4 * abs(fd), (backend, name, ad, fd)


@STEP_BACKENDS
def test_ensemble_equals_single_runs(backend):
    """Members that move differently rebuild at different steps: the batched update must
    give each member the rows it would have had alone."""
    case = jaxsph.waterwheel(dim=2, dx=0.05, neighbour_backend=backend)
    nus = [1e-4, 2e-2]
    n = 40
    final, obs = jaxsph.ensemble(case, jaxsph.sweep(case.params, viscosity=nus), n)
    rebuilt = np.asarray(obs.neighbour_rebuilt)
    for i, nu in enumerate(nus):
        state, single = jaxsph.rollout(
            case, dataclasses.replace(case.params, viscosity=jnp.asarray(nu)), n,
            checkpoint=False)
        np.testing.assert_allclose(np.asarray(final.fluid.x[i]), np.asarray(state.fluid.x),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(obs.wheel_angular_velocity[i], single.wheel_angular_velocity,
                                   rtol=1e-10, atol=1e-12)
        np.testing.assert_array_equal(rebuilt[i], np.asarray(single.neighbour_rebuilt))
    assert rebuilt.any()
