"""Mass properties of rigid bodies (``scenes.mass``): boxes and meshes against their
formulas, rotated meshes against the rotated tensor, 2D sections converging with the
lattice, and the refusals."""
import math

import numpy as np
import pytest

from jaxsph.scenes.mass import mass_properties


def test_a_box_has_its_textbook_properties_in_2d_and_3d():
    p = mass_properties({"lower": [1.0, 0.0], "upper": [1.4, 0.2]}, 2, density=500.0)
    assert p.mass == pytest.approx(500 * 0.08) and p.centre == pytest.approx((1.2, 0.1))
    assert p.inertia == pytest.approx(40.0 * (0.4**2 + 0.2**2) / 12)
    p = mass_properties({"lower": [0, 0, 0], "upper": [1.0, 2.0, 3.0]}, 3, density=2.0)
    assert p.mass == pytest.approx(12.0) and p.volume == pytest.approx(6.0)
    np.testing.assert_allclose(p.inertia, np.diag([13.0, 10.0, 5.0]), atol=1e-12)
    # a mass instead of a density: the same shape at the density that gives it
    q = mass_properties({"lower": [0, 0, 0], "upper": [1.0, 2.0, 3.0]}, 3, mass=6.0)
    assert q.density == pytest.approx(1.0)
    np.testing.assert_allclose(q.inertia, np.diag([6.5, 5.0, 2.5]), atol=1e-12)


def test_a_rotated_mesh_box_gives_the_rotated_tensor(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    box = trimesh.creation.box(extents=[0.4, 0.2, 0.1])
    angle = 0.3
    rot = trimesh.transformations.rotation_matrix(angle, [0, 0, 1])
    box.apply_transform(rot)
    box.apply_translation([1.0, 0.5, 0.2])
    box.export(tmp_path / "box.stl")
    p = mass_properties({"mesh": str(tmp_path / "box.stl")}, 3, density=800.0)
    m = 800.0 * 0.4 * 0.2 * 0.1
    body = m / 12 * np.diag([0.2**2 + 0.1**2, 0.4**2 + 0.1**2, 0.4**2 + 0.2**2])
    r = rot[:3, :3]
    assert p.mass == pytest.approx(m) and p.centre == pytest.approx((1.0, 0.5, 0.2))
    # (STL stores float32 vertices: 1e-7 relative)
    np.testing.assert_allclose(p.inertia, r @ body @ r.T, rtol=1e-6, atol=1e-9)
    moments, _ = p.principal()
    np.testing.assert_allclose(moments, np.sort(np.diag(body)), rtol=1e-6)


def test_a_sphere_mesh_converges_to_the_sphere(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    errors = []
    for level in (2, 4):
        trimesh.creation.icosphere(subdivisions=level, radius=0.1).export(tmp_path / "s.stl")
        p = mass_properties({"mesh": str(tmp_path / "s.stl")}, 3, density=1000.0)
        m = 1000.0 * 4 / 3 * math.pi * 0.1**3
        errors.append((abs(p.mass / m - 1), abs(p.inertia[0][0] / (0.4 * m * 0.01) - 1)))
    assert errors[1][0] < 0.25 * errors[0][0] and errors[1][0] < 3e-3, errors
    assert errors[1][1] < 0.25 * errors[0][1] and errors[1][1] < 5e-3, errors


def test_a_2d_section_converges_with_the_lattice(tmp_path):
    """A disc (a cylinder's section, not aligned with the lattice): mass and polar moment
    approach πR²ρ and ½mR² as dx falls."""
    trimesh = pytest.importorskip("trimesh")
    pytest.importorskip("rtree")
    cyl = trimesh.creation.cylinder(radius=0.1, height=0.2, sections=256)
    cyl.export(tmp_path / "c.stl")
    m, i = 1000.0 * math.pi * 0.01, 0.5 * 1000.0 * math.pi * 0.01 * 0.01
    errors = []
    for dx in (0.02, 0.01, 0.005):
        p = mass_properties({"mesh": str(tmp_path / "c.stl")}, 2, density=1000.0, dx=dx)
        errors.append(abs(p.inertia / i - 1) + abs(p.mass / m - 1))
        assert np.allclose(p.centre, 0.0, atol=0.5 * dx)
    assert errors[2] < errors[0] and errors[2] < 0.03, errors
    box = mass_properties({"lower": [0.0, 0.0], "upper": [0.2, 0.1]}, 2, density=1.0)
    assert box.inertia == pytest.approx(0.02 * (0.04 + 0.01) / 12)


@pytest.mark.parametrize("kwargs, match", [
    (dict(), "give the body's density .* or its mass"),
    (dict(density=1.0, mass=2.0), "give the body's density"),
    (dict(density=-1.0), "density=-1"),
    (dict(mass=0.0), "mass=0"),
])
def test_bad_mass_inputs_are_refused_naming_them(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mass_properties({"lower": [0.0, 0.0], "upper": [1.0, 1.0]}, 2, **kwargs)
