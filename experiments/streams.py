"""What the open-channel experiments share (flume, power_curve, outlet_reflection,
river_design): the water's depth from a frame's particle count, and a case with some of
its water taken out of the domain (parked) before the run.

The experiments are scripts; Python puts their folder on the path, so ``from streams
import ...`` finds this module beside them (as ``common``).
"""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxsph.core.open_boundary import FLUID, PARKED


def depth_from_count(frame, lo, hi, dx, dim=2, width=1.0):
    """The water's depth between x = lo and hi from its particle count, m: N·dx^dim over
    the window's length (and, 3D, the channel's ``width``); ``frame`` as
    ``Trajectory.frame`` gives it (its 'kind' rows)."""
    x, kind = frame["position"], frame["kind"]
    n = np.sum((kind == FLUID) & (x[:, 0] >= lo) & (x[:, 0] < hi))
    return n * dx**dim / ((hi - lo) * (width if dim == 3 else 1.0))


def parked(case, cut):
    """``case`` with the fluid rows ``cut`` (N,) bool parked: at their parking spots, at
    rest, out of the domain (``core.open_boundary``) — water removed from the start."""
    fl = case.state.fluid
    x, kind = np.asarray(fl.x), np.asarray(fl.kind)
    park = case.config.open_boundary.park_positions(len(x))
    fluid = dataclasses.replace(
        fl, x=jnp.asarray(np.where(cut[:, None], park, x), fl.x.dtype),
        v=jnp.asarray(np.where(cut[:, None], 0.0, np.asarray(fl.v)), fl.v.dtype),
        kind=jnp.asarray(np.where(cut, PARKED, kind).astype(np.int8)))
    return dataclasses.replace(case, state=dataclasses.replace(case.state, fluid=fluid))
