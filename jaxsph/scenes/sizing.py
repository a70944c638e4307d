"""How big a scene will be before it is built: particle counts and peak memory from the
scene's boxes and meshes (``scene_size``), and the check that refuses a case beyond the
memory available (``check_memory``).

A builder's plan (``plan.Plan``) calls ``scene_size`` after checking its arguments and
before sampling anything; ``Plan.build`` calls ``check_memory`` before it samples.
"""
from __future__ import annotations

import os

import numpy as np

from ..core.config import Config
from .importers import load_mesh
from .numerics import Numerics

__all__ = ["BYTES_PER_FLUID", "BYTES_PER_SOLID", "MEMORY_BASE", "available_memory",
           "box_cells", "check_memory", "placed_mesh", "scene_size"]


def placed_mesh(entry):
    """The trimesh of a mesh entry, scaled then translated."""
    mesh = load_mesh(entry["mesh"])
    if entry.get("scale", 1.0) != 1.0:
        mesh.apply_scale(float(entry["scale"]))
    if entry.get("translate") is not None:
        mesh.apply_translation(np.asarray(entry["translate"], float))
    return mesh


#: Peak memory of building and running a case (kdtree backend, CPU), measured with
#: ``resource.getrusage`` for the dam break (2D dx 0.02/0.01/0.005: 7.3k/24.5k/89k particles,
#: 524/614/956 MiB; 3D dx 0.1/0.06: 17k/48.5k particles, 553/758 MiB) and fitted, rounded
#: up: a fixed part (Python, JAX, compiled programs) plus bytes per particle.
MEMORY_BASE = 500 * 2**20
BYTES_PER_FLUID = {2: 6_000, 3: 18_000}
BYTES_PER_SOLID = {2: 1_000, 3: 3_500}


def available_memory() -> int:
    """Bytes of memory available on this machine: /proc/meminfo's MemAvailable, else
    ``os.sysconf`` (available pages × page size)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return 2**63 - 1


def box_cells(extent) -> int:
    """Lattice cells of a box ``extent`` (cells per axis, floats), as a Python int."""
    return int(np.prod([max(int(round(float(e))), 0) for e in extent], dtype=object))


def _shell_cells(cells, layers) -> int:
    """Samples in the outer ``layers`` of a box of ``cells`` per axis (a body's samples)."""
    inner = [max(c - 2 * layers, 0) for c in cells]
    return box_cells(cells) - box_cells(inner)


def _solid_count(bodies, dim, dx, layers) -> int:
    n = 0
    for body in bodies:
        if "mesh" in body:
            b = np.asarray(placed_mesh(body).bounds, float)[:, :dim]
        else:
            b = np.asarray([body["lower"], body["upper"]], float)
        n += _shell_cells(list((b[1] - b[0]) / dx + ("mesh" in body)), body.get("layers", layers))
    return n


def _fluid_count(entries, dim, dx) -> int:
    n = 0
    for e in entries:
        if "mesh" in e:
            b = np.asarray(placed_mesh(e).bounds, float)[:, :dim]
            n += box_cells((b[1] - b[0]) / dx + 1)
        else:
            n += box_cells((np.asarray(e["upper"]) - np.asarray(e["lower"])) / dx)
    return n


def scene_size(dim, dx, numerics: Numerics, *, tank_hi, layers, fluid=(), bodies=(),
               wheel=None, n_fluid=None, n_boundary=None, free_samples: int = 0) -> dict:
    """Particles and peak memory of a scene, from its boxes and meshes, before sampling
    anything: n_fluid, n_boundary, n_wheel, n_total, bytes (the peak estimate),
    available_bytes, dim, dx. ``tank_hi``: the tank's inner upper corner (m, lower corner
    0) walled by ``layers`` sample layers; ``fluid``/``bodies``: checked entries;
    ``wheel``: a wheel plan (its ``count``); ``n_fluid`` replaces the entries' count,
    ``n_boundary`` the tank's (an open channel's floor: ``tank_hi`` None);
    ``free_samples``: the free bodies' samples (moving, counted with the wheel's)."""
    n_fluid = _fluid_count(fluid, dim, dx) if n_fluid is None else int(n_fluid)
    if n_boundary is None:
        tank = [int(round(t / dx)) for t in tank_hi]
        n_boundary = box_cells([t + 2 * layers for t in tank]) - box_cells(tank)
    n_boundary = int(n_boundary) + _solid_count(bodies, dim, dx, layers)
    n_wheel = (0 if wheel is None else int(wheel["count"])) + int(free_samples)
    # Neighbour lists grow as ((H + skin)/dx)^dim and with the headroom factor; a probe
    # Config checks H, skin and the headroom (bounded multiples of dx) first.
    probe = Config(dim=dim, dx=dx, dt=1.0, support_radius=numerics.support_radius,
                   kernel=numerics.kernel, skin=numerics.skin,
                   capacity_multiplier=numerics.capacity_multiplier)
    scale = max(1.0, ((probe.support_radius + probe.skin) / dx / 2.5) ** dim
                * probe.capacity_multiplier / 1.25)
    need = MEMORY_BASE + scale * (BYTES_PER_FLUID[dim] * n_fluid
                                  + BYTES_PER_SOLID[dim] * (n_boundary + 2 * n_wheel))
    return {"n_fluid": n_fluid, "n_boundary": n_boundary, "n_wheel": n_wheel,
            "n_total": n_fluid + n_boundary + n_wheel, "bytes": int(need),
            "available_bytes": int(available_memory()), "dim": dim, "dx": dx}


def check_memory(size: dict, force: bool = False) -> None:
    """Refuse (ValueError) a scene whose ``scene_size`` exceeds the memory available,
    unless ``force``."""
    need, have = size["bytes"], size["available_bytes"]
    if need > have and not force:
        raise ValueError(
            f"{size['n_total']:,} particles ({size['n_fluid']:,} fluid, "
            f"{size['n_boundary']:,} boundary, {size['n_wheel']:,} wheel) at dx={size['dx']:g} "
            f"m: ~{need / 2**30:.1f} GiB needed, {have / 2**30:.1f} GiB available on this "
            "machine: raise --dx or pass --force (force=True in Python)")
