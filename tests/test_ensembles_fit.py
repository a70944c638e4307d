"""Ensembles (vmap, sharding, compile-once), nested checkpointing, and parameter fitting."""
import dataclasses
import math
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.run.ensemble import compiled_ensemble
from jaxsph.run.rollout import compiled_rollout


@pytest.fixture(scope="module")
def small():
    return jaxsph.dambreak(dim=2, dx=0.1, viscosity=1e-3)


def test_sweep_matches_single_runs_and_compiles_once(small):
    n = 40
    batch = jaxsph.sweep(small.params, viscosity=[1e-4, 1e-3, 1e-2])
    _, obs = jaxsph.ensemble(small, batch, n)
    assert obs.kinetic_energy.shape == (3, n)
    for i, nu in enumerate([1e-4, 1e-3, 1e-2]):
        _, single = jaxsph.rollout(small, dataclasses.replace(small.params, viscosity=jnp.asarray(nu)),
                                   n, checkpoint=False)
        np.testing.assert_allclose(obs.kinetic_energy[i], single.kinetic_energy, rtol=1e-12)
    # a second sweep with other values reuses the compiled program
    jaxsph.ensemble(small, jaxsph.sweep(small.params, viscosity=[2e-4, 3e-3, 5e-2]), n)
    # (the very function ``ensemble`` calls: one per setup, cached)
    fn = compiled_ensemble(small.config, small.neighbour_system, n, False)
    assert fn._cache_size() == 1
    # and so does a single rollout called with different parameter values
    for nu in (1e-4, 1e-3):
        jaxsph.rollout(small, dataclasses.replace(small.params, viscosity=jnp.asarray(nu)), 7)
    assert compiled_rollout(small.config, small.neighbour_system, 7, True)._cache_size() == 1


def test_sweep_and_ensemble_reject_bad_input(small):
    with pytest.raises(ValueError, match="not a Params field"):
        jaxsph.sweep(small.params, viscocity=[1e-3])
    with pytest.raises(ValueError, match="one length"):
        jaxsph.sweep(small.params, viscosity=[1e-3, 1e-2], stiffness=[1e5])
    with pytest.raises(ValueError, match="batched"):
        jaxsph.ensemble(small, small.params, 5)


