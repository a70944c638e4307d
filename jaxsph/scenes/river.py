"""The waterwheel in a river: an undershot wheel on a fixed axle, partly immersed in the
steady stream of an open channel (``open_channel``), turned by the stream (free, against a
load torque and axle friction) or held at a prescribed ω (its torque measured).

The channel is ``open_channel.channel``'s: inlet plane x = 0, outlet plane x = length,
floor face y = 0, the stream ``stream_depth`` deep at ``stream_speed``. The wheel is any
wheel a closed scene takes (``wheels.PaddleWheel``, default; or ``wheels.MeshWheel``); the
paddle wheel's axle stands at mid-channel, as high as its ``immersion`` says: the paddle
tips reach ``immersion`` below the stream's surface (the inlet depth). The water in the
wheel's place is left out at the start.
"""
from __future__ import annotations

import math
from typing import Annotated as A

import numpy as np
from scipy.spatial import cKDTree

from .arguments import DIM, DX, GRAVITY, LAYERS, OBSTACLES, REST_DENSITY, VISCOSITY, Arg
from .bodies import _outside
from .checks import physical_values, snapper
from .numerics import Numerics
from .open_channel import (DEFAULT_SPARE, EXPONENT, OPEN_LENGTH, OUTFLOW, PROFILE, SPARE,
                           STREAM_DEPTH, STREAM_SPEED, STREAM_WIDTH, plan_stream)
from .plan import Plan, scene_builder
from .wheels import MeshWheel, PaddleWheel, take_wheel

__all__ = ["river_wheel"]

IMMERSION = Arg("wheel", "float", "river wheel: how deep the paddle tips reach below the "
                                  "stream's surface, m (sets the axle height; or give the "
                                  "axle)", "positive", default="stream_depth/2")
#: The paddle wheel's default lengths are these multiples of ``WHEEL_SCALE``·stream_depth
#: (``PaddleWheel``: hub 0.1, paddles 0.4 of the scale): hub 0.25 h, paddles h, tip 1.25 h.
WHEEL_SCALE = 2.5


def _body_frame(x, axle, angle):
    """Points ``x`` (N, dim) rotated by −angle about the axle (z axis): where they sit
    relative to the wheel at θ = 0, m."""
    c, s = math.cos(angle), math.sin(angle)
    r = x[:, :2] - np.asarray(axle[:2])
    xy = np.stack([c * r[:, 0] + s * r[:, 1], -s * r[:, 0] + c * r[:, 1]], -1) + axle[:2]
    return np.concatenate([xy, x[:, 2:]], axis=1)


