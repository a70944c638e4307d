"""The scene schema: every key a scene file may hold, generated from what declares it.

* the builders' arguments: their ``arguments.Arg`` annotations and signature defaults
  (``registry.argument_specs``; the wheel's flat keywords from the fields of
  ``wheels.PaddleWheel`` and ``wheels.MeshWheel``);
* ``[numerics]``: the fields of ``numerics.Numerics`` (their metadata);
* ``[output]``: the fields of ``Output`` below;
* ``[probes]``: the ``PROBE_KEYS`` below (``core.probes``: one key per probe kind).

An argument several builders take is one key; its help names each builder's meaning and
default where they differ. The file reader, its messages, the ``jaxsph run`` flags
(``scenefile.add_arguments``), the text ``jaxsph scene NAME`` prints
(``scenefile.scene_text``) and the docs' key reference are all made from ``KEYS``.
"""
from __future__ import annotations

import dataclasses

from ..core.probes import GAUGE_MODES
from .bodies import BODY_KEYS, FLUID_KEYS
from .floating import BODY_ENTRY_KEYS
from .numerics import Numerics
from .registry import BUILDERS, argument_specs

__all__ = ["BY_NAME", "ENTRY_KEYS", "FILE_ONLY", "KEYS", "Key", "OLD_KEYS", "OUTPUT_NAMES", "Output",
           "PROBE_NAMES", "RENAMED", "RUN_NAMES", "TABLES", "TABLE_HELP", "default_words",
           "kind_words"]


def _setting(default, help: str, kind: str, *, check: str | None = None):
    return dataclasses.field(default=default, metadata={"help": help, "kind": kind,
                                                        "choices": (), "check": check})


@dataclasses.dataclass(frozen=True)
class Output:
    """What a scene run writes: the ``[output]`` table, and the ``jaxsph run`` flags of
    the same names."""

    t_end: float = _setting(1.0, "simulated end time, s (the run ends at the step nearest it)", "float",
                            check="positive")
    out: str | None = _setting(
        None, "trajectory file, .h5 (default runs/<scene name>.h5 in the working directory)",
        "path")
    frame_every: int | None = _setting(
        None, "steps between frames, a multiple of chunk_length (default: about 50 frames)",
        "int", check="positive")
    plot: bool = _setting(True, "write pictures and a movie next to the trajectory", "bool")
    movie: str | None = _setting(None, "animation file, .gif or .mp4 (default: next to out, "
                                       ".gif)", "path")


@dataclasses.dataclass(frozen=True)
class Key:
    """One entry of the scene schema.

    Attributes:
        name: the builder keyword argument (or ``Numerics``/``Output`` field); the argparse
            dest; the flag is ``--name-with-dashes``.
        table: the TOML table it is written in.
        kind: 'int', 'float', 'str', 'bool', 'path' (a string, resolved against the scene
            file's folder), 'floats' (a list of numbers, e.g. a point), 'number_or_floats'
            (gravity: a magnitude or a vector), 'points' (a list of points, each a list
            of numbers or one number) or 'entries' (an array of tables).
        help: what it is, with units.
        choices: allowed strings (compared case-insensitively), if limited.
        check: 'positive' or 'nonnegative' for numbers; 'wall' for wall-probe entries
            (``core.probes.wall_probes``: a point and a normal each).
        aliases: extra flags ``(flag, value, help)`` that set it to ``value`` (``--fixed-wheel``).
        in_table: its key inside the table when that is not derived from ``name``
            (``[probes] pressure`` is ``probe_pressure``).
        old_keys: former spellings of its key in the table, still read with a
            DeprecationWarning (``[probes] gauges``).
        old_flags: former flags, still taken with a DeprecationWarning (``--gauge``).
    """

    name: str
    table: str
    kind: str
    help: str
    choices: tuple = ()
    check: str | None = None
    aliases: tuple = ()
    in_table: str | None = None
    old_keys: tuple = ()
    old_flags: tuple = ()

    @property
    def key(self) -> str:
        """The key inside its table: the name without the ``<table>_`` prefix."""
        if self.in_table is not None:
            return self.in_table
        prefix = self.table + "_"
        return self.name[len(prefix):] if self.name.startswith(prefix) else self.name

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")


