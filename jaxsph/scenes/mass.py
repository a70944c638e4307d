"""Mass, centre of mass and inertia of a rigid body from its shape and density (or its
mass): what a floating or sinking body needs before it can move (issue 26).

A body is a scene entry as the obstacles take it (``bodies.BODY_KEYS``): a box (``lower``,
``upper``) or a closed mesh (``mesh``, ``scale``, ``translate``). The properties are exact
wherever they can be: a box by its formulas, a 3D mesh by ``trimesh``'s integration over
its closed surface (exact for the polyhedron). A 2D body is the mesh's cross-section
z = 0, whose properties come from its cells on the dx lattice: each cell of dx² inside
the section counts with its own polar moment dx⁴/6, so a section aligned with the lattice
is exact and any other converges as the lattice is refined (tested). The peers' trackers
report inertias that do not converge with resolution (sampled from the boundary
particles); here they do not depend on the particles at all.

2D values are per unit depth: mass kg/m, inertia kg·m²/m about the z axis. 3D: kg and the
3 × 3 inertia tensor, kg·m², about the centre of mass in the scene's axes.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..core.config import positive_float
from .bodies import BODY_KEYS, _entry
from .importers import fluid_from_mesh
from .sizing import placed_mesh

__all__ = ["MassProperties", "mass_properties"]


@dataclasses.dataclass(frozen=True)
class MassProperties:
    """A rigid body's mass properties.

    Attributes:
        mass: kg (2D: kg/m, per unit depth).
        centre: (dim,) the centre of mass, m.
        inertia: 2D: I_zz about the centre, kg·m²/m (a float); 3D: (3, 3) the inertia
            tensor about the centre in the scene's axes, kg·m² (a nested tuple).
        volume: m³ (2D: the section's area, m²).
    """

    mass: float
    centre: tuple
    inertia: float | tuple
    volume: float

    @property
    def density(self) -> float:
        """The mean density, kg/m^dim."""
        return self.mass / self.volume

    def principal(self):
        """3D: (principal moments (3,) kg·m² ascending, axes (3, 3) as columns); 2D: the
        moment and the identity (the z axis)."""
        if np.ndim(self.inertia) == 0:
            return np.array([float(self.inertia)]), np.eye(1)
        return np.linalg.eigh(np.asarray(self.inertia, float))


def _box(lo, hi, rho, dim):
    size = hi - lo
    volume = float(np.prod(size))
    mass = rho * volume
    centre = 0.5 * (lo + hi)
    if dim == 2:
        return mass, centre, mass * float(size @ size) / 12.0, volume
    a, b, c = size
    tensor = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    return mass, centre, tensor, volume


def _mesh_3d(entry, rho):
    mesh = placed_mesh(entry)
    if not mesh.is_watertight:
        raise ValueError(f"mesh {entry['mesh']} is not closed (watertight): its volume and "
                         "inertia are undefined; repair it (trimesh.repair) or close it")
    volume = float(mesh.volume)
    if not volume > 0:
        raise ValueError(f"mesh {entry['mesh']} encloses no volume ({volume:g} m³): are its "
                         "faces inside out?")
    # trimesh integrates over the closed surface: exact for the polyhedron (density 1 →
    # volume-weighted; the tensor about the centre of mass, in the mesh's axes)
    props = mesh.mass_properties
    tensor = rho * np.asarray(props["inertia"], float) / float(props["density"])
    return rho * volume, np.asarray(props["center_mass"], float), tensor, volume


def _section_2d(entry, rho, dx):
    cells = fluid_from_mesh(entry["mesh"], dx, dim=2, clearance=0.0,
                            scale=entry.get("scale", 1.0), translate=entry.get("translate"))
    area = len(cells) * dx * dx
    centre = cells.mean(axis=0)
    r2 = np.sum((cells - centre) ** 2, axis=1)
    inertia = rho * dx * dx * float(np.sum(r2 + dx * dx / 6.0))
    return rho * area, centre, inertia, area


def mass_properties(body: dict, dim: int, *, density: float | None = None,
                    mass: float | None = None, dx: float | None = None) -> MassProperties:
    """The mass properties of ``body`` (a box or mesh entry, ``bodies.BODY_KEYS``).

    Args:
        body: ``{"lower": [..], "upper": [..]}`` or ``{"mesh": path, "scale", "translate"}``.
        dim: 2 or 3 (2D: a mesh's cross-section z = 0).
        density: the solid's density, kg/m^dim; or ``mass`` (kg; 2D kg/m), not both: the
            density is then the mass over the volume.
        dx: the lattice spacing, m, for a 2D mesh section (its cells); else unused.

    Returns a ``MassProperties``. ValueError names a bad value.
    """
    entry = _entry(body, BODY_KEYS, "body", 0, dim)
    if (density is None) == (mass is None):
        raise ValueError("give the body's density (kg/m^dim) or its mass (kg; 2D kg/m), one "
                         f"of them: got density={density!r}, mass={mass!r}")
    rho = 1.0 if density is None else positive_float("density", density,
                                                     "the solid's density, kg/m^dim")
    if "mesh" not in entry:
        lo, hi = np.asarray(entry["lower"], float), np.asarray(entry["upper"], float)
        m, c, inertia, volume = _box(lo, hi, rho, dim)
    elif dim == 3:
        m, c, inertia, volume = _mesh_3d(entry, rho)
    else:
        if dx is None:
            raise ValueError("a 2D mesh body's properties come from its section's cells: give "
                             "dx, the lattice spacing in metres")
        m, c, inertia, volume = _section_2d(entry, rho, positive_float(
            "dx", dx, "the lattice spacing in metres"))
    if mass is not None:  # the same body at the density that gives this mass
        scale = positive_float("mass", mass, "the body's mass, kg (2D: kg/m)") / m
        m, inertia = m * scale, np.asarray(inertia) * scale
    inertia = float(inertia) if np.ndim(inertia) == 0 else tuple(map(tuple, np.asarray(
        inertia, float)))
    return MassProperties(mass=float(m), centre=tuple(float(v) for v in c), inertia=inertia,
                          volume=float(volume))
