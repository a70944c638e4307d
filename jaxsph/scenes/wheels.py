"""Wheels on a fixed axle: the values a builder takes (``waterwheel(wheel=PaddleWheel(...))``,
``custom(wheel=MeshWheel(...))``), the flat keywords of scene files, the CLI and stored
runs mapped onto them (``wheel_from_keywords``), and what a builder does with a wheel:
its plan (checks, defaults scaled to the scene, sample count and swept radius before
sampling; then the body-frame samples and the moment of inertia) and the checks that it
fits the tank and clears the static bodies. Lengths in m, angles in rad.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from ..core.config import finite_float, floor_digits, positive_float, positive_int
from .arguments import Arg
from .bodies import BODY_KEYS, _body_samples, _entry
from .geometry import paddle_wheel_inertia, paddle_wheel_samples
from .importers import fluid_from_mesh
from .sizing import box_cells, placed_mesh

__all__ = ["MAX_PADDLES", "MeshWheel", "PaddleWheel", "WHEEL_ARGS", "WHEEL_KEYWORDS",
           "check_wheel_clear_of_bodies", "check_wheel_fits", "take_wheel",
           "wheel_from_keywords"]

#: Most paddles of the built-in wheel (before the overlap check, which is stricter).
MAX_PADDLES = 10_000

#: The flat keywords (scene files' ``[wheel]`` keys, the CLI's flags, a stored run's
#: scenario) → the field of ``PaddleWheel`` / ``MeshWheel`` they set.
PADDLE_KEYWORDS = {"paddles": "paddles", "hub_radius": "hub_radius",
                   "paddle_length": "paddle_length", "paddle_thickness": "paddle_thickness",
                   "wheel_width": "width"}
MESH_KEYWORDS = {"wheel_mesh": "mesh", "wheel_mesh_scale": "scale",
                 "wheel_mesh_translate": "translate"}
SHARED_KEYWORDS = {"axle": "axle", "wheel_density": "density", "wheel_inertia": "inertia",
                   "wheel_friction": "friction", "wheel_load": "load", "wheel_motion": "motion",
                   "wheel_omega": "omega", "wheel_angle": "angle"}
def _arg(value, kind: str, help: str, check: str | None = None, **more):
    """A wheel field (default ``value``) with its flat keyword's metadata
    (``arguments.Arg``, table [wheel]; ``more``: its other fields)."""
    return dataclasses.field(default=value, metadata={"arg": Arg("wheel", kind, help, check,
                                                                   **more)})


@dataclasses.dataclass(frozen=True, kw_only=True)
class _Wheel:
    """What both wheels share: their axle and physics fields (keyword-only; documented
    with each wheel), those fields' checks and the case's wheel parts."""

    axle: Sequence[float] | None = _arg(None, "floats", "axle position x y [z], m",
                                        default="waterwheel: x = 2·width, above the paddle "
                                                "tips; river_wheel: mid-channel, as high as "
                                                "immersion says; mesh: its bounding-box centre")
    density: float | None = _arg(None, "float", "solid density, kg/m^dim → the inertia",
                                 "positive", default="0.5·rest density")
    inertia: float | None = _arg(None, "float", "moment of inertia, kg·m² (2D: per m), "
                                                "instead of a density", "positive",
                                 default="from the density")
    friction: float = _arg(0.0, "float", "axle friction, N·m·s", "nonnegative")
    load: float = _arg(0.0, "float", "load torque against the counter-clockwise sense, N·m")
    motion: str = _arg("free", "str", "free (turned by the fluid) or prescribed (ω held at "
                                      "wheel_omega)", choices=("free", "prescribed"),
                       aliases=(("--fixed-wheel", "prescribed",
                                 "hold the wheel at --wheel-omega (default 0) and report its "
                                 "torque"),))
    omega: float = _arg(0.0, "float", "initial (or held) ω, rad/s")
    angle: float = _arg(0.0, "float", "initial angle θ, rad")

    def turning(self) -> tuple[float, float]:
        """The checked initial (or held) ω (rad/s) and angle θ (rad)."""
        omega = finite_float("wheel_omega", self.omega, "the wheel's initial (or held) ω, rad/s")
        angle = finite_float("wheel_angle", self.angle, "the wheel's initial angle, rad")
        return omega, angle

    def _density(self, rest_density: float) -> float | None:
        """The solid density (kg/m^dim) the inertia comes from; None when it is given."""
        if self.inertia is not None and self.density is not None:
            raise ValueError("give wheel_inertia or wheel_density, not both")
        if self.inertia is not None:
            return None
        return positive_float("wheel_density",
                              0.5 * rest_density if self.density is None else self.density,
                              "the wheel's solid density, kg/m^dim")

    def parts(self, plan: dict, omega: float, angle: float) -> tuple[dict, dict, dict]:
        """Sample the planned wheel: (its ``Params`` terms wheel_inertia, wheel_friction,
        wheel_load; its ``case.scenario`` entries; ``make_case``'s wheel keywords)."""
        samples, inertia = plan["build"]()
        physical = {"wheel_inertia": inertia, "wheel_friction": self.friction,
                    "wheel_load": self.load}
        scenario = {**plan["scenario"], "wheel_omega": omega, "wheel_angle": angle}
        case = dict(wheel_samples=samples, axle=plan["axle"], wheel_angle=angle,
                    wheel_omega=omega)
        return physical, scenario, case


@dataclasses.dataclass(frozen=True)
class PaddleWheel(_Wheel):
    """The built-in paddle wheel: a hub plus ``paddles`` flat radial paddles on a fixed
    axle (the z axis in 3D), sampled in layers of boundary samples in its own frame.

    None means the builder's default, scaled to the scene (``waterwheel``: to the column
    width a; ``custom``: to 1 m, and the axle must be given).

    Attributes:
        paddles: number of paddles (≥ 1, default 6; paddle 0 points down at θ = 0).
        hub_radius: m, default 0.1·a.
        paddle_length: from the hub surface, m, default 0.4·a.
        paddle_thickness: m, default 3·dx (≥ 2·dx so fluid on the two faces never
            interact); rounded to whole dx.
        width: 3D only, the paddles' extent along the axle, m (default depth − 4·dx).
        axle: [x, y] (3D: [x, y, z]), m; ``waterwheel`` default x = 2·a, y = tip radius +
            0.1·a, z = depth/2.
        density: solid density, kg/m^dim (default 0.5·rest_density) → the inertia from the
            geometry (``geometry.paddle_wheel_inertia``), unless ``inertia`` is given.
        inertia: moment of inertia about the axle, kg·m² (2D: per unit depth, kg·m²/m).
        friction: axle friction c_f, N·m·s (I ω̇ = τ − c_f ω − τ_load).
        load: load torque τ_load, N·m, against the counter-clockwise sense.
        motion: 'free' (turned by the fluid) or 'prescribed' (ω held at ``omega``).
        omega: initial (or held) angular velocity ω, rad/s.
        angle: initial angle θ, rad.
    """

    paddles: int | None = _arg(None, "int", "paddle wheel: number of paddles", "positive",
                               default="6")
    hub_radius: float | None = _arg(None, "float", "paddle wheel: hub radius, m", "positive",
                                    default="0.1·width; river_wheel: 0.25·stream_depth")
    paddle_length: float | None = _arg(None, "float", "paddle wheel: paddle length from the "
                                                      "hub, m", "positive",
                                       default="0.4·width; river_wheel: stream_depth")
    paddle_thickness: float | None = _arg(None, "float", "paddle wheel: paddle thickness, m",
                                          "positive", default="3·dx")
    width: float | None = _arg(None, "float", "3D paddle wheel: extent along the axle, m",
                               "positive",
                               default="depth − 4·dx; river_wheel: stream_width − 4·dx")

    def plan(self, dim, dx, snap, tank_hi, *, scale, default_axle, layers, rest_density,
             sized_by_width: bool = False) -> dict:
        """The wheel checked but not yet built, in a scene of spacing ``dx`` (m; ``snap``
        rounds to whole dx) and tank [0, ``tank_hi``]: a dict with ``count`` (its samples),
        ``radius`` (an upper bound of the swept radius, m), ``axle`` (dim,), ``geometry``
        and ``scenario`` (its summary and arguments), ``default_axle`` (placed by
        ``default_axle(tip radius)``) and ``build()`` → (body-frame samples (M_w, dim),
        inertia kg·m², 2D per unit depth). Defaults scale with ``scale`` (m);
        ``sized_by_width`` names that scale (the column width) in the overlap message."""
        if dim == 2 and self.width is not None:  # (every builder: custom ignored it)
            raise ValueError("wheel_width is a 3D setting: leave it out for dim=2")
        density = self._density(rest_density)
        paddles, hub_radius, paddle_length = self.paddles, self.hub_radius, self.paddle_length
        paddle_thickness, axle, wheel_width = self.paddle_thickness, self.axle, self.width
        wheel_inertia = self.inertia
        lengths_default = hub_radius is None or paddle_length is None
        paddles = positive_int("paddles", 6 if paddles is None else paddles,
                               "the number of paddles (default 6)", MAX_PADDLES)
        hub_radius = positive_float("hub_radius", 0.1 * scale if hub_radius is None else hub_radius,
                                    "the hub radius in metres")
        paddle_length = positive_float(
            "paddle_length", 0.4 * scale if paddle_length is None else paddle_length,
            "the paddle length from the hub surface, in metres")
        thickness_default = paddle_thickness is None
        paddle_thickness = positive_float(
            "paddle_thickness", 3 * dx if paddle_thickness is None else paddle_thickness,
            "the paddle thickness in metres (at least 2·dx)")
        if paddle_thickness < 1.5 * dx:
            raise ValueError(
                f"paddle_thickness={paddle_thickness:g} m rounds to fewer than 2 sample layers "
                f"(2·dx = {2 * dx:g} m): fluid on the two faces would interact through the paddle")
        tip = hub_radius + paddle_length
        for name, value in (("hub_radius", hub_radius), ("paddle_length", paddle_length),
                            ("paddle_thickness", paddle_thickness)):
            if not value / dx < 1e6:
                raise ValueError(f"{name}={value:g} m is {value / dx:.3g}·dx at dx={dx:g} m: far "
                                 "too large a wheel for this tank; shorten it")
        paddle_thickness = snap(paddle_thickness)
        # Adjacent paddles must stand apart at their tips by at least dx (room for a row of
        # fluid particles between them): 2·R·sin(π/N) − t ≥ dx.
        apart = 2 * tip * math.sin(math.pi / paddles)  # tip to tip, m
        if paddles > 1 and apart - paddle_thickness < dx * (1 - 1e-6):
            ratio = (paddle_thickness + dx) / (2 * tip)
            most = 1 if ratio > 1 else max(1, int(math.floor(math.pi / math.asin(ratio) + 1e-9)))
            raise ValueError(
                f"paddles={paddles}: adjacent paddles would overlap (at the tip radius {tip:.4g} m "
                f"they stand {apart:.3g} m apart, less than the "
                f"paddle thickness {paddle_thickness:.3g} m + dx={dx:g} m): at most {most} paddles "
                f"fit with hub_radius={hub_radius:g} m, paddle_length={paddle_length:g} m and "
                f"paddle_thickness={paddle_thickness:g} m at dx={dx:g} m"
                + (f"; or lower dx to ≤ {floor_digits(apart / 4)} m "
                   "(the default thickness is 3·dx)" if thickness_default else "")
                + (f" (hub_radius and paddle_length default to 0.1 and 0.4 × width={scale:g} m)"
                   if sized_by_width and lengths_default else ""))
        defaulted = axle is None
        axle = _axle(default_axle(tip) if defaulted else axle, dim)
        if dim == 3:
            if wheel_width is None:
                wheel_width = tank_hi[2] - 4 * dx
                if wheel_width < 0.5 * dx:
                    raise ValueError(
                        f"the default wheel_width (depth − 4·dx = {wheel_width:.3g} m) leaves no "
                        f"wheel at dx={dx:g} m in a channel {tank_hi[2]:g} m deep: lower dx to ≤ "
                        f"{floor_digits(tank_hi[2] / 5)} m, or give wheel_width")
            wheel_width = snap(positive_float("wheel_width", wheel_width,
                                              "the wheel's extent along the axle, in metres"))
            if not wheel_width / dx < 1e6:
                raise ValueError(f"wheel_width={wheel_width:g} m is far wider than the channel")
        if wheel_inertia is None:
            wheel_inertia = paddle_wheel_inertia(dim, density, paddles, hub_radius, paddle_length,
                                                 paddle_thickness, wheel_width)
        n_r, n_t = max(1, round(paddle_length / dx)), max(1, round(paddle_thickness / dx))
        radial = hub_radius + (n_r - 0.5) * paddle_length / n_r
        radius = max(math.hypot(radial, 0.5 * (n_t - 1) * dx), hub_radius) + 0.5 * dx
        # The samples themselves (cheap: a few thousand points even in 3D), so the count that
        # the run's start line and the memory estimate give is the one the case will have (a
        # disc-area estimate said 218 where the wheel has 200 samples).
        samples = paddle_wheel_samples(dim, dx, paddles, hub_radius, paddle_length,
                                       paddle_thickness, wheel_width, phase=-0.5 * math.pi)
        count = int(len(samples))

        def build():
            return samples, wheel_inertia

        geometry = {"paddles": paddles, "hub_radius": hub_radius, "paddle_length": paddle_length,
                    "paddle_thickness": paddle_thickness, "tip_radius": tip, "width": wheel_width}
        scenario = {"paddles": paddles, "hub_radius": hub_radius, "paddle_length": paddle_length,
                    "paddle_thickness": paddle_thickness, "axle": axle, "wheel_width": wheel_width}
        return {"count": count, "radius": radius, "axle": axle, "geometry": geometry,
                "scenario": scenario, "build": build, "default_axle": defaulted}


@dataclasses.dataclass(frozen=True)
class MeshWheel(_Wheel):
    """A wheel sampled from a closed mesh (OBJ, STL, PLY …) on a fixed axle: the mesh,
    placed in the scene's coordinates (scaled by ``scale``, then moved by ``translate``),
    is sampled into the scene's ``layers`` layers of body-frame samples about the axle.

    Attributes:
        mesh: the mesh file's path (2D: its cross-section z = 0).
        scale: scale factor, applied first (default 1; e.g. 0.001 for millimetres).
        translate: translation after scaling, m (3 numbers; default none).
        axle: [x, y] (3D: [x, y, z]), m; default the centre of the placed mesh's bounding
            box.
        density: solid density, kg/m^dim (default 0.5·rest_density) → the inertia
            ρ_w Σ dx^dim (r² + dx²/6) over the mesh's cells on the dx lattice, unless
            ``inertia`` is given.
        inertia, friction, load, motion, omega, angle: as in ``PaddleWheel``.
    """

    mesh: str = dataclasses.field(metadata={"arg": Arg(
        "wheel", "path", "a closed mesh (OBJ/STL/PLY …, in scene coordinates) sampled into "
                         "the wheel, instead of the paddle wheel")})
    scale: float | None = _arg(None, "float", "mesh wheel: scale factor, applied first",
                               "positive", default="1")
    translate: Sequence[float] | None = _arg(None, "floats", "mesh wheel: translation after "
                                                             "scaling, m (3 numbers)",
                                             default="none")

    def plan(self, dim, dx, snap, tank_hi, *, scale, default_axle, layers, rest_density,
             sized_by_width: bool = False) -> dict:
        """As ``PaddleWheel.plan`` (``snap``, ``scale``, ``default_axle`` and
        ``sized_by_width`` unused: the mesh sets its size and axle); ``count`` is the
        cells of the mesh's bounding box (an upper bound), and the dict also holds the
        placed ``mesh`` entry, its ``mesh_bounds`` and ``axle_from_mesh``."""
        density = self._density(rest_density)
        axle, wheel_inertia = self.axle, self.inertia
        wheel_mesh, wheel_mesh_scale, wheel_mesh_translate = self.mesh, self.scale, self.translate
        entry = _entry({"mesh": wheel_mesh, "scale": 1.0 if wheel_mesh_scale is None
                        else wheel_mesh_scale, "translate": wheel_mesh_translate},
                       BODY_KEYS, "wheel_mesh", 0, dim)
        bounds = np.asarray(placed_mesh(entry).bounds, float)
        from_mesh = axle is None
        if from_mesh:  # the centre of the mesh's bounding box (z too: the body's middle)
            axle = bounds.mean(axis=0)[:dim]
        axle = _axle(axle, dim)
        corners = np.abs(bounds[:, :2] - np.asarray(axle[:2]))
        radius = float(np.linalg.norm(corners.max(axis=0))) + 0.5 * dx

        def build():
            samples = _body_samples(entry, dim, dx, layers) - np.asarray(axle)
            inertia = wheel_inertia
            if inertia is None:
                # The solid's cells on the dx lattice: I = ρ_w Σ dx^dim (r² + dx²/6) about the
                # axle — each square cell's own polar moment is dx^dim·dx²/6 (exact for a box).
                cells = fluid_from_mesh(entry["mesh"], dx, dim=dim, clearance=0.0,
                                        scale=entry["scale"], translate=entry.get("translate"))
                r2 = np.sum((cells[:, :2] - np.asarray(axle[:2])) ** 2, axis=1) + dx * dx / 6.0
                inertia = density * dx**dim * float(r2.sum())
            return samples, inertia

        geometry = {"mesh": entry["mesh"], "scale": entry["scale"],
                    "translate": entry.get("translate")}
        scenario = {"wheel_mesh": entry["mesh"], "wheel_mesh_scale": entry["scale"],
                    "wheel_mesh_translate": entry.get("translate"), "axle": axle}
        extent = (bounds[1, :dim] - bounds[0, :dim]) / dx + 1
        return {"count": box_cells(extent), "radius": radius, "axle": axle,
                "geometry": geometry, "scenario": scenario, "build": build, "default_axle": False,
                "mesh": entry, "mesh_bounds": bounds, "axle_from_mesh": from_mesh}


def _flat(cls, names: dict) -> dict:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    return {flat: (fields[name].metadata["arg"],
                   None if fields[name].default is dataclasses.MISSING else fields[name].default)
            for flat, name in names.items()}


#: Every flat wheel keyword → (its ``arguments.Arg``, its default), from the wheels' field
#: metadata: what scene files, the CLI and ``registry.builder_arguments`` show for a builder
#: taking ``wheel``.
WHEEL_ARGS = {**_flat(PaddleWheel, PADDLE_KEYWORDS), **_flat(MeshWheel, MESH_KEYWORDS),
              **_flat(PaddleWheel, SHARED_KEYWORDS)}
#: Every flat wheel keyword → its default.
WHEEL_KEYWORDS = {name: default for name, (_, default) in WHEEL_ARGS.items()}


def wheel_from_keywords(keywords: dict, *, optional: bool = False):
    """The wheel the flat keywords describe (``WHEEL_KEYWORDS``: a scene file's ``[wheel]``,
    the CLI's flags, a stored run's scenario and params): a ``MeshWheel`` with
    ``wheel_mesh``, else a ``PaddleWheel``. ``optional`` (a custom scene): without ``axle``
    or ``wheel_mesh`` there is no wheel (None), and any geometry or motion given for one is
    refused; its physics alone (wheel_inertia, wheel_friction, wheel_load, wheel_motion, as
    a stored wheel-less run's params carry them) are ignored. Values are checked when the
    wheel is planned."""
    unknown = sorted(set(keywords) - set(WHEEL_KEYWORDS))
    if unknown:
        raise TypeError(f"{', '.join(unknown)} are no wheel keywords; they are "
                        f"{', '.join(WHEEL_KEYWORDS)}")

    def fields(names):
        return {names[k]: v for k, v in keywords.items() if k in names}

    given = {k for k, v in keywords.items() if v is not None}
    if "wheel_mesh" in given:
        paddle = [n for n in PADDLE_KEYWORDS if n in given]
        if paddle:
            raise ValueError(f"wheel_mesh replaces the built-in paddle wheel: leave out "
                             f"{', '.join(paddle)}")
        return MeshWheel(**fields({**MESH_KEYWORDS, **SHARED_KEYWORDS}))
    if optional and "axle" not in given:
        stray = [n for n in (*PADDLE_KEYWORDS, "wheel_density", "wheel_mesh_scale",
                             "wheel_mesh_translate") if n in given]
        stray += [n for n in ("wheel_omega", "wheel_angle") if keywords.get(n, 0) != 0]
        if stray:
            raise ValueError(f"{', '.join(stray)} describe a wheel, but the scene has none: give "
                             "its axle (built-in paddle wheel) or wheel_mesh")
        return None
    mesh_only = [n for n in ("wheel_mesh_scale", "wheel_mesh_translate") if n in given]
    if mesh_only:
        raise ValueError(f"{', '.join(mesh_only)} go with wheel_mesh: give the mesh or leave "
                         "them out")
    return PaddleWheel(**fields({**PADDLE_KEYWORDS, **SHARED_KEYWORDS}))


def take_wheel(wheel, settings: dict, *, optional: bool, caller: str):
    """A builder's wheel and its other keyword arguments: ``wheel`` (a ``PaddleWheel`` or
    ``MeshWheel``) or the flat wheel keywords among ``settings`` (``wheel_from_keywords``),
    not both. Without either: None if ``optional`` (a custom scene), else ``PaddleWheel()``.
    Returns (wheel or None, ``settings`` without the wheel keywords)."""
    flat = {k: v for k, v in settings.items() if k in WHEEL_KEYWORDS}
    rest = {k: v for k, v in settings.items() if k not in WHEEL_KEYWORDS}
    if wheel is None:
        if flat:
            return wheel_from_keywords(flat, optional=optional), rest
        return (None if optional else PaddleWheel()), rest
    if not isinstance(wheel, (PaddleWheel, MeshWheel)):
        raise TypeError(f"wheel={wheel!r} must be a jaxsph PaddleWheel or MeshWheel")
    if flat:
        raise ValueError(f"{caller} got wheel= and the wheel keyword(s) {', '.join(flat)}: give "
                         "the wheel's settings in the PaddleWheel(...) / MeshWheel(...) only")
    return wheel, rest


def _axle(axle, dim) -> list:
    try:
        c = np.asarray(axle, float).reshape(-1)
    except (TypeError, ValueError):
        c = np.full(1, np.nan)
    if c.shape != (dim,) or not np.all(np.isfinite(c)):
        raise ValueError(f"axle={axle!r} must be {dim} finite coordinates (m)")
    return [float(a) for a in c]


def check_wheel_fits(wheel, tank_hi, dx):
    """The wheel's swept circle must lie inside the tank: checked before sampling, naming
    the paddles when the axle was placed by default (``make_case`` checks it exactly)."""
    c, hi = np.asarray(wheel["axle"][:2]), np.asarray(tank_hi[:2], float)
    axle_outside = bool(np.any(c <= 0) or np.any(c >= hi))
    if wheel.get("mesh") is not None:
        _check_mesh_wheel_placed(wheel, axle_outside, hi)
    if not wheel["default_axle"] and axle_outside:
        raise ValueError(f"axle {wheel['axle']} lies outside the tank [0, {list(tank_hi)}] m: "
                         "move it inside")
    room = float(min(np.min(c), np.min(hi - c)))
    radius = wheel["radius"]
    if radius > room + 1e-6 * dx:
        if wheel["default_axle"]:
            g = wheel["geometry"]
            raise ValueError(
                f"the paddle wheel (hub_radius={g['hub_radius']:g} m + paddle_length="
                f"{g['paddle_length']:g} m: it sweeps a circle of radius {radius:.4g} m) does "
                f"not fit the tank (tank_length={hi[0]:.4g} m, tank_height={hi[1]:.4g} m, "
                f"on the dx grid) with its default axle {[round(a, 6) for a in wheel['axle']]}: "
                "enlarge tank_length/tank_height, shorten the paddles or the hub, or give "
                "the axle")
        if wheel.get("mesh") is not None:
            about = ("its axle {} (the centre of its bounding box)" if wheel["axle_from_mesh"]
                     else "the axle {}").format(wheel["axle"])
            raise ValueError(
                f"the wheel mesh {wheel['mesh']['mesh']} sweeps a circle of radius "
                f"{radius:.4g} m about {about}, but the nearest wall face is {room:.4g} m "
                "away: move the mesh away from the walls (wheel_mesh_translate), scale it "
                "down (wheel_mesh_scale)"
                + (", or give an axle" if wheel["axle_from_mesh"] else ", or move the axle"))
        raise ValueError(
            f"the wheel sweeps a circle of radius {radius:.4g} m about the axle {wheel['axle']}, "
            f"but the nearest wall face is {room:.4g} m away: shorten the paddles (or the body), "
            "or move the axle")


def _check_mesh_wheel_placed(wheel, axle_outside: bool, hi) -> None:
    """A mesh wheel placed outside the tank is named as the mesh (where it is, how it was
    placed), not only by the axle derived from it."""
    b = np.asarray(wheel["mesh_bounds"], float)[:, :2]
    apart = bool(np.any(b[1] <= 0) or np.any(b[0] >= hi))  # no overlap with the tank
    if not (apart or (axle_outside and wheel["axle_from_mesh"])):
        return  # the axle check or the swept-circle check says what is wrong
    entry = wheel["mesh"]
    placed = "".join([f", scaled by {entry['scale']:g}" if entry.get("scale", 1.0) != 1.0
                      else "", f", translated by {entry['translate']}"
                      if entry.get("translate") is not None else ""])
    where = (f"x {b[0, 0]:.4g}…{b[1, 0]:.4g}, y {b[0, 1]:.4g}…{b[1, 1]:.4g} m")
    text = (f"the wheel mesh {entry['mesh']}{placed} spans {where}, which "
            f"{'lies' if apart else 'reaches'} outside the tank (x 0…{hi[0]:.4g}, "
            f"y 0…{hi[1]:.4g} m)")
    if wheel["axle_from_mesh"] and axle_outside:
        text += (f", and so does the axle {wheel['axle']} derived from it (the centre of its "
                 "bounding box)")
    raise ValueError(text + ": place the mesh inside the tank with wheel_mesh_translate "
                            "([wheel] mesh_translate in a scene file; 3 numbers, m) or "
                            "wheel_mesh_scale, or move it in the mesh file")


def check_wheel_clear_of_bodies(samples, axle, solid_bodies, dx):
    """A body in the wheel's swept circle would be hit by the turning wheel."""
    if solid_bodies is None or len(solid_bodies) == 0:
        return
    swept = float(np.max(np.linalg.norm(samples[:, :2], axis=1))) + 0.5 * dx
    r = np.linalg.norm(solid_bodies[:, :2] - np.asarray(axle[:2]), axis=1)
    if np.any(r < swept + 0.5 * dx):
        raise ValueError(f"an obstacle lies in the circle of radius {swept:.4g} m the wheel sweeps "
                         f"about its axle {list(axle)}: move the obstacle or the axle")