def _from_fields(cls, table) -> list:
    return [Key(f.name, table, f.metadata["kind"], f.metadata["help"], f.metadata["choices"],
                f.metadata["check"]) for f in dataclasses.fields(cls)]


#: The tables in the order of a complete file.
TABLE_ORDER = ("scene", "column", "tank", "cavity", "vortex", "cylinders", "channel", "stream",
               "fluid",
               "obstacle", "body", "wheel", "params", "numerics", "output", "probes")


def default_words(arg, default) -> str:
    """A builder argument's default in words: the derivation its ``Arg`` names ('5·width'),
    else the signature's value ('1e-06', 'square', 'none')."""
    if arg.default is not None:
        return arg.default
    if default is None or default == ():
        return "none"
    if isinstance(default, bool):
        return str(default).lower()
    if isinstance(default, float):
        return f"{default:g}"
    return str(default)


def _merged(name: str, uses: list) -> Key:
    """One key for argument ``name`` from each builder's (builder, Arg, default): table,
    kind and check must agree; choices are their union; the help names each builder's
    meaning and default where they differ."""
    first = uses[0][1]
    for builder, arg, _ in uses:
        if (arg.table, arg.kind, arg.check) != (first.table, first.kind, first.check):
            raise AssertionError(f"{builder}'s {name} is [{arg.table}] {arg.kind} {arg.check}, "
                                 f"another builder's [{first.table}] {first.kind} "
                                 f"{first.check}: one key, one table, kind and check")
    choices = tuple(dict.fromkeys(c for _, arg, _ in uses for c in arg.choices))
    by_help: dict = {}
    for builder, arg, default in uses:
        by_help.setdefault(arg.help, {}).setdefault(default_words(arg, default), []).append(
            builder)

    def defaults(groups: dict) -> str:
        # the most common default first, the others with the builders that have them
        ordered = sorted(groups.items(), key=lambda kv: -len(kv[1]))
        words = [ordered[0][0]] + [f"{', '.join(b)}: {d}" for d, b in ordered[1:]]
        return f"(default {'; '.join(words)})"

    if len(by_help) == 1:
        help_, groups = next(iter(by_help.items()))
        text = f"{help_} {defaults(groups)}"
    else:
        text = "; ".join(f"{', '.join(b for bs in groups.values() for b in bs)}: {help_} "
                         f"{defaults(groups)}" for help_, groups in by_help.items())
    return Key(name, first.table, first.kind, text, choices, first.check, first.aliases)


def _builder_keys() -> list:
    uses: dict = {}
    for builder in BUILDERS:
        for name, (arg, default) in argument_specs(builder).items():
            uses.setdefault(name, []).append((builder, arg, default))
    keys = [_merged(name, u) for name, u in uses.items()]
    return sorted(keys, key=lambda k: TABLE_ORDER.index(k.table))  # (stable: first use first)


