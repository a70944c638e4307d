"""Multiple-shooting fits from a reference trajectory (``jaxsph.fit_reference(case, ...)``).

One tiny twin (coarse 2D waterwheel, 200 fluid particles, float64) shared by most tests: a
reference written by ``simulate`` with ν*, the default k* and a wheel friction c_f* (the
builder's default is 0), cut into segments of one frame interval. The recovery fit and the
batch check use the same segments and fitted names, so they share one compiled program.
The same twin written with ``simulate``'s default frames (every chunk, 50 steps) is the
default-path test.
"""
import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import once_for_all_workers
from jaxsph.run import shooting
from jaxsph.run.sensitivity import Sensitivity

NU = 0.02
FRICTION = 20.0  # N·m·s per m; the wheel's I is ~40 kg·m²/m at dx 0.1: ~2 % of ω per segment
K = 10  # segment steps (one frame interval)
NAMES = ("viscosity", "stiffness", "wheel_friction")
START = (4, 5, 6, 7, 8, 9)  # frames 40…90 steps: the wheel first turns at step 62


def twin_case():
    return jaxsph.waterwheel(dim=2, dx=0.1, viscosity=NU, wheel_friction=FRICTION,
                             chunk_length=K)


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    """The case, and its reference written once for both xdist workers."""
    folder = once_for_all_workers(
        tmp_path_factory, "shooting_reference",
        lambda f: jaxsph.simulate(twin_case(), t_end=0.45, out=f / "reference.h5",
                                  frame_every=K, progress=False))
    return twin_case(), folder / "reference.h5"


@pytest.mark.heavy  # the three-parameter twin (52 s); by default the Gauss–Newton path is
# covered by test_fit_from_a_reference_with_default_frames and tests/test_fit_stops.py
def test_shooting_fit_recovers_viscosity_stiffness_and_friction(twin):
    case, path = twin
    true = case.params
    init = dataclasses.replace(true, viscosity=true.viscosity * 3, stiffness=true.stiffness * 0.5,
                               wheel_friction=true.wheel_friction * 2)
    # check_horizon=False: the segments are given, skip the sensitivity probe (its warning
    # is the default-frames test's business)
    res = jaxsph.fit_reference(case, path, init=init, names=NAMES, segment_steps=K,
                     start_frames=START, progress=False, check_horizon=False)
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


def _synthetic_sensitivity(steps=60, ref=5):
    """A ``Sensitivity`` whose viscosity tangent grows 10× per 10 steps from step ``ref`` on
    (2× after 4 steps, 10× after 10), and a friction tangent that is 0 until then."""
    i = np.arange(steps)
    norm = {"viscosity": np.where(i < ref, 1e-3, 10.0 ** ((i - ref) / 10.0)),
            "wheel_friction": np.where(i < ref, 0.0, 1e-12 * 10.0 ** i)}
    return Sensitivity(wrt=tuple(norm), time=i * 1e-3, fluid_position=norm,
                       fluid_velocity=norm, wheel_angle=norm, wheel_angular_velocity=norm,
                       norm=norm, growth_rate=norm, reference_step=ref,
                       horizon={"viscosity": 30, "wheel_friction": 3}, growth_factor=1e3,
                       window=10, wheel_omega=i >= ref)


def test_default_segment_length_rule():
    """Default segments end where the informative tangents grew 2× after the impact (the
    friction's tangent, 0 until the wheel turns, is left out), rounded down to whole frames;
    one frame interval while the tangent grows at most 10× in it; else one segment per frame
    of the 2× length. Given segments longer than that draw the warning text."""
    sens = _synthetic_sensitivity()
    assert shooting.informative_names(sens) == ["viscosity"]
    assert shooting.grown_after_impact(sens, "viscosity", shooting.DEFAULT_SEGMENT_GROWTH) == 4
    assert shooting.grown_after_impact(sens, "viscosity", shooting.FRAME_SEGMENT_GROWTH) == 10
    assert shooting.horizon_text(20, sens, 1e3) is None  # the friction's 3 steps do not count
    assert shooting.segment_length(sens, 2, 50, 100)[0] == 4  # dense frames: whole frames
    assert shooting.segment_length(sens, 3, 50, 100)[0] == 3
    k, why = shooting.segment_length(sens, 10, 50, 100)  # a frame 10 steps on: still one
    assert k == 10 and "one frame interval" in why
    k, why = shooting.segment_length(sens, 50, 50, 100)  # simulate's default frames
    assert k == 4 and "sparser: one segment per frame" in why and "viscosity grows 2×" in why
    assert shooting.long_segment_text(4, 4, why, sens) is None
    text = shooting.long_segment_text(50, 4, why, sens)
    assert "segment_steps=50 is longer than the default of 4 steps" in text
    assert "past the 1000× horizon of 30 steps" in text


