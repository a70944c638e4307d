"""The 'numba' backend: the same rows as the kdtree backend, deterministic, one host call per
ensemble step that rebuilds only the members that moved, and the skin-0 rows within H.

The conformance tests every backend passes are in ``test_backends.py`` and
``test_neighbours.py``."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.core.rigid import moving_positions
from jaxsph.neighbours.numba_cells import NumbaCellSystem
from jaxsph.neighbours.system import make_neighbour_system


def wheel_case(dim):
    """A waterwheel whose paddles are within reach of the water from the start."""
    dx = 0.05 if dim == 2 else 0.1
    axle = (1.45, 0.6) if dim == 2 else (1.5, 0.6, 0.5)
    return jaxsph.waterwheel(dim=dim, dx=dx, axle=axle, neighbour_backend="numba")


def jittered(case, scale=0.2, seed=0):
    """Fluid positions off the lattice (no pair at exactly H + skin: the two backends
    round such ties differently)."""
    rng = np.random.default_rng(seed)
    xf = np.asarray(case.state.fluid.x)
    return jnp.asarray(xf + rng.normal(0.0, scale * case.config.dx, xf.shape), xf.dtype)


def systems(case, xf, skin=None, backends=("numba", "kdtree")):
    st, cfg = case.state, case.config
    skin = cfg.skin if skin is None else skin
    return [make_neighbour_system(xf, st.boundary.x, cfg.support_radius, skin, 1.25,
                                  x_moving=moving_positions(st), backend=b) for b in backends]


def row_sets(rows, fill):
    return [frozenset(int(j) for j in r if j < fill) for r in np.asarray(rows)]


@pytest.mark.parametrize("dim", [2, 3])
def test_rows_equal_kdtree_rows_as_sets(dim):
    case = wheel_case(dim)
    xf, xb, xw = jittered(case), case.state.boundary.x, moving_positions(case.state)
    mine, theirs = systems(case, xf)
    assert isinstance(mine, NumbaCellSystem) and mine.n_moving > 0
    a = mine.allocate(xf, xb, x_moving=xw)
    b = theirs.allocate(xf, xb, x_moving=xw)
    assert a.capacities == b.capacities  # same counts → same capacities
    assert row_sets(a.merged, mine.n_total) == row_sets(b.merged, theirs.n_total)
    assert row_sets(a.walls, mine.n_boundary) == row_sets(b.walls, theirs.n_boundary)
    # wheel samples are in the rows (particle order: fluid, moving, walls)
    merged = np.asarray(a.merged)
    assert np.any((merged >= mine.n_fluid) & (merged < mine.n_listed))
    # ... and the jitted update after a move gives the same sets as kdtree's
    moved = xf + 0.6 * case.config.skin
    up = [jax.jit(lambda nb, x, s=s: s.update(nb, x, xb, x_moving=xw)) for s in (mine, theirs)]
    ua, ub = up[0](a, moved), up[1](b, moved)
    assert row_sets(ua.merged, mine.n_total) == row_sets(ub.merged, theirs.n_total)
    assert not bool(ua.overflow.any())


def test_rows_are_deterministic_and_restored_bit_for_bit():
    case = wheel_case(3)
    xf, xb, xw = jittered(case, seed=1), case.state.boundary.x, moving_positions(case.state)
    first, second = systems(case, xf, backends=("numba", "numba"))  # two caches
    a = first.allocate(xf, xb, x_moving=xw)
    b = second.allocate(xf, xb, x_moving=xw)
    np.testing.assert_array_equal(a.merged, b.merged)
    np.testing.assert_array_equal(a.walls, b.walls)
    rec = first.restart_record(a)
    back = second.restore(rec["reference"], rec["capacity"], rec["error"], xb)
    np.testing.assert_array_equal(back.merged, a.merged)
    np.testing.assert_array_equal(back.walls, a.walls)
    # the jitted rebuild writes the same rows as the one outside jit
    far = dataclasses.replace(a, reference_position=a.reference_position + 1e3)
    again = jax.jit(lambda nb: first.update(nb, xf, xb, x_moving=xw))(far)
    np.testing.assert_array_equal(again.merged, a.merged)
    np.testing.assert_array_equal(again.walls, a.walls)


def test_overflow_is_flagged_not_dropped_silently():
    case = wheel_case(2)
    xf, xb, xw = jittered(case), case.state.boundary.x, moving_positions(case.state)
    (nsys,) = systems(case, xf, backends=("numba",))
    nbrs = nsys.allocate(xf, xb, x_moving=xw)
    # Squeezed to half its size, the fluid has ~4× the neighbours: the rows overflow.
    centre = np.asarray(xf).mean(0)
    squeezed = jnp.asarray(centre + 0.5 * (np.asarray(xf) - centre), xf.dtype)
    out = jax.jit(lambda nb: nsys.update(nb, squeezed, xb, x_moving=xw))(nbrs)
    assert bool(out.overflow.merged) and bool(out.overflow.listed)
    # the rows that are written hold real neighbours only
    x_all = np.asarray(nsys.all_positions(squeezed, xw, xb))
    merged = np.asarray(out.merged)
    d = np.linalg.norm(np.asarray(squeezed)[:, None] - x_all[merged], axis=-1)
    assert np.all(d[merged < nsys.n_total] < nsys.reach)


def test_points_outside_the_box_and_nan_are_searched_safely():
    x = np.array([[0.0, 0.0], [0.05, 0.0], [0.1, 0.0]])
    walls = np.array([[0.0, -0.05], [0.05, -0.05]])
    nsys = make_neighbour_system(x, walls, 0.1, 0.0, 1.2, backend="numba")
    nbrs = nsys.allocate(x, walls)
    # particles 0 and 1 far outside the box on the same side are still neighbours;
    # a NaN particle has none and finds none.
    out_x = jnp.asarray([[-50.0, 0.0], [-50.05, 0.0], [np.nan, 0.0]])
    out = nsys.update(nbrs, out_x, walls)
    sets = row_sets(out.merged, nsys.n_total)
    assert sets[0] == {1} and sets[1] == {0} and sets[2] == frozenset()


def test_ensemble_step_rebuilds_only_the_members_that_moved():
    case = wheel_case(2)
    xb, xw = case.state.boundary.x, moving_positions(case.state)
    xf = jittered(case)
    (nsys,) = systems(case, xf, backends=("numba",))
    nbrs = nsys.allocate(xf, xb, x_moving=xw)
    skin = case.config.skin
    rng = np.random.default_rng(2)
    far = xf + jnp.asarray(rng.normal(0.0, skin, xf.shape), xf.dtype)  # past skin/2
    near = xf + 0.2 * skin                                             # within skin/2
    members = jnp.stack([far, near, far[::-1]])

    def update(x, nb):
        return nsys.update(nb, x, xb, x_moving=xw)

    batched = jax.jit(jax.vmap(update, in_axes=(0, None)))
    single = jax.jit(update)
    nsys.stats.clear()
    out = batched(members, nbrs)
    jax.block_until_ready(out)
    assert nsys.stats == {"calls": 1, "members": 2}  # one host call, two rebuilds
    for b in range(len(members)):
        one = single(members[b], nbrs)
        for field in ("reference_position", "walls", "merged"):
            np.testing.assert_array_equal(getattr(out, field)[b], getattr(one, field))
    np.testing.assert_array_equal(out.merged[1], nbrs.merged)  # kept, not rebuilt
    # nobody moved: no host call at all
    nsys.stats.clear()
    jax.block_until_ready(batched(jnp.stack([near, near]), nbrs))
    assert nsys.stats == {}


def test_ensemble_host_rebuilds_match_the_rebuild_flags():
    """Through ``jaxsph.ensemble``: each member rebuilds exactly at its own flagged steps,
    with at most one host call per step."""
    case = jaxsph.dambreak(dim=2, dx=0.05, neighbour_backend="numba")
    nsys = case.neighbour_system
    params = jaxsph.sweep(case.params, viscosity=[1e-3, 2e-2])
    jaxsph.ensemble(case, params, 60)  # compile
    nsys.stats.clear()
    _, obs = jaxsph.ensemble(case, params, 60)
    flags = np.asarray(obs.neighbour_rebuilt)
    assert flags.shape == (2, 60) and 0 < flags.sum() < flags.size
    assert nsys.stats["members"] == flags.sum()
    assert nsys.stats["calls"] == np.any(flags, axis=0).sum()


@pytest.mark.parametrize("dim", [2, 3])
def test_skin_zero_rows_are_the_pruned_rows(dim):
    """With skin 0 ``within_support`` hands over the merged rows unpruned; they hold the
    same pairs within H as a list with a skin pruned to H."""
    case = wheel_case(dim)
    xf, xb, xw = jittered(case), case.state.boundary.x, moving_positions(case.state)
    (bare,) = systems(case, xf, skin=0.0, backends=("numba",))
    (skinned,) = systems(case, xf, backends=("numba",))
    a = bare.allocate(xf, xb, x_moving=xw)
    b = skinned.allocate(xf, xb, x_moving=xw)
    assert a.capacities.support == a.capacities.merged
    moved = xf + 0.01 * case.config.dx  # any motion rebuilds a skin-0 list
    a = jax.jit(lambda nb: bare.update(nb, moved, xb, x_moving=xw))(a)
    rows_a, a2 = bare.within_support(a, moved, xb, x_moving=xw)
    assert rows_a is a.merged and a2 is a  # no pruning pass
    rows_b, _ = skinned.within_support(b, moved, xb, x_moving=xw)
    assert row_sets(rows_a, bare.n_total) == row_sets(rows_b, skinned.n_total)
    # and nothing at or beyond H is in them
    x_all = np.asarray(bare.all_positions(moved, xw, xb))
    rows = np.asarray(rows_a)
    d = np.linalg.norm(np.asarray(moved)[:, None] - x_all[rows], axis=-1)
    assert np.all(d[rows < bare.n_total] < case.config.support_radius * (1 + 1e-6))