@scene_builder
def river_wheel(dim: A[int, DIM] = 2, dx: A[float, DX] = 0.02, *,
                length: A[float, OPEN_LENGTH] = 2.0,
                stream_depth: A[float, STREAM_DEPTH] = 0.2,
                stream_speed: A[float, STREAM_SPEED] = 0.5,
                stream_width: A[float, STREAM_WIDTH] = 0.3, layers: A[int, LAYERS] = 3,
                spare: A[float, SPARE] = DEFAULT_SPARE, outflow: A[str, OUTFLOW] = "inflow",
                inflow_profile: A[str, PROFILE] = "uniform",
                profile_exponent: A[float, EXPONENT] = 7.0,
                immersion: A[float | None, IMMERSION] = None,
                obstacles: A[tuple, OBSTACLES] = (),
                wheel: PaddleWheel | MeshWheel | None = None,
                viscosity: A[float, VISCOSITY] = 1e-6,
                rest_density: A[float, REST_DENSITY] = 1000.0,
                gravity: A[float | tuple, GRAVITY] = 9.81,
                numerics: Numerics | None = None, force: bool = False, **settings):
    """An undershot waterwheel in the steady stream of an open channel.

    Args:
        dim: 2 or 3.
        dx: particle spacing, m.
        length: the channel, inlet plane (x = 0) to outlet plane, m.
        stream_depth: the stream's depth h, m.
        stream_speed: the inflow speed U, m/s.
        stream_width: 3D: between the side walls, m.
        layers: wall sample layers.
        spare: parked capacity, a fraction of the stream's particles.
        outflow: the outlet's rule ('inflow', 'frozen', 'characteristic').
        inflow_profile: 'uniform' or 'power' (``open_channel.channel``).
        profile_exponent: n of the power profile.
        obstacles: static bodies in the stream, as in ``open_channel.channel``; none may
            stand in the circle the wheel sweeps.
        immersion: how deep the paddle wheel's tips reach below the stream's surface
            (the inlet depth h), m; default h/2. It places the axle at
            y = h − immersion + tip radius (x = length/2, z = width/2); give ``axle``
            instead to place it yourself (not both).
        wheel: a ``PaddleWheel`` (default: 6 paddles, hub 0.25·h, paddles h long, 3·dx
            thick, 3D: the channel's width less 4·dx) or a ``MeshWheel``; or the flat
            wheel keywords (``paddles=8``, ``wheel_motion='prescribed'``,
            ``wheel_omega=2.0``, ``wheel_load=0.5``, ``wheel_friction=0.01`` …:
            ``wheels.WHEEL_KEYWORDS``), not both. Free (default), the stream turns it:
            I ω̇ = τ − c_f ω − τ_load; prescribed, ω stays at ``wheel_omega`` and the run
            records the torque the stream exerts. The stream along +x drives the lower
            paddles downstream: the wheel turns counter-clockwise, ω > 0, as in
            ``waterwheel`` (a positive load torque opposes it).
        viscosity: kinematic viscosity, m²/s.
        rest_density: ρ0, kg/m^dim.
        gravity: a magnitude along −y or a vector, m/s².
        numerics: the numerics (``Numerics``), or its fields as loose keywords.
        force: build even beyond the memory available.

    The wheel must clear the floor by dx (a row of water under its tips) and stay H + skin
    inside the inlet and outlet planes (so no buffer particle meets it).
    """
    wheel, settings = take_wheel(wheel, settings, optional=False, caller="river_wheel()")
    numerics = Numerics.collect(numerics, settings, caller="river_wheel()")
    physical = dict(viscosity=viscosity, rest_density=rest_density, gravity=gravity)
    rho0, _ = physical_values(dim, viscosity, rest_density, gravity)
    # the channel once for its checked sizes, then again with the wheel's height and speed
    channel = (dim, dx, length, stream_depth, stream_speed, stream_width, layers, spare,
               outflow)
    options = dict(obstacles=obstacles, profile=inflow_profile,
                   profile_exponent=profile_exponent)
    base = plan_stream(*channel, physical, numerics, **options)
    omega, angle = wheel.turning()
    if isinstance(wheel, MeshWheel) and immersion is not None:
        raise ValueError(f"immersion={immersion!r} places the paddle wheel's axle: a mesh "
                         "wheel is placed by its mesh (wheel_mesh_translate) and its axle")
    if immersion is not None and wheel.axle is not None:
        raise ValueError(f"give immersion (={immersion!r} m) or axle (={list(wheel.axle)!r}), "
                         "not both: each sets the axle height")
    h = base.depth
    if immersion is None:
        immersion = 0.5 * h
    immersion = float(immersion) if isinstance(immersion, (int, float)) else math.nan
    if not (0 < immersion <= h - base.dx):
        raise ValueError(f"immersion={immersion!r} m must lie in (0, stream_depth − dx = "
                         f"{h - base.dx:.4g} m]: the tips below the surface, a row of water "
                         "under them")

    def default_axle(tip):
        return [0.5 * base.length, h - immersion + tip] + (
            [0.5 * base.width] if dim == 3 else [])

    box = [base.length, 10.0 * h] + ([base.width] if dim == 3 else [])
    spec = wheel.plan(dim, base.dx, snapper(base.dx), box, scale=WHEEL_SCALE * h,
                      default_axle=default_axle, layers=base.layers, rest_density=rho0)
    axle, radius = spec["axle"], spec["radius"]
    if axle[0] - radius < base.reach or axle[0] + radius > base.length - base.reach:
        raise ValueError(
            f"the wheel sweeps x = {axle[0] - radius:.4g}…{axle[0] + radius:.4g} m, but it must "
            f"stay H + skin = {base.reach:.3g} m inside the inlet (x = 0) and outlet "
            f"(x = {base.length:.4g} m) planes: lengthen the channel (length) or move the axle")
    if axle[1] - radius < base.dx * (1 - 1e-6):
        raise ValueError(
            f"the wheel sweeps down to y = {axle[1] - radius:.4g} m, less than dx = {base.dx:g} m "
            f"above the floor (y = 0): raise the axle (axle y = {axle[1]:.4g} m) or immerse it "
            "less")
    # the real channel: its box above the wheel (with room to raise the axle by h in a
    # design, ``wheel_design(axle_height=...)``), its CFL speed the tips' too
    plan = plan_stream(*channel, physical, numerics, **options,
                       top=axle[1] + radius + base.reach + h,
                       v_ref=abs(omega) * radius, wheel_motion=wheel.motion)

    def make():
        wheel_physical, wheel_scenario, case_wheel = wheel.parts(spec, omega, angle)
        plan_w = plan_stream(*channel, {**physical, **wheel_physical}, numerics, **options,
                             top=plan.top, v_ref=abs(omega) * radius,
                             wheel_motion=wheel.motion)
        stream = plan_w.stream()
        # the water in the wheel's place, found in the wheel's frame (θ = 0)
        local = _body_frame(stream, axle, angle)
        samples = np.asarray(case_wheel["wheel_samples"]) + np.asarray(axle)
        gap, _ = cKDTree(samples).query(local, k=1)
        keep = gap >= base.dx  # (make_case wants dx/2; the lattices need not align)
        if isinstance(wheel, MeshWheel):
            keep &= _outside(local, spec["mesh"], dim, base.dx)
        scenario = {**plan_w.scenario(), **wheel_scenario}
        return plan_w.make(stream[keep], numerics, name="river_wheel", scenario=scenario,
                           geometry={"wheel": spec["geometry"], "immersion":
                                     h - (axle[1] - spec["geometry"].get("tip_radius", radius))},
                           **case_wheel)

    return Plan(plan.size(numerics, wheel=spec), make, force)
