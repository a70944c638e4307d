"""Neighbour lists: no pair lost (vs brute force), overflow recovery, skin-based rebuilds."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

import pytest

import jaxsph
import jaxsph.neighbours.system

BACKENDS = pytest.mark.parametrize("backend", ["kdtree", "jax-md"])


def small_dambreak(**kw):
    return jaxsph.dambreak(dim=2, dx=0.05, **kw)


def listed_pairs(case, nbrs, state):
    n, m = case.n_fluid, case.n_boundary
    merged = np.asarray(nbrs.merged)
    return {(i, int(j)) for i in range(n) for j in merged[i] if j < n + m}


def brute_force_pairs(case, state, radius):
    x = np.concatenate([np.asarray(state.fluid.x), np.asarray(state.boundary.x)])
    tree = cKDTree(x)
    out = set()
    for i, nb in enumerate(tree.query_ball_point(x[: case.n_fluid], radius)):
        out.update((i, j) for j in nb if j != i)
    return out


@BACKENDS
def test_no_pair_lost_after_motion(backend):
    case = small_dambreak(neighbour_backend=backend)
    assert case.config.neighbour_backend == backend
    state, obs = jaxsph.rollout(case, n_steps=120)
    assert bool(np.any(np.asarray(obs.neighbour_rebuilt)))
    nbrs = case.neighbour_system.update(case.neighbours, state.fluid.x, state.boundary.x)
    listed = listed_pairs(case, nbrs, state)
    needed = brute_force_pairs(case, state, case.config.support_radius)
    assert needed <= listed, f"{len(needed - listed)} interacting pairs missing"


def too_small(case):
    """A neighbour state with far too little room: allocated, without headroom, for a
    spread-out copy of the fluid (the first step sees the real positions, rebuilds and
    overflows)."""
    xf = np.asarray(case.state.fluid.x)
    centre = xf.mean(0)
    spread = jnp.asarray(centre + 1.6 * (xf - centre))
    return case.neighbour_system.allocate(spread, case.state.boundary.x, multiplier=1.0)


@BACKENDS
def test_overflow_is_recovered_and_changes_nothing(tmp_path, backend):
    reference_case = small_dambreak(chunk_length=20, neighbour_backend=backend)
    reference = jaxsph.simulate(reference_case, t_end=60 * reference_case.config.dt,
                                progress=False)
    assert reference.summary["neighbour_reallocations"] == 0

    case = small_dambreak(chunk_length=20, neighbour_backend=backend)
    case.neighbours = sparse = too_small(case)
    small = int(sparse.max_occupancy)
    result = jaxsph.simulate(case, t_end=60 * case.config.dt, progress=False)
    assert result.summary["neighbour_reallocations"] >= 1
    assert case.neighbours.max_occupancy > small
    np.testing.assert_allclose(result.state.fluid.x, reference.state.fluid.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.state.fluid.v, reference.state.fluid.v, rtol=0, atol=1e-10)


@BACKENDS
def test_rollout_recovers_from_overflow_eagerly(backend):
    case = small_dambreak(neighbour_backend=backend)
    ref_state, _ = jaxsph.rollout(case, n_steps=30)
    case.neighbours = too_small(case)
    state, obs = jaxsph.rollout(case, n_steps=30)
    assert not bool(np.any(np.asarray(obs.neighbour_overflow)))
    np.testing.assert_allclose(state.fluid.x, ref_state.fluid.x, rtol=0, atol=1e-12)


def test_list_is_rebuilt_only_when_particles_moved_past_half_the_skin():
    case = small_dambreak()
    state, obs = jaxsph.rollout(case, n_steps=150)
    rebuilt = np.asarray(obs.neighbour_rebuilt)
    assert 0 < rebuilt.sum() < 0.8 * rebuilt.size
    # At rest (first steps) nothing has moved far enough: no rebuild.
    assert not rebuilt[:3].any()
