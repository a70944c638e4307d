"""The paddle wheel's design as differentiable inputs: paddle pitch, paddle length, axle height.

``wheel_design(case, pitch=..., paddle_length=..., axle_height=...)`` returns the case with
its wheel rebuilt from the three numbers by JAX operations only: the body-frame samples,
their Akinci volumes Ψ_b/ρ0 and the axle are traced functions of them, and so is the
wheel's inertia when the builder derived it from the geometry. So ``jax.grad`` (or
``jax.jvp``) of any loss of a rollout of the returned case w.r.t. the three works::

    def power(pitch):
        c = jaxsph.wheel_design(case, pitch=pitch)
        _, obs = jaxsph.rollout(c, n_steps=n)
        return jnp.mean(obs.wheel_angular_velocity * c.params.wheel_load)

    jax.grad(power)(0.2)

Shapes stay static: each paddle keeps the case's number of samples along its length
(``round(L0/dx)`` for the builder's length L0), spaced L/n_r apart, so every design runs
through the same compiled rollout, and the case's neighbour list stays valid (the first
step rebuilds it when the wheel moved more than skin/2).

Geometry (the builder's paddle wheel, ``geometry.paddle_wheel_samples``): paddle k's root is
the point r_h·e_k on the hub surface, e_k at angle −π/2 + 2πk/N (paddle 0 points down at
θ = 0); a pitch β turns every paddle by β about its root, counter-clockwise positive (the
sense the surge turns the wheel, ω > 0: β > 0 leans the tips ahead of the roots). The
samples of paddle k sit at r_h·e_k + ρ_i·R(β)e_k + t_j·R(β)n_k, ρ_i = (i + ½)L/n_r,
t_j across the thickness as built. |β| < π/2 keeps every paddle outside the hub.

Bad designs raise ValueError naming the value (``check_wheel_design``); the checks need
concrete numbers, so inside ``jax.grad``/``jit`` (abstract values) they are skipped:
``wheel_design_value_and_grad`` checks the point first and then differentiates.
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ..core.settings import finite_float
from ..core.kernels import safe_norm
from ..core.rigid import RigidBody, rotate
from .case import Case
from .geometry import hub_samples, min_distance, paddle_wheel_inertia

__all__ = ["DESIGN_VARIABLES", "MAX_SPACING", "MIN_SPACING", "check_wheel_design",
           "paddle_wheel_body", "traced_akinci_volumes", "wheel_design",
           "wheel_design_value_and_grad"]

#: The differentiable design variables (arguments of ``wheel_design``).
DESIGN_VARIABLES = ("pitch", "paddle_length", "axle_height")
#: Sample spacing along a paddle, in dx, that a length may stretch or squeeze the case's
#: samples to: beyond it the paddle's samples no longer form a tight wall (too far apart) or
#: crowd its Akinci volumes (too close); build the case near the length you need instead.
MIN_SPACING, MAX_SPACING = 0.5, 1.5
#: Rows of samples per block in ``traced_akinci_volumes`` (memory O(block · M_w)).
VOLUME_BLOCK = 512


def traced_akinci_volumes(x, kernel, h: float, dim: int):
    """V_b = 1 / Σ_k W(|x_b − x_k|) over all samples of one body (b included), m^D, (M,):
    ``geometry.akinci_volumes`` as a JAX function of the positions x (M, D), m (Akinci et
    al. 2012), differentiable (the kernel is C², its gradient 0 at r = 0). Dense over row
    blocks of ``VOLUME_BLOCK``: O(M²) work, for bodies of up to some 10⁴ samples."""
    m = x.shape[0]
    block = min(VOLUME_BLOCK, m)
    n_blocks = -(-m // block)
    rows = jnp.concatenate([x, jnp.broadcast_to(x[:1], (n_blocks * block - m, x.shape[1]))])

    @jax.checkpoint  # reverse mode keeps the positions, not every block's (block, M) matrix
    def sums(xb):
        return jnp.sum(kernel.value(safe_norm(xb[:, None, :] - x[None, :, :]), h, dim), axis=1)

    total = jax.lax.map(sums, rows.reshape(n_blocks, block, -1)).reshape(-1)[:m]
    return 1.0 / total


def _paddles_xy(dx, paddles, hub_radius, thickness, n_length, paddle_length, pitch, phase):
    """The paddles' samples in the wheel's plane, (paddles · n_length · n_t, 2), m, in the
    order of ``geometry.paddle_wheel_samples`` (paddle by paddle, radial index slowest)."""
    n_t = max(1, int(round(thickness / dx)))
    along = (jnp.arange(n_length) + 0.5) * (paddle_length / n_length)
    across = (np.arange(n_t) - 0.5 * (n_t - 1)) * dx
    rr = jnp.repeat(along, n_t)
    tt = jnp.asarray(np.tile(across, n_length), rr.dtype)
    a = phase + 2.0 * math.pi * np.arange(int(paddles)) / paddles  # (P,) host constants
    e = jnp.asarray(np.stack([np.cos(a), np.sin(a)], -1), rr.dtype)
    n = jnp.stack([-e[:, 1], e[:, 0]], -1)
    c, s = jnp.cos(pitch), jnp.sin(pitch)
    e_t, n_t_ = c * e + s * n, c * n - s * e  # each paddle turned by the pitch about its root
    x = (hub_radius * e[:, None, :] + rr[None, :, None] * e_t[:, None, :]
         + tt[None, :, None] * n_t_[:, None, :])
    return x.reshape(-1, 2)


def paddle_wheel_body(dim: int, dx: float, kernel, h: float, *, paddles: int,
                      hub_radius: float, paddle_thickness: float, n_length: int,
                      paddle_length, pitch, axle, width: float | None = None,
                      phase: float = -0.5 * math.pi, dtype=None) -> RigidBody:
    """The builders' paddle wheel as a ``RigidBody`` traced in (paddle_length, pitch, axle).

    Args:
        dim, dx (m), kernel, h (support radius, m): as the case's config.
        paddles, hub_radius (m), paddle_thickness (m, whole dx), width (3D: extent along the
            axle, m): fixed geometry. n_length: samples along each paddle (static).
        paddle_length (m), pitch (rad), axle ((D,) m): traced scalars / vector.
        phase: angle of paddle 0 at θ = 0 (the builders': −π/2, pointing down).

    Returns:
        ``RigidBody`` with samples (M_w, D) — hub then paddles, repeated over the z layers
        in 3D as ``geometry.paddle_wheel_samples`` orders them — Akinci volumes (M_w,) and
        the axle (D,). At pitch 0 and ``n_length = round(paddle_length/dx)`` the samples are
        the builder's (to round-off).
    """
    dtype = jnp.result_type(float) if dtype is None else dtype
    hub = jnp.asarray(hub_samples(dx, hub_radius), dtype)
    blades = _paddles_xy(dx, paddles, hub_radius, paddle_thickness, n_length,
                         jnp.asarray(paddle_length, dtype), jnp.asarray(pitch, dtype), phase)
    xy = jnp.concatenate([hub, blades.astype(dtype)])
    if dim == 2:
        samples = xy
    else:
        n_z = max(1, int(round(width / dx)))
        z = jnp.asarray((np.arange(n_z) - 0.5 * (n_z - 1)) * dx, dtype)
        samples = jnp.concatenate(
            [jnp.broadcast_to(xy[None], (n_z,) + xy.shape),
             jnp.broadcast_to(z[:, None, None], (n_z, xy.shape[0], 1))], -1).reshape(-1, 3)
    return RigidBody(samples=samples, volume=traced_akinci_volumes(samples, kernel, h, dim),
                     axle=jnp.asarray(axle, dtype))


# --------------------------------------------------------------------------- the case's wheel
def _base(case: Case) -> dict:
    """The paddle wheel a case was built with: its fixed geometry and current design."""
    if not isinstance(case, Case):
        raise TypeError(f"case must be a jaxsph Case, got {type(case).__name__}")
    g = case.geometry.get("wheel") or {}
    if "paddles" not in g or case.state.wheel_body.n_samples == 0:
        raise ValueError("wheel_design needs a case with the built-in paddle wheel (waterwheel, "
                         "or custom with an axle); this case has "
                         + ("a mesh wheel" if g else "no wheel"))
    dx = case.config.dx
    design = g.get("design", {})
    n_length = design.get("samples_per_paddle", max(1, int(round(g["paddle_length"] / dx))))
    axle = np.asarray(g["axle"], float)
    return {"paddles": int(g["paddles"]), "hub_radius": float(g["hub_radius"]),
            "paddle_thickness": float(g["paddle_thickness"]), "width": g.get("width"),
            "n_length": int(n_length), "axle": axle,
            "pitch": float(design.get("pitch", 0.0)),
            "paddle_length": float(g["paddle_length"]), "axle_height": float(axle[1])}


def _value(name, value):
    """``value`` as a float if concrete, None if traced (abstract); ValueError if it is not
    a finite real scalar."""
    if jnp.ndim(value) != 0:
        raise ValueError(f"{name} must be a scalar, got shape {jnp.shape(value)}")
    if isinstance(value, jax.core.Tracer):
        try:
            return float(value)
        except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
            return None
    return finite_float(name, value, "a design value in SI units (rad or m)")


def _inputs(base, pitch, paddle_length, axle_height):
    return {"pitch": base["pitch"] if pitch is None else pitch,
            "paddle_length": base["paddle_length"] if paddle_length is None else paddle_length,
            "axle_height": base["axle_height"] if axle_height is None else axle_height}


def check_wheel_design(case: Case, pitch=None, paddle_length=None, axle_height=None) -> dict:
    """Raise ValueError naming the value if a design cannot be run; None keeps the case's.

    Checks (concrete values; traced ones are skipped): |pitch| < π/2 rad (90°); the length
    keeps the samples along a paddle ``MIN_SPACING``–``MAX_SPACING``·dx apart; the axle lies
    inside the tank; the turning wheel stays clear of the tank walls and the obstacles; it
    does not overlap the fluid at the start; no tilted tip comes within paddle_thickness of
    another paddle's midline (their faces would touch). Returns the design as floats
    (None for a traced value).
    """
    base = _base(case)
    inputs = _inputs(base, pitch, paddle_length, axle_height)
    v = {k: _value(k, x) for k, x in inputs.items()}
    dx, dim = case.config.dx, case.config.dim
    beta, length, height = v["pitch"], v["paddle_length"], v["axle_height"]
    if beta is not None and not abs(beta) < 0.5 * math.pi:
        raise ValueError(f"pitch={beta:g} rad ({math.degrees(beta):.1f}°) is beyond ±90° "
                         "(±π/2 rad): a paddle tilted that far folds back over the hub; give "
                         "|pitch| < π/2")
    n = base["n_length"]
    if length is not None:
        spacing = length / (n * dx)
        if not length > 0:
            raise ValueError(
                f"paddle_length={length:g} m must be a positive length (m, from the hub "
                f"surface to the tip; this case's paddles are {base['paddle_length']:.4g} m): "
                f"give one in [{MIN_SPACING * n * dx:.4g}, {MAX_SPACING * n * dx:.4g}] m, the "
                f"range this case's {n} samples per paddle cover")
        if not MIN_SPACING <= spacing <= MAX_SPACING:
            raise ValueError(
                f"paddle_length={length:g} m spaces this case's {n} samples per paddle "
                f"{spacing:.3g}·dx apart (dx={dx:g} m); {MIN_SPACING:g}–{MAX_SPACING:g}·dx keeps "
                f"the paddle a tight wall, i.e. paddle_length in "
                f"[{MIN_SPACING * n * dx:.4g}, {MAX_SPACING * n * dx:.4g}] m: build the case "
                f"with paddle_length near {length:g} m to change the sample count")
    lo = np.asarray(case.geometry["tank_lower"], float)
    hi = np.asarray(case.geometry["tank_upper"], float)
    if height is not None and not lo[1] < height < hi[1]:
        raise ValueError(f"axle_height={height:g} m puts the axle outside the tank (its inner "
                         f"faces are y = {lo[1]:g} … {hi[1]:g} m): move it inside")
    if None in v.values():
        return v
    label = (f"pitch={beta:g} rad, paddle_length={length:g} m, axle_height={height:g} m")
    t, r_h = base["paddle_thickness"], base["hub_radius"]
    if base["paddles"] > 1:
        # A tip within t of the next paddle's midline: their faces touch (samples < dx apart).
        gap = _tip_gap(base, length, beta)
        if gap < t * (1 - 1e-9):
            raise ValueError(
                f"{label}: the tilted paddles would touch (a tip comes within {gap:.3g} m of "
                f"the next paddle's midline; at least paddle_thickness = {t:.3g} m needed): "
                "lower |pitch| or the length")
    body = paddle_wheel_body(dim, dx, case.config.kernel, case.config.support_radius,
                             paddles=base["paddles"], hub_radius=r_h, paddle_thickness=t,
                             n_length=n, paddle_length=length, pitch=beta,
                             axle=_axle(base["axle"], height), width=base["width"])
    samples = np.asarray(body.samples, float)
    c = np.asarray(_axle(base["axle"], height))
    swept = float(np.max(np.linalg.norm(samples[:, :2], axis=1))) + 0.5 * dx
    room = float(np.min(np.concatenate([c[:2] - lo[:2], hi[:2] - c[:2]])))
    tol = 1e-4 * dx  # the samples may be float32 (x64 off)
    if swept > room + tol:
        raise ValueError(f"{label}: the wheel sweeps a circle of radius {swept:.4g} m about the "
                         f"axle {c.tolist()}, but the nearest tank wall face is {room:.4g} m "
                         "away: shorten the paddles or move the axle")
    wall = np.asarray(case.state.boundary.x, float)
    inside = np.all((wall[:, :2] > lo[:2]) & (wall[:, :2] < hi[:2]), axis=1)  # obstacles
    if inside.any():
        r = np.linalg.norm(wall[inside, :2] - c[:2], axis=1)
        if np.any(r < swept + 0.5 * dx):
            raise ValueError(f"{label}: an obstacle lies in the circle of radius {swept:.4g} m "
                             "the wheel sweeps: shorten the paddles or move the axle")
    world = c + np.asarray(rotate(jnp.asarray(samples), float(case.state.wheel.angle)))
    gap = min_distance(np.asarray(case.state.fluid.x, float), world)
    if gap < 0.5 * dx - tol:
        raise ValueError(f"{label}: the wheel overlaps the fluid at the start (closest fluid "
                         f"particle {gap:.3g} m from a wheel sample; at least dx/2 = "
                         f"{0.5 * dx:.3g} m needed): shorten the paddles or raise the axle")
    return v


def _midlines(paddles, hub_radius, length, pitch):
    """Roots and tips (P, 2) of the paddles' midlines, m (host floats; paddle 0 along +x)."""
    a = 2.0 * np.pi * np.arange(paddles) / paddles
    e = np.stack([np.cos(a), np.sin(a)], -1)
    tilt = np.stack([np.cos(a + pitch), np.sin(a + pitch)], -1)
    return hub_radius * e, hub_radius * e + length * tilt


def _tip_gap(base, length, pitch) -> float:
    """Distance from paddle 0's tip to the nearest other paddle's midline segment, m."""
    root, tip = _midlines(base["paddles"], base["hub_radius"], length, pitch)
    p, a, d = tip[0], root[1:], tip[1:] - root[1:]
    u = np.clip(np.sum((p - a) * d, -1) / np.sum(d * d, -1), 0.0, 1.0)
    return float(np.min(np.linalg.norm(p - a - u[:, None] * d, axis=-1)))


def _axle(axle, height):
    """The case's axle with its y coordinate replaced by ``height`` (traced or not)."""
    axle = np.asarray(axle, float)
    if isinstance(height, jax.core.Tracer):
        return jnp.asarray(axle, height.dtype).at[1].set(height)
    return np.concatenate([axle[:1], [float(height)], axle[2:]])


def wheel_design(case: Case, *, pitch=None, paddle_length=None, axle_height=None,
                 inertia: str = "geometry") -> Case:
    """The case with its paddle wheel rebuilt from a design; each value traced or not.

    Args:
        case: a case with the built-in paddle wheel (``waterwheel``, ``custom``).
        pitch: tilt β of every paddle about its root, rad, |β| < π/2, counter-clockwise
            positive (default: the case's, 0 for a built case).
        paddle_length: m (default the case's); the samples along a paddle stay as many as
            the case has, spaced L/n_r apart (``MIN_SPACING``–``MAX_SPACING``·dx).
        axle_height: the axle's y, m (default the case's); x (and z) stay.
        inertia: 'geometry' (default): the inertia follows the design at the solid density
            the case's inertia implies — I = ρ_w·A(design) with ρ_w = I_case/A(case),
            A the area moment of ``geometry.paddle_wheel_inertia`` — the builder's own
            geometric inertia when it derived I from wheel_density; 'fixed': keep
            ``case.params.wheel_inertia``.

    Returns:
        a ``Case`` sharing config, neighbour system and list with ``case``, whose
        ``state.wheel_body`` (samples, volumes, axle) and ``params.wheel_inertia`` are JAX
        functions of the design: ``jax.grad`` of a loss of ``rollout(returned case)``
        reaches pitch, paddle_length and axle_height. With concrete values the design is
        checked (``check_wheel_design``) and recorded in ``geometry['wheel']`` (pitch,
        paddle_length, tip radius, axle, swept radius, samples per paddle). Under ``jax.grad``
        the list cannot grow: size it with an eager rollout of the design (``rollout(...,
        return_neighbours=True)``) or check ``obs.neighbour_overflow``.
    """
    if inertia not in ("geometry", "fixed"):
        raise ValueError(f"inertia={inertia!r}: use 'geometry' (follows the design) or 'fixed'")
    base = _base(case)
    inputs = _inputs(base, pitch, paddle_length, axle_height)
    values = check_wheel_design(case, **inputs)
    cfg, state = case.config, case.state
    dtype = state.fluid.x.dtype
    body = paddle_wheel_body(
        cfg.dim, cfg.dx, cfg.kernel, cfg.support_radius, paddles=base["paddles"],
        hub_radius=base["hub_radius"], paddle_thickness=base["paddle_thickness"],
        n_length=base["n_length"], paddle_length=inputs["paddle_length"], pitch=inputs["pitch"],
        axle=_axle(base["axle"], inputs["axle_height"]), width=base["width"], dtype=dtype)
    params = case.params
    if inertia == "geometry":
        def area(length, beta):
            return paddle_wheel_inertia(cfg.dim, 1.0, base["paddles"], base["hub_radius"],
                                        length, base["paddle_thickness"], base["width"],
                                        pitch=beta)
        density = params.wheel_inertia / area(base["paddle_length"], base["pitch"])
        params = dataclasses.replace(params, wheel_inertia=(
            density * area(jnp.asarray(inputs["paddle_length"], dtype),
                           jnp.asarray(inputs["pitch"], dtype))).astype(params.wheel_inertia.dtype))
    geometry = case.geometry
    if None not in values.values():
        samples = np.asarray(body.samples, float)
        tip = _midlines(1, base["hub_radius"], values["paddle_length"], values["pitch"])[1][0]
        geometry = {**geometry, "wheel": {
            **geometry["wheel"], "paddle_length": values["paddle_length"],
            "tip_radius": float(np.linalg.norm(tip)), "axle": np.asarray(body.axle, float).tolist(),
            "swept_radius": float(np.max(np.linalg.norm(samples[:, :2], axis=1))) + 0.5 * cfg.dx,
            "design": {"pitch": values["pitch"], "paddle_length": values["paddle_length"],
                       "axle_height": values["axle_height"],
                       "samples_per_paddle": base["n_length"]}}}
    return dataclasses.replace(case, state=dataclasses.replace(state, wheel_body=body),
                               params=params, geometry=geometry)


def wheel_design_value_and_grad(case: Case, loss, *, inertia: str = "geometry", **design):
    """``(value, grads)`` of ``loss(designed_case)`` w.r.t. the design values given.

    ``design`` holds one or more of ``DESIGN_VARIABLES`` (pitch rad, paddle_length m,
    axle_height m) as numbers; they are checked (``check_wheel_design``, ValueError naming a
    bad one) before ``jax.value_and_grad`` traces ``loss``, which takes the ``Case`` of
    ``wheel_design`` and returns a scalar. ``grads`` is a dict name → derivative (units of
    the loss per rad or per m).
    """
    unknown = sorted(set(design) - set(DESIGN_VARIABLES))
    if unknown or not design:
        raise ValueError(f"design variables {unknown or '(none)'}: give one or more of "
                         f"{', '.join(DESIGN_VARIABLES)}")
    check_wheel_design(case, **design)
    dtype = case.state.fluid.x.dtype
    point = {k: jnp.asarray(float(v), dtype) for k, v in design.items()}
    value, grads = jax.value_and_grad(
        lambda d: loss(wheel_design(case, inertia=inertia, **d)))(point)
    return value, grads
