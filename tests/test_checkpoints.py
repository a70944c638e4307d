"""Checkpoint schemes as values (``core.checkpoints``): the older spellings map onto them, a
bad one is named, the jitted rollout is cached per scheme value, and every scheme gives
the values and the gradient of a run without checkpoints (float64)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.core.checkpoints import NESTED_MIN_STEPS, checkpoint_scheme
from jaxsph.run.rollout import CHECKPOINT_MODES, checkpoint_mode, compiled_rollout

SCHEMES = [jaxsph.StepCheckpoint(), jaxsph.NestedCheckpoint(), jaxsph.NestedCheckpoint(4),
           jaxsph.AutoCheckpoint(), True, "step", "nested"]
N = 9  # nested: 3 segments of 3; segment=4: 2 segments of 4 and a step after them


@pytest.mark.parametrize("old, scheme", [
    (False, jaxsph.NoCheckpoint()), (True, jaxsph.AutoCheckpoint()),
    ("step", jaxsph.StepCheckpoint()), ("nested", jaxsph.NestedCheckpoint()),
    (np.bool_(True), jaxsph.AutoCheckpoint())])
def test_old_spellings_map_onto_the_values(old, scheme):
    assert checkpoint_scheme(old) == scheme
    assert checkpoint_scheme(scheme) is scheme
    assert old in CHECKPOINT_MODES


@pytest.mark.parametrize("bad", ["sqrt", None, 1, 0.0, "Step", jaxsph.NestedCheckpoint])
def test_a_bad_scheme_is_named(bad):
    with pytest.raises(ValueError, match=r"checkpoint=.*use AutoCheckpoint\(\)") as e:
        checkpoint_scheme(bad)
    assert repr(bad) in str(e.value)


@pytest.mark.parametrize("segment", [0, -3, 2.5, True, "4"])
def test_a_bad_segment_is_named(segment):
    with pytest.raises(ValueError, match=f"segment={segment!r}"):
        jaxsph.NestedCheckpoint(segment)


def test_schemes_for_a_length():
    auto = jaxsph.AutoCheckpoint()
    assert auto.for_steps(NESTED_MIN_STEPS - 1) == jaxsph.StepCheckpoint()
    assert auto.for_steps(NESTED_MIN_STEPS) == jaxsph.NestedCheckpoint(16)  # ⌊√256⌋
    assert jaxsph.NestedCheckpoint().for_steps(31) == jaxsph.NestedCheckpoint(5)
    assert jaxsph.NestedCheckpoint(50).for_steps(31) == jaxsph.NestedCheckpoint(31)
    assert [checkpoint_mode(c, n) for c, n in [(True, 10), (True, 300), (False, 3),
                                               ("nested", 5), (jaxsph.StepCheckpoint(), 5)]] \
        == ["step", "nested", False, "nested", "step"]
    # values: hashed by their fields, so equal schemes share a cache entry
    assert hash(jaxsph.NestedCheckpoint(4)) == hash(jaxsph.NestedCheckpoint(4))
    assert jaxsph.NoCheckpoint() != jaxsph.StepCheckpoint()
    assert not jaxsph.NoCheckpoint().rematerialises_step
    assert all(checkpoint_scheme(c).rematerialises_step for c in SCHEMES)


@pytest.fixture(scope="module")
def tiny():
    case = jaxsph.dambreak(dim=2, dx=0.1, viscosity=1e-3)
    assert case.state.fluid.x.dtype == jnp.float64
    return case


def test_one_compiled_rollout_per_scheme_value(tiny):
    c, ns = tiny.config, tiny.neighbour_system
    assert compiled_rollout(c, ns, 7, True) is compiled_rollout(c, ns, 7, jaxsph.AutoCheckpoint())
    assert compiled_rollout(c, ns, 7, True) is compiled_rollout(c, ns, 7, "step")
    assert compiled_rollout(c, ns, 9, "nested") is compiled_rollout(c, ns, 9,
                                                                    jaxsph.NestedCheckpoint(3))
    assert compiled_rollout(c, ns, 7) is compiled_rollout(c, ns, 7, jaxsph.NoCheckpoint())
    with pytest.raises(ValueError, match="horizon's blocks of 3 steps"):
        compiled_rollout(c, ns, 9, jaxsph.NestedCheckpoint(4), gradient_horizon=3)


def _loss(case, scheme):
    def loss(params):
        _, obs = jaxsph.rollout(case, params, N, checkpoint=scheme)
        return jnp.mean(obs.kinetic_energy[-4:])
    return loss


@pytest.fixture(scope="module")
def reference(tiny):
    _, obs = jaxsph.rollout(tiny, n_steps=N, checkpoint=jaxsph.NoCheckpoint())
    return obs, jax.grad(_loss(tiny, jaxsph.NoCheckpoint()))(tiny.params)


# CI time: the nested ones are heavy (test_ensembles_fit's nested-checkpoint gradient test
# checks nesting by default); the rest of SCHEMES are these three.
@pytest.mark.parametrize("scheme", [SCHEMES[0]] + [pytest.param(s, marks=pytest.mark.heavy)
                                                   for s in SCHEMES[1:3]], ids=repr)
def test_every_scheme_gives_the_values_and_gradient_of_no_checkpoint(tiny, reference, scheme):
    obs0, grad0 = reference
    _, obs = jaxsph.rollout(tiny, n_steps=N, checkpoint=scheme)
    np.testing.assert_array_equal(obs.kinetic_energy, obs0.kinetic_energy)
    grad = jax.grad(_loss(tiny, scheme))(tiny.params)
    for name in ("viscosity", "stiffness"):
        g, g0 = float(getattr(grad, name)), float(getattr(grad0, name))
        assert g0 != 0.0
        np.testing.assert_allclose(g, g0, rtol=1e-10, err_msg=name)
