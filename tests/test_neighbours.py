"""Neighbour lists: no pair lost (vs brute force), overflow recovery, skin-based rebuilds."""
import dataclasses
import os
import re

import jax
import jax.numpy as jnp
import numpy as np

import pytest

import jaxsph
from jaxsph.core.rigid import moving_positions
from jaxsph.run.rollout import compiled_rollout
from jaxsph.neighbours.system import (BACKENDS as REGISTRY, NEIGHBOUR_BACKENDS, Capacities, NeighbourSystem,
                                      Overflow, backend_class, make_neighbour_system,
                                      resolve_backend, restart_record, run_with_regrow)

# Every pair of brute force, per backend, is in test_backends.py (with a turning wheel).
# jax-md (a default nowhere) compiles slowly: its overflow recovery is a heavy test
# jax-cells (the GPU default) compiles its in-XLA cell list for 20–30 s a test on 2 CPU
# cores: its own overflow, update-under-grad and pair checks stay in the default suite
# (test_jax_cells.py, test_backends.py::test_no_pair_lost_with_a_turning_wheel); the
# repeats here of the driver's rules, the same for every backend, are heavy too.
HEAVY_HERE = ("jax-md", "jax-cells")
BACKENDS = pytest.mark.parametrize("backend", [
    pytest.param(b, marks=pytest.mark.heavy) if b in HEAVY_HERE else b for b in REGISTRY])
# The driver's side of the regrow rule is the same for every backend: the two defaults.
DEFAULT_BACKENDS = pytest.mark.parametrize("backend", [
    "numba", pytest.param("jax-cells", marks=pytest.mark.heavy)])


def small_dambreak(**kw):
    return jaxsph.dambreak(dim=2, dx=0.05, **kw)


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
    assert result.neighbours.max_occupancy > small  # the run's list grew ...
    assert case.neighbours is sparse  # ... and the case's own was left alone
    np.testing.assert_allclose(result.state.fluid.x, reference.state.fluid.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.state.fluid.v, reference.state.fluid.v, rtol=0, atol=1e-10)


@DEFAULT_BACKENDS
def test_rollout_recovers_from_overflow_eagerly(backend):
    case = small_dambreak(neighbour_backend=backend)
    ref_state, _ = jaxsph.rollout(case, n_steps=30)
    case.neighbours = sparse = too_small(case)
    state, obs, grown = jaxsph.rollout(case, n_steps=30, return_neighbours=True)
    assert not bool(np.any(np.asarray(obs.neighbour_overflow)))
    np.testing.assert_allclose(state.fluid.x, ref_state.fluid.x, rtol=0, atol=1e-12)
    assert case.neighbours is sparse
    assert grown.capacities != sparse.capacities
    # The grown list passed back in needs no growing: the same result from it directly.
    again, obs2 = jaxsph.rollout(case, n_steps=30, neighbours=grown)
    np.testing.assert_array_equal(np.asarray(again.fluid.x), np.asarray(state.fluid.x))


def test_list_is_rebuilt_only_when_particles_moved_past_half_the_skin():
    case = small_dambreak()
    state, obs = jaxsph.rollout(case, n_steps=150)
    rebuilt = np.asarray(obs.neighbour_rebuilt)
    assert 0 < rebuilt.sum() < 0.8 * rebuilt.size
    # At rest (first steps) nothing has moved far enough: no rebuild.
    assert not rebuilt[:3].any()


@DEFAULT_BACKENDS
def test_regrow_rule_reports_growths_and_leaves_its_input_alone(backend):
    """``run_with_regrow``: grows only on overflow, counts the growths, returns the list it
    succeeded with; the flags a run reports decide which parts grow."""
    case = small_dambreak(neighbour_backend=backend)
    nsys, sparse = case.neighbour_system, too_small(case)
    fn = compiled_rollout(case.config, nsys, 20)
    calls = []

    def run(nb):
        calls.append(nb.capacities)
        final, final_nbrs, obs = fn(case.state, nb, case.params)
        return obs, final_nbrs.overflow

    obs, grown, regrowths = run_with_regrow(run, nsys, sparse, case.state)
    assert regrowths >= 1 and len(calls) == regrowths + 1
    assert grown.capacities == calls[-1] and not bool(np.any(np.asarray(obs.neighbour_overflow)))
    assert sparse.capacities == calls[0]  # the input list itself is unchanged
    # A healthy list runs once and comes back as it was.
    obs, same, regrowths = run_with_regrow(run, nsys, grown, case.state)
    assert regrowths == 0 and same is grown
    # A run that overflows for ever ends in the error after the allowed growths.
    with pytest.raises(jaxsph.NeighbourOverflowError, match="still overflowing after 2"):
        run_with_regrow(lambda nb: (None, dataclasses.replace(Overflow.none(), listed=True)),
                        nsys, grown, case.state, max_reallocations=2)
    # ... or at once, when the part that overflowed cannot grow any more.
    full = nsys.grow(grown, case.state.fluid.x, case.state.boundary.x,
                     x_moving=moving_positions(case.state), factor=100.0)
    assert full.capacities.merged == full.capacities.listed + full.capacities.walls
    with pytest.raises(jaxsph.NeighbourOverflowError, match="already holds every possible"):
        run_with_regrow(lambda nb: (None, dataclasses.replace(Overflow.none(), merged=True)),
                        nsys, full, case.state)
    # Only the flagged part grows.
    bigger = nsys.grow(grown, case.state.fluid.x, case.state.boundary.x,
                       overflow=dataclasses.replace(Overflow.none(), walls=jnp.asarray(True)),
                       x_moving=moving_positions(case.state))
    assert bigger.capacities.walls > grown.capacities.walls
    assert bigger.capacities.merged >= grown.capacities.merged


