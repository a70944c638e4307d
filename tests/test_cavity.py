"""Lid-driven cavity: the builder's geometry and moving lid, the scene-file
and rebuild routes, the lid driving the flow the right way (and nothing else driving it),
and the coarse centreline shape against Ghia et al. (1982) at a stated loose tolerance."""
import dataclasses
import importlib.util
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from jaxsph.run.rollout import rollout
from jaxsph.scenes import registry, scenefile
from jaxsph.scenes.cavity import lid_driven_cavity, lid_samples
from jaxsph.scenes.geometry import tank_walls

EXPERIMENT = Path(__file__).resolve().parents[1] / "experiments" / "cavity.py"


def _experiment():
    spec = importlib.util.spec_from_file_location("cavity_experiment", EXPERIMENT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_geometry_and_lid():
    case = lid_driven_cavity(dx=0.1, lid_velocity=-2.0, viscosity=0.02, layers=3)
    xb, vb = np.asarray(case.state.boundary.x), np.asarray(case.state.boundary.v)
    lid = lid_samples(xb, 1.0)
    # the lid: the 3 rows of samples over the fluid (10 per row), the corner columns at rest
    assert lid.sum() == 30 == case.geometry["n_lid_samples"]
    assert np.all(xb[lid, 1] > 1.0) and np.all((xb[lid, 0] > 0) & (xb[lid, 0] < 1))
    np.testing.assert_array_equal(vb[lid], np.tile([-2.0, 0.0], (30, 1)))
    np.testing.assert_array_equal(vb[~lid], 0.0)
    x = np.asarray(case.state.fluid.x)
    assert case.n_fluid == 100 and x.min() == pytest.approx(0.05) and x.max() == pytest.approx(0.95)
    assert case.geometry["reynolds_number"] == pytest.approx(100.0)  # 2 m/s · 1 m / 0.02
    assert case.config.pressure_clamp == "none" and float(np.linalg.norm(case.params.gravity)) == 0
    assert case.geometry["v_ref"] == 2.0  # the lid's speed sets the CFL speed
    # a given clamp is kept; the lid must move
    assert lid_driven_cavity(dx=0.1, pressure_clamp="hard").config.pressure_clamp == "hard"
    with pytest.raises(ValueError, match="lid_velocity=0 leaves the cavity at rest"):
        lid_driven_cavity(dx=0.1, lid_velocity=0.0)
    with pytest.raises(ValueError, match="size=0.2 m is only 2·dx"):
        lid_driven_cavity(dx=0.1, size=0.2)
    # 3D: the lid lies over the fluid in x and z (4 × 4 per layer of a 4-cell cube)
    walls = tank_walls([0.0] * 3, [1.0] * 3, 0.25, layers=2)
    lid = lid_samples(walls, 1.0)
    assert lid.sum() == 2 * 16 and np.all(walls[lid, 1] > 1.0)
    assert np.all((np.delete(walls[lid], 1, axis=1) > 0) & (np.delete(walls[lid], 1, axis=1) < 1))


def test_scene_file_and_rebuild_give_the_same_case():
    assert registry.BUILDERS["lid_driven_cavity"] is lid_driven_cavity
    text = ("[scene]\nbuilder = 'lid_driven_cavity'\ndx = 0.1\n[cavity]\nsize = 1.0\n"
            "lid_velocity = 0.5\n[params]\nviscosity = 0.005\n")
    got = scenefile.parse_scene(text).build()
    want = lid_driven_cavity(dx=0.1, lid_velocity=0.5, viscosity=0.005)
    assert got.config == want.config and got.scenario == want.scenario
    np.testing.assert_array_equal(got.state.boundary.v, want.state.boundary.v)
    again = registry.rebuild_case(want.scenario, want.config.to_dict(),
                                  {k: np.asarray(v).tolist() for k, v in vars(want.params).items()})
    assert again.config == want.config
    np.testing.assert_array_equal(again.state.boundary.v, want.state.boundary.v)
    np.testing.assert_array_equal(again.state.fluid.x, want.state.fluid.x)
    with pytest.raises(ValueError, match="lid_velocity does not apply to builder 'dambreak'"):
        scenefile.parse_scene("[scene]\nbuilder = 'dambreak'\n[cavity]\nlid_velocity = 1.0\n")


@pytest.fixture(scope="module")
def coarse():
    """One 20 × 20 cavity (dt = 0.02 s): every run below shares its compiled rollout."""
    return lid_driven_cavity(dx=0.05)


def _with_lid(case, factor):
    b = case.state.boundary
    return dataclasses.replace(case.state, boundary=dataclasses.replace(b, v=factor * b.v))


def test_lid_drives_the_flow_and_nothing_else_does(coarse):
    n = 25  # 0.5 s: the lid's shear layer has reached about 2·sqrt(ν t) = 0.14 m down
    fwd, obs = rollout(coarse, n_steps=n, checkpoint=False)
    x, v = np.asarray(fwd.fluid.x), np.asarray(fwd.fluid.v)
    top, bottom = x[:, 1] > 0.9, x[:, 1] < 0.5
    assert v[top, 0].mean() > 0.15  # dragged along +x, the lid's sense
    assert abs(v[bottom, 0].mean()) < 0.2 * v[top, 0].mean()
    # the mirror image: the lid moving along −x gives the flow mirrored in x = L/2
    back, _ = rollout(coarse, n_steps=n, state=_with_lid(coarse, -1.0), checkpoint=False)
    x0 = np.asarray(coarse.state.fluid.x)
    partner = np.lexsort((x0[:, 1], x0[:, 0]))[np.lexsort((x0[:, 1], 1.0 - x0[:, 0]))]
    xb, vb = np.asarray(back.fluid.x)[partner], np.asarray(back.fluid.v)[partner]
    np.testing.assert_allclose(xb[:, 0], 1.0 - x[:, 0], atol=1e-5)
    np.testing.assert_allclose(xb[:, 1], x[:, 1], atol=1e-5)
    np.testing.assert_allclose(vb * [-1, 1], v, atol=2e-3)
    # the lid at rest: only the start lattice's settling moves the fluid, far less
    rest, obs_rest = rollout(coarse, n_steps=n, state=_with_lid(coarse, 0.0), checkpoint=False)
    assert float(obs_rest.kinetic_energy[-1]) < 0.01 * float(obs.kinetic_energy[-1])


def test_coarse_centrelines_follow_ghia(coarse):
    """20 × 20 particles to t = 10 s (about steady at this resolution), profiles averaged
    over the last 4 s: u within 0.14 U_lid and v within 0.1 U_lid of Ghia at every tabulated
    interior point (measured 0.100 and 0.069; with the walls' own velocity in the viscous
    term, wall_viscosity='sample', u misses by 0.179). experiments/cavity.py measures the
    real deviation at 50 × 50."""
    exp = _experiment()
    ref_u, ref_v = exp.ghia(exp.GHIA_U, "u_Re100"), exp.ghia(exp.GHIA_V, "v_Re100")
    y_u, x_v = jnp.asarray(ref_u[:, 0]), jnp.asarray(ref_v[:, 0])
    state, us, vs = coarse.state, [], []
    for k in range(20):  # 20 × 25 steps × 0.02 s = 10 s
        state, _ = rollout(coarse, n_steps=25, state=state, checkpoint=False)
        if k >= 12:
            u, v = exp.centrelines(coarse, state, y_u, x_v)
            us.append(u)
            vs.append(v)
    u, v = np.mean(us, 0), np.mean(vs, 0)
    inner_u, inner_v = (ref_u[:, 0] > 0) & (ref_u[:, 0] < 1), (ref_v[:, 0] > 0) & (ref_v[:, 0] < 1)
    assert np.max(np.abs(u - ref_u[:, 1])[inner_u]) < 0.14
    assert np.max(np.abs(v - ref_v[:, 1])[inner_v]) < 0.1
    # the primary vortex: u < 0 below its centre (Ghia: y ≈ 0.73), v > 0 left, < 0 right of it
    assert u[ref_u[:, 0] == 0.4531][0] < -0.1 and u[ref_u[:, 0] == 0.8516][0] > 0.1
    assert v[ref_v[:, 0] == 0.2344][0] > 0.08 and v[ref_v[:, 0] == 0.8594][0] < -0.1


def test_resumed_cavity_keeps_its_moving_lid(tmp_path):
    # the lid's velocity lives only in the wall samples: it must travel through the file
    import jaxsph
    from test_restart import assert_same_file

    def case():
        return lid_driven_cavity(dx=0.1, chunk_length=5)

    c = case()
    full, part = tmp_path / "full.h5", tmp_path / "part.h5"
    jaxsph.simulate(c, t_end=15 * c.config.dt, out=full, frame_every=5, progress=False)
    jaxsph.simulate(case(), t_end=15 * c.config.dt, out=part, frame_every=5, progress=False)
    loaded = jaxsph.load_case(part, frame=1)
    np.testing.assert_array_equal(loaded.state.boundary.v, c.state.boundary.v)
    jaxsph.resume(part, frame=1, progress=False, overwrite=True)
    assert_same_file(part, full)