#: The ``[probes]`` keys (``core.probes.Probes``): attached to the built case, any builder.
PROBE_KEYS = (
    Key("probe_pressure", "probes", "points",
        "pressure probes, m: points x y [z] (repeat the flag for more); each step records the "
        "Shepard-interpolated fluid pressure there (Pa, /observables/probes/pressure); on a "
        "wall use wall_pressure (--probe-wall-pressure), which puts the probe dx/2 inside the "
        "fluid", in_table="pressure"),
    Key("probe_wall_pressure", "probes", "points",
        "wall pressure probes: a point on a wall face, m, then the wall's normal pointing into "
        "the fluid, x y nx ny (3D: x y z nx ny nz; repeat the flag for more); each is placed "
        "dx/2 inside the fluid along the normal, as jaxsph.wall_probe does, and recorded after "
        "the pressure probes (Pa, /observables/probes/pressure)", check="wall",
        in_table="wall_pressure"),
    Key("probe_velocity", "probes", "points",
        "velocity probes, m: points x y [z] (repeat the flag for more); the Shepard-"
        "interpolated fluid velocity per step (m/s, /observables/probes/velocity)",
        in_table="velocity"),
    Key("probe_gauge", "probes", "points",
        "water-height gauges, m: x (2D) or x z (3D) of a vertical line from the floor to the "
        "lid (repeat the flag for more); per step the water height on it, m, as gauge_mode "
        "says (/observables/probes/gauge)",
        in_table="gauge", old_keys=("gauges",), old_flags=("--gauge",)),
    Key("probe_gauge_mode", "probes", "str",
        "what the gauges read: wetted (default: the total length of the line where the SPH "
        "colour field is ≥ 0.5; spray above the water adds only its thickness) or top (the "
        "height above the floor of the highest such point)", GAUGE_MODES,
        in_table="gauge_mode"),
)
#: The scene schema: every key a scene file may hold, in the order of a complete file.
KEYS = (
    Key("builder", "scene", "str", "the scenario builder", tuple(BUILDERS)),
    Key("extends", "scene", "str", "a scene this file starts from: a built-in scene's name or "
                                   "a scene file (relative to this file); this file's keys "
                                   "override its"),
    *_builder_keys(),
    *_from_fields(Numerics, "numerics"),
    *_from_fields(Output, "output"),
    *PROBE_KEYS,
)
BY_NAME = {k.name: k for k in KEYS}
#: Keys of a file alone, no builder argument and no flag.
FILE_ONLY = ("builder", "extends")
#: Former schema names (``Scene.with_overrides``' keys, argparse dests) → the names now.
RENAMED = {"gauge": "probe_gauge"}
#: (table, former key) → the schema key it now is.
OLD_KEYS = {(k.table, old): k for k in KEYS for old in k.old_keys}
#: Table → its keys, in schema order; entry tables ([[fluid]], [[obstacle]]) hold one key.
TABLES: dict = {}
for _k in KEYS:
    TABLES.setdefault(_k.table, {})[_k.key] = _k
assert list(TABLES) == [t for t in TABLE_ORDER if t in TABLES], list(TABLES)
ENTRY_KEYS = {"fluid": FLUID_KEYS, "obstacle": BODY_KEYS, "body": BODY_ENTRY_KEYS}
OUTPUT_NAMES = tuple(f.name for f in dataclasses.fields(Output))
PROBE_NAMES = tuple(k.name for k in PROBE_KEYS)
#: What every scene takes besides its builder's arguments.
RUN_NAMES = OUTPUT_NAMES + PROBE_NAMES
#: One-line help per table (the argument groups of ``jaxsph run --help``).
TABLE_HELP = {
    "scene": "what to build",
    "column": "the water column (dam break, waterwheel) or the resting water (hydrostatic tank)",
    "tank": "the closed tank: x ∈ [0, length], y ∈ [0, height], z ∈ [0, depth]",
    "cavity": "the lid-driven cavity [0, size]^dim, its lid (y = size) sliding along x",
    "vortex": "the Taylor–Green vortex in the periodic box [0, L)², L = size",
    "channel": "plane Poiseuille / Couette start-up (walls at y = 0 and y = width, periodic "
               "along x over [0, length)), or an open channel's length from its inlet to its "
               "outlet (channel, river_wheel)",
    "stream": "the open channel's stream (channel, river_wheel): it enters through the inlet "
              "plane x = 0 and leaves through the outlet plane x = length, over the floor "
              "y = 0",
    "cylinders": "Taylor–Couette: the inner cylinder (the wheel, turning at wheel_omega) "
                 "and the fixed outer one, about the origin",
    "wheel": "the wheel on a fixed axle (waterwheel, river_wheel, custom, taylor_couette's "
             "inner cylinder): paddle wheel or a mesh",
    "params": "physical parameters (differentiable Params)",
    "numerics": "time step, solver, kernel, neighbour search (jaxsph.scenes.numerics.Numerics)",
    "output": "what the run writes",
    "probes": "pressure probes (in the fluid or on a wall face), velocity probes and "
              "water-height gauges, recorded per step (jaxsph.Probes; none by default)",
}


_KIND_WORDS = {"int": "a whole number", "float": "a number", "str": "a string",
               "bool": "true or false", "path": "a file path (string)",
               "floats": "a list of numbers, e.g. [1.6, 0.6]",
               "points": "a list of points, e.g. [[1.6, 0.6], [2.0, 0.1]] (gauge: [1.0, 2.5])",
               "number_or_floats": "a number or a list of numbers"}


def kind_words(kind: str) -> str:
    """What a value of this schema ``kind`` looks like, in words ('a number', …)."""
    return _KIND_WORDS.get(kind, kind)
