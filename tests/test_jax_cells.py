"""The 'jax-cells' backend (sort-based cell list inside XLA): what is specific to it.

The conformance suite (``test_backends.py``) and ``test_neighbours.py`` cover it with every
other backend; here: its rows equal the 'kdtree' backend's as sets (2D and 3D, with moving
wheel samples), a strip overflow is flagged inside jit and recovered by the regrow rule,
``update`` works under jit, vmap and grad, and rebuilds are deterministic.
"""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.core.rigid import moving_positions
from jaxsph.neighbours.system import make_neighbour_system, run_with_regrow
from jaxsph.run.rollout import compiled_rollout


def row_sets(rows, n_rows, fill):
    rows = np.asarray(rows)
    return {(i, int(j)) for i in range(n_rows) for j in rows[i] if j < fill}


def kdtree_twin(case, state):
    """A 'kdtree' system over the same search box as ``case``'s."""
    nsys = case.neighbour_system
    return make_neighbour_system(np.asarray(state.fluid.x), np.asarray(state.boundary.x),
                                 case.config.support_radius, case.config.skin,
                                 case.config.capacity_multiplier,
                                 x_moving=np.asarray(moving_positions(state)),
                                 origin=nsys.origin, box=nsys.box, backend="kdtree")


@pytest.mark.parametrize("dim", [2, 3])
def test_rows_equal_the_kdtree_backends_as_sets(dim):
    """With the fluid jostled and the wheel turned, a rebuild (the jitted update) lists the
    same merged and wall pairs as cKDTree at the same positions and capacities."""
    kw = (dict(dx=0.05, axle=(1.45, 0.6)) if dim == 2
          else dict(dx=0.1, axle=(1.5, 0.6, 0.5)))
    case = jaxsph.waterwheel(dim=dim, neighbour_backend="jax-cells", **kw)
    nsys = case.neighbour_system
    assert nsys.n_moving > 0
    rng = np.random.default_rng(dim)
    jostle = rng.uniform(-0.4, 0.4, case.state.fluid.x.shape) * case.config.dx
    state = dataclasses.replace(
        case.state, fluid=dataclasses.replace(case.state.fluid, x=case.state.fluid.x + jostle),
        wheel=dataclasses.replace(case.state.wheel, angle=jnp.asarray(0.3)))
    xw = moving_positions(state)
    far = dataclasses.replace(case.neighbours,
                              reference_position=case.neighbours.reference_position + 1e3)
    mine = jax.jit(lambda nb, xf, xb, xw: nsys.update(nb, xf, xb, x_moving=xw))(
        far, state.fluid.x, state.boundary.x, xw)
    here = nsys.listed_positions(state.fluid.x, xw)
    theirs = kdtree_twin(case, state).restore(here, mine.capacities, 0, state.boundary.x)
    assert not mine.overflow.host().any() and not theirs.overflow.host().any()
    n, n_total = case.n_fluid, nsys.n_total
    merged = row_sets(mine.merged, n, n_total)
    assert merged == row_sets(theirs.merged, n, n_total)
    assert row_sets(mine.walls, n, case.n_boundary) == row_sets(theirs.walls, n,
                                                                case.n_boundary)
    assert any(n <= j < n + nsys.n_moving for _, j in merged)  # wheel samples are listed
    # restore at the same reference gives the very same arrays (not only the same sets)
    again = nsys.restore(here, mine.capacities, 0, state.boundary.x)
    np.testing.assert_array_equal(again.merged, mine.merged)
    np.testing.assert_array_equal(again.walls, mine.walls)


