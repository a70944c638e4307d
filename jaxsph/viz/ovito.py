"""Headless OVITO renders of exported particle files (the ``ovito`` extra)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.exporters import parse_frames


#: Species colours (RGB in 0..1) used by :func:`ovito_render`.
SPECIES_COLOURS = {"fluid": (0.15, 0.45, 0.85), "boundary": (0.55, 0.55, 0.55),
                   "wheel": (0.9, 0.5, 0.1)}


def ovito_render(path, out_png, size=(640, 480), color_by: str = "species",
                 frame: int = 0) -> Path:
    """Render one frame of an exported xyz, gsd or vtp file to a PNG with OVITO, headless.

    Uses OVITO's software ray tracer (Tachyon), no OpenGL. Particles are drawn as spheres of
    half the median nearest-neighbour spacing (≈ dx/2). 2D runs (all z equal) are viewed
    along −z with an orthographic camera; 3D runs in perspective with y up. The camera fits
    the whole scene.

    Args:
        path: an exported file, or a glob over a sequence such as 'out/frame_*.xyz'.
        out_png: the image to write.
        size: (width, height) in pixels.
        color_by: 'species' (fluid blue, boundary grey, wheel orange; files holding one set,
            such as vtp, get OVITO's default colour) or 'speed' (|v|, m/s, viridis).
        frame: which frame of a sequence or GSD file (negative counts from the end).

    Note:
        OVITO ≥ 3.17 needs a Vulkan loader and driver even for Tachyon; on a machine without
        a GPU install ``libvulkan1 mesa-vulkan-drivers`` (Debian/Ubuntu).
    """
    try:
        from ovito.io import import_file
        from ovito.modifiers import ColorCodingModifier
        from ovito.vis import TachyonRenderer, Viewport
    except ImportError as e:
        raise ImportError('ovito_render needs the OVITO Python module: pip install '
                          '"jaxsph[ovito]" (or pip install ovito)') from e
    from scipy.spatial import cKDTree

    if color_by not in ("species", "speed"):
        raise ValueError(f"unknown color_by {color_by!r}: choose 'species' or 'speed'")
    # QT_QPA_PLATFORM is deliberately left alone: OVITO's module already runs without a
    # display, and Qt's 'offscreen' platform plugin cannot create the Vulkan instance OVITO
    # renders through, so setting it would break rendering.
    pipeline = import_file(str(path))
    index = parse_frames(frame, pipeline.num_frames)[0]
    source = pipeline.source.data
    particles = pipeline.compute(index).particles
    if particles is None or particles.count == 0:
        raise ValueError(f"{path} holds no particles to render")
    pos = np.asarray(particles.positions)
    spacing = cKDTree(pos).query(pos, k=2)[0][:, 1] if len(pos) > 1 else np.ones(1)
    source.particles.vis.radius = 0.5 * float(np.median(spacing))
    if source.cell is not None:
        source.cell.vis.enabled = False  # a 2D cell has zero thickness; the walls show it
    if color_by == "speed":
        name = next((p for p in ("speed", "Velocity Magnitude") if p in particles), None)
        if name is None:
            raise ValueError(f"{path} has no velocities to colour by speed")
        pipeline.modifiers.append(ColorCodingModifier(
            property=name, gradient=ColorCodingModifier.Viridis(), auto_adjust_range=True))
    elif "Particle Type" in source.particles:
        types = source.particles_.particle_types_
        for t in types.types:
            if t.name in SPECIES_COLOURS:
                types.make_mutable(t).color = SPECIES_COLOURS[t.name]

    if np.ptp(pos[:, 2]) == 0:
        vp = Viewport(type=Viewport.Type.Top)  # looks along −z
    else:
        if "Particle Type" in source.particles:
            pipeline.modifiers.append(_cut_away_walls)  # the closed 3D tank hides the fluid
        vp = Viewport(type=Viewport.Type.Perspective, camera_dir=(0.6, -0.5, -1.0),
                      camera_up=(0, 1, 0))  # gravity is −y in jaxsph
    pipeline.add_to_scene()
    try:
        vp.zoom_all(size=tuple(size))
        vp.render_image(size=tuple(size), filename=str(out_png), background=(1, 1, 1),
                        frame=index, renderer=TachyonRenderer())
    except RuntimeError as e:
        if "Vulkan" in str(e):
            raise RuntimeError("OVITO could not start its Vulkan backend, which it needs even "
                               "for the Tachyon renderer: install libvulkan1 and "
                               "mesa-vulkan-drivers, and do not set "
                               "QT_QPA_PLATFORM=offscreen") from e
        raise
    finally:
        pipeline.remove_from_scene()  # ovito.scene is global: don't pile up pipelines
    return Path(out_png)


def _cut_away_walls(frame, data):
    """OVITO pipeline function: delete the boundary samples in front (z above the middle)
    and above the other particles, so the camera (from +z, above) sees into a closed tank.
    Cheaper than transparent walls, which make Tachyon's ambient occlusion ~30x slower."""
    types = data.particles.particle_types
    wall = np.isin(np.asarray(types), [t.id for t in types.types if t.name == "boundary"])
    if wall.all() or not wall.any():
        return
    pos = np.asarray(data.particles.positions)
    z_mid = 0.5 * (pos[:, 2].min() + pos[:, 2].max())
    top = pos[~wall, 1].max()
    data.particles_.delete_elements(wall & ((pos[:, 2] > z_mid) | (pos[:, 1] > top)))
