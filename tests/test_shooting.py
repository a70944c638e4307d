"""Multiple-shooting fits from a reference trajectory (``jaxsph.fit(case, reference=...)``).

One tiny twin (coarse 2D waterwheel, 200 fluid particles, float64) shared by every test: a
reference written by ``simulate`` with ν*, the default k* and a wheel friction c_f* (the
builder's default is 0), cut into segments of one frame interval. The recovery fit and the
batch check use the same segments and fitted names, so they share one compiled program.
"""
import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.run import shooting
from jaxsph.run.sensitivity import Sensitivity

NU = 0.02
FRICTION = 20.0  # N·m·s per m; the wheel's I is ~40 kg·m²/m at dx 0.1: ~2 % of ω per segment
K = 10  # segment steps (one frame interval)
NAMES = ("viscosity", "stiffness", "wheel_friction")
START = (4, 5, 6, 7, 8, 9)  # frames 40…90 steps: the wheel first turns at step 62


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    case = jaxsph.waterwheel(dim=2, dx=0.1, viscosity=NU, wheel_friction=FRICTION,
                             chunk_length=K)
    path = tmp_path_factory.mktemp("shooting") / "reference.h5"
    jaxsph.simulate(case, t_end=0.45, out=path, frame_every=K, progress=False)
    return case, path


def test_shooting_fit_recovers_viscosity_stiffness_and_friction(twin):
    case, path = twin
    true = case.params
    init = dataclasses.replace(true, viscosity=true.viscosity * 3, stiffness=true.stiffness * 0.5,
                               wheel_friction=true.wheel_friction * 2)
    res = jaxsph.fit(case, reference=path, init=init, names=NAMES, segment_steps=K,
                     start_frames=START, progress=False)
    assert res.method == "gauss-newton" and res.segments.n_segments == len(START)
    assert res.loss[res.best_iteration] < 1e-6 * res.loss[0]
    for n in NAMES:
        np.testing.assert_allclose(float(getattr(res.params, n)), float(getattr(true, n)),
                                   rtol=0.05, err_msg=n)
    assert len(res.values["viscosity"]) == len(res.loss)


def test_segments_batched_equal_one_by_one_and_the_reference(twin):
    """The vmapped batch (the fit's own compiled residuals) gives what the segments give one
    at a time through ``rollout``, and at the true parameters it repeats the reference (the
    start states are the stored frames, wheel θ and ω included)."""
    case, path = twin
    seg = shooting.make_segments(case, path, K, start_frames=START)
    assert list(seg.start_frames) == list(START)
    assert seg.reference["velocity"].shape == (len(START), 1, case.n_fluid, 2)
    assert seg.reference["wheel_angular_velocity"].shape == (len(START), K)
    # the fit's own function (lru_cache): compiled already when the recovery test ran first
    fn, traces = shooting.loss_functions(case.config, case.neighbour_system, K, K,
                                         tuple(seg.quantities.items()), NAMES, "gauss-newton")

    def residuals(params):
        theta = {n: jnp.log(getattr(params, n)) for n in NAMES}
        (r, jac), overflow = fn(theta, params, seg.states, seg.neighbours, seg.reference,
                                seg.scale)
        assert not overflow.host().any()
        return np.asarray(r)

    # 3ν* as a strongly typed float64 like the fit's (jnp.asarray(0.06) is weak: a retrace)
    params = dataclasses.replace(case.params, viscosity=case.params.viscosity * 3)
    one_by_one = {q: [] for q in seg.quantities}
    for b in range(seg.n_segments):
        final, obs = jaxsph.rollout(case, params, K, state=seg.state(b),
                                    neighbours=seg.neighbour_list(b), checkpoint=False)
        for q in seg.quantities:
            one_by_one[q].append(final.fluid.v[None] if q == "velocity" else getattr(obs, q))
    expected = np.concatenate([
        (np.sqrt(w / np.size(seg.reference[q])) * (np.stack(one_by_one[q])
                                                    - np.asarray(seg.reference[q])) / seg.scale[q]
         ).ravel() for q, w in seg.quantities.items()])
    got = residuals(params)
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12 * np.abs(expected).max())
    assert np.sum(got**2) > 1e-3  # 3ν* is visibly off
    traced = traces[0]
    assert np.sum(residuals(case.params) ** 2) < 1e-12  # the truth repeats the reference
    assert traces[0] == traced  # new parameter values are not a new program