def test_strip_overflow_is_flagged_and_recovered():
    """Too few slots per strip of cells: the jitted rebuild flags ``cell_list`` (and only
    what overflowed); the regrow rule grows the slots and the re-run equals a run that
    never overflowed."""
    case = jaxsph.dambreak(dim=2, dx=0.05, neighbour_backend="jax-cells")
    nsys, healthy = case.neighbour_system, case.neighbours
    caps = healthy.capacities
    tight = dataclasses.replace(healthy, capacities=dataclasses.replace(
        caps, cell_list=caps.cell_list // 3))
    far = dataclasses.replace(tight, reference_position=tight.reference_position + 1e3)
    update = jax.jit(lambda nb, xf, xb: nsys.update(nb, xf, xb))
    flags = update(far, case.state.fluid.x, case.state.boundary.x).overflow.host()
    assert flags.cell_list and not (flags.walls or flags.merged or flags.support)

    fn = compiled_rollout(case.config, nsys, 30)
    calls = []

    def run(nb):
        calls.append(nb.capacities.cell_list)
        final, final_nbrs, obs = fn(case.state, nb, case.params)
        return (final, obs), final_nbrs.overflow

    (final, obs), grown, regrowths = run_with_regrow(run, nsys, far, case.state)
    assert regrowths >= 1 and grown.capacities.cell_list > tight.capacities.cell_list
    assert calls[0] == tight.capacities.cell_list
    assert not bool(np.any(np.asarray(obs.neighbour_overflow)))
    reference, _, _ = fn(case.state, healthy, case.params)
    np.testing.assert_allclose(final.fluid.x, reference.fluid.x, rtol=0, atol=1e-12)


def test_update_under_jit_vmap_and_grad():
    """A batch of members, one moved past the skin and one not: vmapped updates give
    each the rows it gets alone; gradients flow through the update (the rows are
    integers: the gradient is that of the same sum with the rows held fixed)."""
    case = jaxsph.dambreak(dim=2, dx=0.05, neighbour_backend="jax-cells")
    nsys, nbrs, state = case.neighbour_system, case.neighbours, case.state
    shift = jnp.zeros_like(state.fluid.x).at[:, 0].add(0.6 * case.config.skin)
    batch = jnp.stack([state.fluid.x, state.fluid.x + shift])
    update = jax.jit(lambda nb, xf: nsys.update(nb, xf, state.boundary.x))
    batched = jax.jit(jax.vmap(lambda xf: nsys.update(nbrs, xf, state.boundary.x)))(batch)
    for b in range(2):
        alone = update(nbrs, batch[b])
        np.testing.assert_array_equal(batched.merged[b], alone.merged)
        np.testing.assert_array_equal(batched.reference_position[b], alone.reference_position)
    assert not np.array_equal(batched.merged[0], batched.merged[1])  # member 1 rebuilt

    x_all = nsys.all_positions(state.fluid.x, None, state.boundary.x)

    def pair_sum(xf, rows=None):
        rows = nsys.update(nbrs, xf, state.boundary.x).merged if rows is None else rows
        xj = jnp.concatenate([xf, x_all[case.n_fluid:-1], jnp.zeros((1, 2))])[rows]
        return jnp.sum((xf[:, None, :] - xj) ** 2 * (rows < nsys.n_total)[..., None])

    moved = state.fluid.x + shift
    grad = jax.jit(jax.grad(pair_sum))(moved)
    fixed = nsys.update(nbrs, moved, state.boundary.x).merged
    np.testing.assert_allclose(grad, jax.grad(pair_sum)(moved, fixed), rtol=1e-12)
    assert np.all(np.isfinite(np.asarray(grad)))


def test_rebuilds_are_deterministic_and_restore_repeats_the_run():
    """The same positions give the same rows bit for bit, and ``restore`` from a run's
    restart record rebuilds exactly the rows the run ended with."""
    case = jaxsph.waterwheel(dim=2, dx=0.05, wheel_omega=4.0, neighbour_backend="jax-cells")
    nsys = case.neighbour_system
    fn = compiled_rollout(case.config, nsys, 40)
    final, nbrs, obs = fn(case.state, case.neighbours, case.params)
    assert bool(np.any(np.asarray(obs.neighbour_rebuilt)))
    _, again, _ = fn(case.state, case.neighbours, case.params)
    np.testing.assert_array_equal(again.merged, nbrs.merged)
    record = nsys.restart_record(nbrs)
    back = nsys.restore(record["reference"], record["capacity"], record["error"],
                        final.boundary.x)
    np.testing.assert_array_equal(back.merged, nbrs.merged)
    np.testing.assert_array_equal(back.walls, nbrs.walls)
    np.testing.assert_array_equal(back.reference_position, nbrs.reference_position)
    assert back.capacities == nbrs.capacities
