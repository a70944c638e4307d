"""Probes put on a ``Case``: ``with_probes`` checks them against the case's tank, fills the
gauges' range from it and warns about a pressure probe exactly on a wall face
(``wall_faces``, ``warn_on_faces``). The probes themselves, their readings and the wall-probe
placement are in ``core.probes``: this module is the part that needs a case.
"""
from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from ..core.probes import ON_FACE_TOLERANCE, VERTICAL_AXIS, as_probes, wall_probe

__all__ = ["wall_faces", "warn_on_faces", "with_probes"]


def wall_faces(case) -> list:
    """The flat wall faces a probe of ``case`` may touch: (axis, coordinate, lower, upper,
    side) each, m — the face is ``x[axis] = coordinate`` over the box ``lower``–``upper``
    (D,), the fluid on its ``side`` (+1: towards larger x[axis], −1: smaller).

    Known faces: the tank's (``geometry`` 'tank_lower'/'tank_upper', none along a periodic
    axis; a Poiseuille/Couette channel's walls at y = 0 and y = 'channel_width') and the box
    obstacles' (``scenario['obstacles']`` with lower and upper). Mesh bodies and the wheel
    are not flat faces one types coordinates for: not listed.
    """
    dim = case.config.dim
    lo = np.asarray(case.geometry["tank_lower"], float)
    hi = np.asarray(case.geometry["tank_upper"], float)
    periodic = tuple(case.config.periodic or (False,) * dim)
    faces = []
    for a in range(dim):
        if periodic[a]:
            continue
        low, high = lo[a], hi[a]
        if a == VERTICAL_AXIS and "channel_width" in case.geometry:
            # the channel's tank box reaches past its walls by the lattice's margin
            low, high = 0.0, float(case.geometry["channel_width"])
        faces += [(a, float(low), lo, hi, +1), (a, float(high), lo, hi, -1)]
    for body in (case.scenario or {}).get("obstacles", ()):
        if isinstance(body, dict) and "lower" in body and "upper" in body:
            b_lo = np.asarray(body["lower"], float)
            b_hi = np.asarray(body["upper"], float)
            if b_lo.shape == b_hi.shape == (dim,):
                faces += [f for a in range(dim)
                          for f in ((a, float(b_lo[a]), b_lo, b_hi, -1),
                                    (a, float(b_hi[a]), b_lo, b_hi, +1))]
    return faces


def warn_on_faces(case, pressure) -> None:
    """UserWarning for each pressure probe exactly on a wall face (``wall_faces``): the
    Shepard sum there sees half a kernel of fluid; the message gives the wall probe to use."""
    dx = float(case.config.dx)
    tol = ON_FACE_TOLERANCE * dx
    faces = wall_faces(case)
    for k, pt in enumerate(pressure):
        x = np.asarray(pt, float)
        for axis, coord, lower, upper, side in faces:
            others = [a for a in range(len(x)) if a != axis]
            if (abs(x[axis] - coord) <= tol
                    and np.all(x[others] >= lower[others] - tol)
                    and np.all(x[others] <= upper[others] + tol)):
                normal = [0.0] * len(x)
                normal[axis] = float(side)
                point = [float(c) for c in pt]
                moved = [round(c, 12) for c in wall_probe(point, normal, dx)]
                warnings.warn(
                    f"probes: pressure[{k}]={point} lies exactly on the wall face "
                    f"{'xyz'[axis]} = {coord:g} m, where the Shepard sum sees only half a "
                    f"kernel of fluid: place it dx/2 inside the fluid with "
                    f"jaxsph.wall_probe({point}, {normal}, dx) = {moved} (in a scene file: "
                    f"[probes] wall_pressure = [{point + normal}]; on the command line: "
                    f"--probe-wall-pressure {' '.join(f'{c:g}' for c in point + normal)})",
                    UserWarning, stacklevel=3)
                break


def with_probes(case, probes):
    """``case`` with ``probes`` recorded every step (a new Case; ``case`` is unchanged).

    Gauge lines left without ``gauge_floor``/``gauge_top`` run from the tank's floor to its
    lid (``case.geometry`` 'tank_lower'/'tank_upper'; an open channel's floor is its
    geometry's 'floor', the face y = 0 above its parked particles). Every probe and gauge
    must lie inside the tank (a point outside would read 0 for ever: a typo, most likely). A pressure probe
    exactly on a wall face (``wall_faces``, within ``ON_FACE_TOLERANCE``·dx) gets a
    UserWarning naming the ``wall_probe`` to use instead. ``probes=None`` (or an empty set)
    removes them. The neighbour system and list are shared: probes change no particle.
    """
    cfg = case.config
    dim = cfg.dim
    probes = as_probes(probes, dim, need_range=False)
    if probes is not None:
        lo = np.asarray(case.geometry["tank_lower"], float)
        hi = np.asarray(case.geometry["tank_upper"], float)
        tol = 1e-9 * max(1.0, float(np.max(np.abs(hi))))
        lateral = [a for a in range(dim) if a != VERTICAL_AXIS]
        named = (("pressure", probes.pressure, list(range(dim))),
                 ("velocity", probes.velocity, list(range(dim))),
                 ("gauge", probes.gauge, lateral))
        for name, points, axes in named:
            for k, pt in enumerate(points):
                if np.any(np.asarray(pt) < lo[axes] - tol) or np.any(np.asarray(pt) > hi[axes] + tol):
                    raise ValueError(f"probes: {name}[{k}]={list(pt)} lies outside the tank "
                                     f"{lo[axes].tolist()}–{hi[axes].tolist()} m (axes "
                                     f"{['xyz'[a] for a in axes]}): move it inside")
        warn_on_faces(case, probes.pressure)
        floor = float(case.geometry.get("floor", lo[VERTICAL_AXIS]))
        probes = dataclasses.replace(
            probes,
            gauge_floor=floor if probes.gauge_floor is None else probes.gauge_floor,
            gauge_top=float(hi[VERTICAL_AXIS]) if probes.gauge_top is None else probes.gauge_top)
    return dataclasses.replace(case, config=dataclasses.replace(cfg, probes=probes))