def test_default_segment_length_rule():
    """Default segments end where the informative tangents grew 10× after the impact; the
    friction's tangent (0 until the wheel turns) is left out of that rule."""
    steps = 40
    grow = 10.0 ** (np.arange(steps) / 10.0 - 0.5)  # 10× per 10 steps from step 5 on
    norm = {"viscosity": np.where(np.arange(steps) < 5, 1e-3, grow),
            "wheel_friction": np.where(np.arange(steps) < 5, 0.0, 1e-12 * 10.0 ** np.arange(steps))}
    sens = Sensitivity(wrt=tuple(norm), time=np.arange(steps) * 1e-3, fluid_position=norm,
                       fluid_velocity=norm, wheel_angle=norm, wheel_angular_velocity=norm,
                       norm=norm, growth_rate=norm, reference_step=5,
                       horizon={"viscosity": None, "wheel_friction": 3}, growth_factor=1e3,
                       window=10, wheel_omega=np.arange(steps) >= 5)
    assert shooting.informative_names(sens) == ["viscosity"]
    assert shooting.grown_after_impact(sens, "viscosity", shooting.DEFAULT_SEGMENT_GROWTH) == 10
    assert shooting.horizon_text(20, sens, 1e3) is None  # the friction's 3 steps do not count


def test_bad_references_and_segments_are_named(twin):
    case, path = twin
    traj = jaxsph.read_trajectory(path)
    with pytest.raises(ValueError, match="'dambreak' run but the case is a 'waterwheel'"):
        jaxsph.fit(case, reference=dataclasses.replace(
            traj, scenario={**traj.scenario, "name": "dambreak"}))
    with pytest.raises(ValueError, match=f"holds 150 fluid particles.*case {case.n_fluid}"):
        jaxsph.fit(case, reference=dataclasses.replace(traj, n_fluid=150))
    with pytest.raises(ValueError, match="dt=0.001 s.*build the case with dt=0.001"):
        jaxsph.fit(case, reference=dataclasses.replace(traj, config={**traj.config, "dt": 1e-3}))
    length = int(traj.steps[-1] // K * K)
    with pytest.raises(ValueError, match=f"segment_steps=500 is longer than the reference.*"
                                         f"at most {length}"):
        jaxsph.fit(case, reference=path, segment_steps=500)
    with pytest.raises(ValueError, match="segment_steps=15 is not a multiple.*use 10 or 20"):
        jaxsph.fit(case, reference=path, segment_steps=15)
    last = traj.n_frames - 1
    with pytest.raises(ValueError, match=f"start_frames \\[{last}\\]"):
        jaxsph.fit(case, reference=path, segment_steps=K, start_frames=[3, last])
    with pytest.raises(ValueError, match="quantity 'omega' is not"):
        jaxsph.fit(case, reference=path, segment_steps=K, quantities=["omega"])
    with pytest.raises(ValueError, match="'wheel_angular_velocity' is zero over every segment"):
        jaxsph.fit(case, reference=path, segment_steps=K, start_frames=[0, 1],
                   quantities=["wheel_angular_velocity"])
    with pytest.raises(ValueError, match="not both"):
        jaxsph.fit(case, {"kinetic_energy": np.ones(5)}, 10, reference=path)
    with pytest.raises(ValueError, match="H5MD trajectory file"):
        jaxsph.fit(case, reference=42)
    with pytest.raises(ValueError, match="gauss-newton.*reference"):
        jaxsph.fit(case, {"kinetic_energy": np.ones(5)}, 10, method="gauss-newton")