def test_bad_references_and_segments_are_named(twin):
    case, path = twin
    traj = jaxsph.read_trajectory(path)
    with pytest.raises(ValueError, match="'dambreak' run but the case is a 'waterwheel'"):
        jaxsph.fit_reference(case, dataclasses.replace(
            traj, scenario={**traj.scenario, "name": "dambreak"}))
    with pytest.raises(ValueError, match=f"holds 150 fluid particles.*case {case.n_fluid}"):
        jaxsph.fit_reference(case, dataclasses.replace(traj, n_fluid=150))
    with pytest.raises(ValueError, match="dt=0.001 s.*build the case with dt=0.001"):
        jaxsph.fit_reference(case, dataclasses.replace(traj, config={**traj.config, "dt": 1e-3}))
    length = int(traj.steps[-1] // K * K)
    with pytest.raises(ValueError, match=f"segment_steps=500 is longer than the reference.*"
                                         f"at most {length}"):
        jaxsph.fit_reference(case, path, segment_steps=500)
    with pytest.raises(ValueError, match="segment_steps=15 is not a multiple.*use 10 or 20"):
        jaxsph.fit_reference(case, path, segment_steps=15)
    last = traj.n_frames - 1
    with pytest.raises(ValueError, match=f"start_frames \\[{last}\\]"):
        jaxsph.fit_reference(case, path, segment_steps=K, start_frames=[3, last])
    with pytest.raises(ValueError, match="quantity 'omega' is not"):
        jaxsph.fit_reference(case, path, segment_steps=K, quantities=["omega"])
    with pytest.raises(ValueError, match="'wheel_angular_velocity' is zero over every segment"):
        jaxsph.fit_reference(case, path, segment_steps=K, start_frames=[0, 1],
                             quantities=["wheel_angular_velocity"])
    # the old spelling still reaches fit_reference, and says so
    with pytest.raises(ValueError, match="not both"), \
            pytest.warns(DeprecationWarning, match="jaxsph.fit_reference"):
        jaxsph.fit(case, {"kinetic_energy": np.ones(5)}, 10, reference=path)
    with pytest.raises(ValueError, match="H5MD trajectory file"):
        jaxsph.fit_reference(case, 42)
    with pytest.raises(ValueError, match="gauss-newton.*reference"):
        jaxsph.fit(case, {"kinetic_energy": np.ones(5)}, 10, method="gauss-newton")


def test_fit_from_a_reference_with_default_frames(tmp_path):
    """A reference written by ``simulate`` with its default frames (every chunk: 50 steps,
    sparser than trustworthy segments) is fitted from 3ν*, 0.5k* with every default:
    segments of the measured 2× length start at each frame and are scored on the wheel's ω
    of every step (the velocities need a frame inside a segment). The earlier rule ran
    50-step segments and stalled (ν at 3.2ν* after 8 iterations, k at 0.64k*)."""
    case = jaxsph.waterwheel(dim=2, dx=0.1, viscosity=NU, wheel_friction=FRICTION)
    path = tmp_path / "ref.h5"
    jaxsph.simulate(case, t_end=1.0, out=path, progress=False)
    traj = jaxsph.read_trajectory(path)
    assert list(traj.steps[:3]) == [0, 50, 100]  # the default frame interval: one chunk
    true = case.params
    init = dataclasses.replace(true, viscosity=true.viscosity * 3, stiffness=true.stiffness * 0.5)
    res = jaxsph.fit_reference(case, path, init=init, names=("viscosity", "stiffness"),
                     progress=False)
    seg = res.segments
    assert seg.steps < seg.frame_interval == 50
    assert seg.dropped == ("velocity",) and list(seg.quantities) == ["wheel_angular_velocity"]
    assert list(seg.start_frames) == list(range(seg.n_segments)) and seg.n_segments >= 4
    for n in ("viscosity", "stiffness"):
        np.testing.assert_allclose(float(getattr(res.params, n)), float(getattr(true, n)),
                                   rtol=0.05, err_msg=n)
    # named particle quantities cannot be compared there: refused with the fix
    with pytest.raises(ValueError, match=r"\['velocity'\] are compared at the reference's "
                                         r"frames, every 50 steps.*frame_every="):
        shooting.make_segments(case, path, seg.steps, quantities=["velocity"])


def test_sparse_frames_without_per_step_data_are_refused_with_the_fix(tmp_path):
    """No wheel: with frames sparser than the segments nothing per-step is left to score
    (the default compares velocities at frames), so the segments are refused before any
    iteration with the frame interval needed and a ``simulate`` call — which, run as given,
    writes such frames."""
    case = jaxsph.dambreak(dim=2, dx=0.2)
    path = tmp_path / "ref.h5"
    jaxsph.simulate(case, t_end=55 * case.config.dt, out=path, progress=False)
    assert list(jaxsph.read_trajectory(path).steps) == [0, 50, 55]
    with pytest.raises(ValueError, match=r"frames every 50 steps.*frames every 7 steps") as err:
        shooting.make_segments(case, path, 7)
    call = str(err.value).split("e.g. ")[1].split(" (frames go")[0]
    assert call.startswith("jaxsph.simulate(") and "frame_every=7" in call
    assert "velocity" in str(err.value)
    eval(call.replace("jaxsph.simulate(", "jaxsph.simulate(progress=False, case="), {
        "jaxsph": jaxsph, "dataclasses": dataclasses, "case": case})
    assert list(jaxsph.read_trajectory(tmp_path / "ref_every7.h5").steps[:3]) == [0, 7, 14]
