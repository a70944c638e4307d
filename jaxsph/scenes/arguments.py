"""What a builder argument is, declared with the argument: the table of a scene file it is
written in, its kind, its help and its check — the metadata ``Numerics`` fields carry, for
the geometry and physics arguments of the scene builders.

A builder annotates each of its arguments with an ``Arg``::

    def dambreak(dim: Annotated[int, DIM] = 2,
                 dx: Annotated[float | None, DX(default="column width/50 (2D), /12 (3D)")] = None,
                 ...)

and the scene schema (``schema.KEYS``), the ``jaxsph run`` flags and the text ``jaxsph
scene NAME`` prints are generated from these annotations and the signatures' defaults
(``builder_args``), so an argument, its help and its default are written once, where the
builder takes it. The constants below are the arguments several builders share; a builder
adapts one to its own meaning by calling it (``DX(default=...)``, ``WIDTH(help=...)``).
The wheel's flat keywords carry the same metadata on the fields of ``wheels.PaddleWheel``
and ``wheels.MeshWheel``.
"""
from __future__ import annotations

import dataclasses
import inspect
import typing

__all__ = ["Arg", "builder_args"]

P, NN = "positive", "nonnegative"


@dataclasses.dataclass(frozen=True)
class Arg:
    """One builder argument's metadata.

    Attributes:
        table: the scene-file table it is written in (``[tank] length`` → ``tank_length``).
        kind: 'int', 'float', 'str', 'bool', 'path', 'floats', 'number_or_floats', 'points'
            or 'entries' (an array of tables), as ``schema.Key.kind``.
        help: what it is, with units (no default: that comes from the signature).
        check: 'positive' or 'nonnegative' for numbers, what a scene file's value must be.
        choices: allowed strings, if limited.
        default: how the builder derives a None default, in words ('5·width'), or that it
            is required ('required'); None when the signature's default is the value.
        aliases: extra flags ``(flag, value, help)`` setting it to ``value``.
    """

    table: str
    kind: str
    help: str
    check: str | None = None
    choices: tuple = ()
    default: str | None = None
    aliases: tuple = ()

    def __call__(self, **changes) -> "Arg":
        """This argument as one builder means it: the same with ``changes``."""
        return dataclasses.replace(self, **changes)


def builder_args(fn) -> dict:
    """The annotated arguments of builder ``fn``: name → (``Arg``, default), in signature
    order (arguments without an ``Arg`` — ``numerics``, ``force``, ``wheel`` — left out)."""
    hints = typing.get_type_hints(fn, include_extras=True)
    out = {}
    for p in inspect.signature(fn).parameters.values():
        meta = [m for m in getattr(hints.get(p.name), "__metadata__", ()) if isinstance(m, Arg)]
        if meta:
            out[p.name] = (meta[0], p.default)
    return out


# --------------------------------------------------------------------------- shared ones
DIM = Arg("scene", "int", "spatial dimension, 2 or 3")
DX = Arg("scene", "float", "particle spacing, m", P)
WIDTH = Arg("column", "float", "water column width a, m", P)
HEIGHT = Arg("column", "float", "water column height, m (Martin & Moyce: 2a)", P)
TANK_LENGTH = Arg("tank", "float", "inner tank length along x, m", P)
TANK_HEIGHT = Arg("tank", "float", "inner tank height along y, m", P)
DEPTH = Arg("tank", "float", "3D only: tank (and column) depth along z, m", P)
LAYERS = Arg("tank", "int", "boundary sample layers per wall and body", P)
OBSTACLES = Arg("obstacle", "entries", "static bodies: boxes (lower, upper) or closed meshes "
                                       "(mesh, scale, translate), each with optional layers; "
                                       "fluid inside them is removed")
BODIES = Arg("body", "entries", "free rigid bodies the fluid moves: boxes (lower, upper), "
                             "discs/spheres (centre, radius) or closed meshes, each with a "
                             "density or mass, and optionally angle (deg), velocity, "
                             "angular_velocity")
LATTICE = Arg("vortex", "str", "start lattice", choices=("square", "hexagonal", "rings",
                                                         "jittered"))
SEED = Arg("vortex", "int", "seed of the random start offsets")
VISCOSITY = Arg("params", "float", "kinematic viscosity, m²/s", NN)
REST_DENSITY = Arg("params", "float", "rest density ρ0, kg/m^dim", P)
GRAVITY = Arg("params", "number_or_floats", "gravity, m/s²: a magnitude along −y or a vector")