def test_sharded_ensemble_equals_unsharded(tmp_path):
    """Two forced CPU devices: the batch is split over them and the results do not change."""
    script = textwrap.dedent("""
        import jax, numpy as np
        jax.config.update("jax_enable_x64", True)
        import jaxsph
        assert len(jax.devices()) == 2, jax.devices()
        case = jaxsph.waterwheel(dim=2, dx=0.1, viscosity=1e-3)
        batch = jaxsph.sweep(case.params, viscosity=[1e-4, 1e-3, 1e-2, 3e-2])
        _, sharded = jaxsph.ensemble(case, batch, 30)
        _, single = jaxsph.ensemble(case, batch, 30, devices=jax.devices()[:1])
        devices = len(sharded.kinetic_energy.sharding.device_set)
        diff = max(float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float))))
                   for a, b in zip(jax.tree_util.tree_leaves(sharded), jax.tree_util.tree_leaves(single)))
        print("RESULT", devices, diff)
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    line = [l for l in out.stdout.splitlines() if l.startswith("RESULT")][-1]
    _, devices, diff = line.split()
    assert int(devices) == 2
    assert float(diff) <= 1e-12


@pytest.mark.heavy  # 30 s: the scheme rollout uses from 256 steps; fits and the README's
# gradients run shorter, with the per-step scheme that test_gradients checks by default
def test_nested_checkpointing_gives_the_same_gradient(small):
    def loss(params, mode):
        _, obs = jaxsph.rollout(small, params, 31, checkpoint=mode)  # 31 = 5·6 + 1
        return jnp.mean(obs.kinetic_energy[-10:])

    grads = [jax.grad(loss)(small.params, mode) for mode in ("step", "nested")]
    for g in grads[1:]:
        for name in ("viscosity", "stiffness"):
            np.testing.assert_allclose(getattr(g, name), getattr(grads[0], name), rtol=1e-10)
    _, o1 = jaxsph.rollout(small, small.params, 31, checkpoint="nested")
    _, o2 = jaxsph.rollout(small, small.params, 31, checkpoint=False)
    np.testing.assert_array_equal(o1.kinetic_energy, o2.kinetic_energy)
    with pytest.raises(ValueError, match="checkpoint"):
        jaxsph.rollout(small, small.params, 5, checkpoint="sqrt")


@pytest.mark.heavy  # 25 s: Adam's recovery; tests/test_fit_stops.py runs the Adam path by
# default, the shooting tests the default Gauss–Newton fit
def test_fit_recovers_viscosity_and_stiffness(small):
    """Targets made with ν*, k*; start 3× and 1/2.5× off; Adam on log-parameters."""
    true = dataclasses.replace(small.params, viscosity=jnp.asarray(2e-2))
    n = 40
    _, obs = jaxsph.rollout(small, true, n, checkpoint=False)
    targets = {"kinetic_energy": obs.kinetic_energy, "density_error_mean": obs.density_error_mean}
    init = dataclasses.replace(true, viscosity=true.viscosity * 3.0,
                               stiffness=true.stiffness / 2.5)
    res = jaxsph.fit(small, targets, n, init=init, iterations=100, progress=False)
    assert res.loss[res.best_iteration] < 1e-3 * res.loss[0]
    assert len(res.values["viscosity"]) == len(res.loss)
    np.testing.assert_allclose(float(res.params.viscosity), 2e-2, rtol=0.05)
    np.testing.assert_allclose(float(res.params.stiffness), float(true.stiffness), rtol=0.05)


def test_fit_rejects_bad_input(small):
    with pytest.raises(ValueError, match="not an observable"):
        jaxsph.fit(small, {"omega": np.zeros(5)}, 10)
    with pytest.raises(ValueError, match="not a Params field"):
        jaxsph.fit(small, {"kinetic_energy": np.zeros(5)}, 10, names=("viscocity",))
    with pytest.raises(ValueError, match="series"):
        jaxsph.fit(small, {"kinetic_energy": np.zeros(50)}, 10)


@pytest.mark.heavy  # 17 s: the regrow rule under vmap; the rule itself
# and the ensemble = single runs check run by default
def test_ensemble_regrows_when_a_later_member_overflows():
    """Member 0 stays at rest (no gravity), member 1 collapses and outgrows a tight
    neighbour list: the list must grow for member 1's overflow and both results must
    equal single runs."""
    from jaxsph.scenes import geometry
    from jaxsph.scenes.numerics import Numerics

    dx, v_ref = 0.1, 2 * math.sqrt(9.81 * 2.0)
    config, k = Numerics().resolve(2, dx, v_ref, rest_density=1000.0)
    config = dataclasses.replace(config, capacity_multiplier=1.0)
    params = jaxsph.Params.create(2, stiffness=k, viscosity=1e-3)
    case = jaxsph.make_case(geometry.fluid_block([0, 0], [1, 2], dx),
                            geometry.tank_walls([0, 0], [5, 2.5], dx), config, params,
                            tank_lower=[0, 0], tank_upper=[5, 2.5], v_ref=v_ref)
    start = case.neighbours
    batch = jaxsph.stack_params([dataclasses.replace(params, gravity=jnp.zeros(2)), params])
    _, obs, grown = jaxsph.ensemble(case, batch, 150, return_neighbours=True)
    assert grown.capacities.listed > start.capacities.listed  # the listed rows grew
    assert case.neighbours is start  # the case's own list is left alone
    assert not np.any(np.asarray(obs.neighbour_overflow))
    _, single = jaxsph.rollout(case, params, 150, checkpoint=False)
    np.testing.assert_allclose(obs.kinetic_energy[1], single.kinetic_energy, rtol=1e-12)


@pytest.mark.heavy  # 43 s; the regrow rule itself is covered by the ensemble's and the
# neighbour tests by default
def test_fit_regrows_its_list_without_a_new_function(small):
    """A fit started from a far too small list grows it (and leaves the case's alone); the
    loss is traced once per list shape, never once per iteration or per regrow: a second
    fit that grows the list the same way compiles nothing at all."""
    true = dataclasses.replace(small.params, viscosity=jnp.asarray(2e-2))
    n = 30
    _, obs = jaxsph.rollout(small, true, n, checkpoint=False)
    xf = np.asarray(small.state.fluid.x)
    centre = xf.mean(0)
    # allocated for a spread-out copy of the fluid, without headroom: the first rebuild
    # at the real positions overflows
    sparse = small.neighbour_system.allocate(jnp.asarray(centre + 1.6 * (xf - centre)),
                                             small.state.boundary.x, multiplier=1.0)
    start = small.neighbours
    init = dataclasses.replace(true, viscosity=true.viscosity * 2.0)
    res = jaxsph.fit(small, {"kinetic_energy": obs.kinetic_energy}, n, init=init,
                     iterations=3, progress=False, neighbours=sparse)
    assert small.neighbours is start
    assert res.regrowths >= 1 and res.neighbours.capacities != sparse.capacities
    assert res.traces == res.regrowths + 1  # the start shape, then one per grown shape
    assert len(res.loss) == 3 and np.all(np.isfinite(res.loss))
    # Other target values, the same growth path: every shape is compiled already.
    again = jaxsph.fit(small, {"kinetic_energy": 1.01 * obs.kinetic_energy}, n, init=init,
                       iterations=2, progress=False, neighbours=sparse)
    assert again.regrowths == res.regrowths
    assert again.traces == 0
    assert again.neighbours.capacities == res.neighbours.capacities
    # Started from the grown list, nothing grows.
    third = jaxsph.fit(small, {"kinetic_energy": obs.kinetic_energy}, n, init=init,
                       iterations=1, progress=False, neighbours=res.neighbours)
    assert third.regrowths == 0 and third.traces == 0