def test_capacities_and_flags_keep_the_restart_layout():
    caps = Capacities(listed=25, cell_list=-1, walls=19, merged=27, support=16)
    arr = caps.to_array()
    assert arr.dtype == np.int64 and arr.tolist() == [25, -1, 19, 27, 16]
    assert Capacities.from_array(arr) == caps
    with pytest.raises(ValueError, match="5 entries"):
        Capacities.from_array([1, 2, 3])
    assert Overflow.none().to_code() == 0
    for name, code in [("listed", 1), ("cell_list", 2), ("walls", 16), ("merged", 32),
                       ("support", 64)]:
        flags = dataclasses.replace(Overflow.none(), **{name: jnp.asarray(True)})
        assert flags.to_code() == code and bool(flags.any())
        assert Overflow.from_code(code).host() == flags.host()
    # jax-md's own error codes (written by older versions) read back as the same failures
    assert Overflow.from_code(1).host().listed and Overflow.from_code(4).host().cell_list
    # (B,) flags of an ensemble combine over the members, and two sets combine with |
    batch = dataclasses.replace(Overflow.none(), merged=jnp.asarray([False, True]))
    assert batch.host() == dataclasses.replace(Overflow.none(), merged=True).host()
    both = Overflow.from_code(1) | Overflow.from_code(32)
    assert both.to_code() == 33


def test_backend_registry():
    assert set(NEIGHBOUR_BACKENDS) == {"auto", *REGISTRY}
    with pytest.raises(ValueError, match=re.escape(f"choose one of {list(NEIGHBOUR_BACKENDS)}")):
        resolve_backend("octree")
    assert resolve_backend("auto") == ("numba" if jax.default_backend() == "cpu" else "jax-cells")
    x = np.array([[0.0, 0.0], [0.05, 0.0], [0.1, 0.0]])
    walls = np.array([[0.0, -0.05], [0.05, -0.05]])
    for name in REGISTRY:
        cls = backend_class(name)
        assert issubclass(cls, NeighbourSystem) and cls.name == name
        if name == "jax-md" and not os.environ.get("JAXSPH_ALL_BACKENDS"):
            continue  # its cell list compiles for ~9 s: JAXSPH_ALL_BACKENDS=1 allocates it too
        nsys = make_neighbour_system(x, walls, 0.1, 0.02, 1.2, backend=name)
        assert isinstance(nsys, cls)
        nbrs = nsys.allocate(x, walls, x_moving=np.zeros((0, 2)))  # (0, D): no moving samples
        same = nsys.allocate(x, walls)
        np.testing.assert_array_equal(nbrs.merged, same.merged)
        rec = restart_record(nbrs)
        back = nsys.restore(rec["reference"], rec["capacity"], rec["error"], walls)
        assert back.capacities == nbrs.capacities
        np.testing.assert_array_equal(back.merged, nbrs.merged)
        with pytest.raises(ValueError, match="no moving samples"):
            nsys.allocate(x, walls, x_moving=np.zeros((1, 2)))


def test_the_same_scene_built_twice_shares_its_system_and_compiled_rollout():
    """``make_neighbour_system`` returns one system for the same inputs (a system is a
    static argument of the compiled rollouts, hashed by identity): a scene built again in
    the same process reuses what was compiled for it; another scene gets its own."""
    a, b = jaxsph.dambreak(dim=2, dx=0.1), jaxsph.dambreak(dim=2, dx=0.1)
    assert a.neighbour_system is b.neighbour_system
    assert compiled_rollout(a.config, a.neighbour_system, 5) is compiled_rollout(
        b.config, b.neighbour_system, 5)
    other = jaxsph.dambreak(dim=2, dx=0.1, width=0.8)
    assert other.neighbour_system is not a.neighbour_system
    with jax.enable_x64(False):  # a session in float32: its own system, its own programs
        f32 = jaxsph.dambreak(dim=2, dx=0.1)
        assert f32.neighbour_system is not a.neighbour_system
        assert jaxsph.rollout(f32, n_steps=5)[1].kinetic_energy.dtype == np.float32
    np.testing.assert_array_equal(jaxsph.rollout(a, n_steps=5)[1].kinetic_energy,
                                  jaxsph.rollout(b, n_steps=5)[1].kinetic_energy)
