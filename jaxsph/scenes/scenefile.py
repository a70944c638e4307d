"""Scene files (TOML): a scenario builder, its arguments, numerics, parameters and outputs.

A scene file names one builder of ``registry.BUILDERS`` and gives its keyword arguments,
grouped into tables for reading; ``jaxsph run FILE.toml`` builds and runs it, and the
built-in scenarios are such files shipped in ``jaxsph/data/scenes`` (``jaxsph scene NAME``
prints one, complete, to start from)::

    [scene]
    builder = "waterwheel"      # any name of registry.BUILDERS (jaxsph scene lists them)
    dim = 2
    dx = 0.05                   # m

    [column]                    # the dam-break water column at the back wall
    width = 1.0
    height = 2.0

    [tank]
    length = 5.0                # → waterwheel(tank_length=5.0)
    layers = 3

    [[obstacle]]                # static bodies, any number: a box or a closed mesh
    mesh = "rock.stl"           # relative to this file
    translate = [3.0, 0.0, 0.0]

    [wheel]
    paddles = 6
    axle = [2.0, 0.6]
    friction = 0.1              # → wheel_friction

    [params]
    viscosity = 1e-6

    [numerics]                  # the fields of numerics.Numerics
    iterations = 10

    [output]
    t_end = 1.5                 # s

    [probes]                    # recorded per step under /observables/probes/…
    pressure = [[5.0, 0.1]]     # points, m (→ probe_pressure, flag --probe-pressure X Y)
    wall_pressure = [[5.0, 0.1, -1.0, 0.0]]  # a point on a wall face, then the normal into
                                # the fluid: placed dx/2 inside, as jaxsph.wall_probe does
                                # (3D: [x, y, z, nx, ny, nz]; flag --probe-wall-pressure)
    velocity = [[2.0, 0.5]]     # (→ probe_velocity)
    gauge = [1.0, 3.0]          # x of a vertical line (3D: [x, z]) (→ probe_gauge, flag
                                # --probe-gauge X)
    gauge_mode = "wetted"       # wetted length of the line | top: its highest wet point

One schema (``schema.KEYS``: table, key, builder argument, kind, help — generated from the
builders' argument declarations, ``arguments.Arg``) serves the file reader, the error
messages, the ``jaxsph run`` flags (``add_arguments``) and the complete text ``jaxsph scene
NAME`` prints (``scene_text``): a key ``k`` of table ``t`` is the builder argument ``t_k``
when that is its name (``[tank] length`` → ``tank_length``, ``[wheel] friction`` →
``wheel_friction``), else ``k``; its flag is ``--`` + the argument name with dashes
(``--tank-length``, ``--wheel-friction``). Paths in a file are relative to the file; paths
on the command line to the working directory. The shipped scenes hold only what differs
from their builder's defaults, and a file may start from another scene with ``[scene]
extends = "waterwheel"`` (or a file's path).

A ``[probes]`` key K is the name ``probe_K`` and the flag ``--probe-K`` (``core.probes``: one
name per probe kind). A renamed key keeps its old spellings for a while (``Key.old_keys``,
``old_flags``, ``RENAMED``): ``[probes] gauges`` and ``--gauge`` still set ``probe_gauge``,
with a DeprecationWarning naming the new spelling.
"""
from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
import math
import re
import textwrap
import tomllib
import warnings
from pathlib import Path

import numpy as np

from ..core.probes import GAUGE_MODES, Probes, wall_probes
from .case import Case
from .probing import with_probes
from .registry import BUILDERS, argument_specs, builder_arguments, estimate
from .schema import (BY_NAME, ENTRY_KEYS, FILE_ONLY, KEYS, OLD_KEYS, OUTPUT_NAMES, PROBE_NAMES,  # noqa: F401
                     RENAMED, RUN_NAMES, TABLE_HELP, TABLES, Key, Output, default_words,
                     kind_words)

#: Where the built-in scene files live (package data).
SCENE_DIR = Path(__file__).resolve().parents[1] / "data" / "scenes"
#: The built-in scenes, in the order ``jaxsph scene`` lists them (the last two: validation
#: benchmarks, experiments/buchner_wall_pressure.py and experiments/spheric_test2.py).
BUILTIN = ("dambreak", "waterwheel", "hydrostatic_tank", "custom", "buchner_dambreak",
           "spheric_test2", "lid_driven_cavity", "taylor_couette", "river_wheel",
           "floating_box", "floating_box_3d")


# --------------------------------------------------------------------------- values
class UnknownSceneKey(KeyError, ValueError):
    """A scene key (an override's name, a file's key) that the schema does not hold.

    A KeyError (the lookup failed) and a ValueError (bad input: the command line prints it
    as one line); ``str()`` is the message itself, without the quotes KeyError adds.
    """

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def _close_matches(name: str, table: str | None = None) -> list:
    """Schema spellings close to ``name``, as 'width' ([column] width) or 'tank_length':
    a ``<table>_<key>`` (or dashed, upper-case …) spelling of a key is that key alone
    (``column_width`` → ``width``); else names and table keys that look alike (difflib),
    at most two. ``table``: only that table's bare keys are candidates."""
    spellings = {}
    for k in KEYS:
        spellings.setdefault(k.name, k)
        spellings.setdefault(f"{k.table}_{k.key}", k)
        if table is None or k.table == table:
            spellings.setdefault(k.key, k)
    lowered = str(name).lower().replace("-", "_").replace(" ", "_")
    if lowered in spellings and lowered != name:
        return [spellings[lowered]]  # the same key, spelt another way: that one only
    out = [spellings[m] for m in difflib.get_close_matches(lowered, list(spellings), n=6,
                                                           cutoff=0.7)]
    seen, keys = set(), []
    for k in out:
        if k.name not in seen:
            seen.add(k.name)
            keys.append(k)
    return keys[:2]


def _did_you_mean(name: str, *, as_name: bool, table: str | None = None) -> str:
    """" (did you mean 'width' ([column] width in a file)?)" for an unknown name
    (``as_name``: a builder argument), " (did you mean 'width'?)" for a key of ``table``,
    or ''."""
    keys = _close_matches(name, table)
    if not keys:
        return ""
    if as_name:  # a builder argument name, and where it goes in a file
        words = [f"'{k.name}' ([{k.table}] {k.key} in a file)" for k in keys]
    else:
        words = [f"'{k.key}' in [{k.table}]" if k.table != table else f"'{k.key}'"
                 for k in keys]
    return f" (did you mean {' or '.join(words)}?)"


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _convert(kind: str, value, name: str, help: str, where: str, base: Path | None,
             choices=(), check=None):
    """``value`` as the schema says (floats, an absolute path …), or ValueError naming
    ``where`` (file and table, or the flag), the key and what is allowed."""
    def bad(what):
        return ValueError(f"{where}: {name}={value!r} {what} ({help})")

    if kind == "int":
        if not (_is_number(value) and float(value).is_integer()):
            raise bad(f"must be {kind_words(kind)}")
        value = int(value)
    elif kind == "float":
        if not _is_number(value):
            raise bad(f"must be {kind_words(kind)}")
        value = float(value)
    elif kind in ("str", "path"):
        if not isinstance(value, str) or not value:
            raise bad(f"must be {kind_words(kind)}")
        if choices and value.lower() not in choices:
            raise bad(f"is not allowed: choose one of {', '.join(choices)}")
        if kind == "path":
            path = Path(value).expanduser()
            path = path if path.is_absolute() or base is None else base / path
            value = str(path.resolve())
    elif kind == "bool":
        if not isinstance(value, bool):
            raise bad(f"must be {kind_words(kind)}")
    elif kind == "points" and check == "wall":  # [[x, y, nx, ny], …]: a point and a normal
        try:
            wall_probes(value, None, name=name)  # checks only: dx comes with the case
        except ValueError as e:
            raise ValueError(f"{where}: {e}") from None  # it says what to give
        return [[float(c) for c in entry] for entry in value]
    elif kind == "points":
        points = value if isinstance(value, (list, tuple)) and value else None
        if points is not None:
            points = [[float(v)] if _is_number(v) else v for v in points]
        if points is None or not all(isinstance(pt, (list, tuple)) and pt
                                     and all(_is_number(c) for c in pt) for pt in points):
            raise bad(f"must be {kind_words(kind)}")
        value = [[float(c) for c in pt] for pt in points]
        numbers = [c for pt in value for c in pt]
        if any(not math.isfinite(c) for c in numbers):
            raise bad("must be finite")
        return value
    elif kind in ("floats", "number_or_floats"):
        if kind == "number_or_floats" and _is_number(value):
            value = float(value)
        elif (isinstance(value, (list, tuple)) and value
              and all(_is_number(v) for v in value)):
            value = [float(v) for v in value]
        else:
            raise bad(f"must be {kind_words(kind)}")
    else:  # pragma: no cover - a schema error
        raise AssertionError(kind)
    numbers = [value] if _is_number(value) else value if isinstance(value, list) else []
    if any(not math.isfinite(v) for v in numbers):
        raise bad("must be finite")
    if check == "positive" and any(v <= 0 for v in numbers):
        raise bad("must be a positive number")
    if check == "nonnegative" and any(v < 0 for v in numbers):
        raise bad("must be >= 0")
    return value


def _check_path(value: str, where: str, name: str):
    if not Path(value).is_file():
        raise ValueError(f"{where}: {name}: {value} does not exist (paths in a scene file are "
                         "relative to the file, on the command line to the working directory)")


def _entries(table: str, items, source: str, base: Path, dim_hint=None) -> list:
    """An array of tables ([[obstacle]], [[fluid]]) checked against its entry keys."""
    keys = ENTRY_KEYS[table]
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise ValueError(f"{source}: {table} must be an array of tables, written [[{table}]] "
                         f"once per entry")
    out = []
    for n, item in enumerate(items):
        where = f"{source} [[{table}]] #{n + 1}"
        entry = {}
        for k, v in item.items():
            if k not in keys:
                raise UnknownSceneKey(f"{where}: unknown key {k!r}"
                                      f"{_did_you_mean_entry(k, keys)}; allowed: "
                                      f"{', '.join(keys)}")
            kind, help = keys[k]
            entry[k] = _convert(kind, v, k, help, where, base,
                                check="positive" if k == "scale" else None)
            if kind == "path":
                _check_path(entry[k], where, k)
        out.append(entry)
    return out


def _did_you_mean_entry(key: str, keys) -> str:
    close = difflib.get_close_matches(str(key).lower(), list(keys), n=1, cutoff=0.7)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _accepting(name: str) -> list:
    return [b for b in BUILDERS if name in builder_arguments(b)]


def _misplaced(name: str, builder: str) -> str:
    """Where ``name`` does apply: e.g. 'the waterwheel scenario only (or a custom scene)'."""
    named = [b for b in _accepting(name) if b != "custom"]
    text = f"the {' / '.join(named)} scenario only" if named else "custom scenes only"
    if named and "custom" in _accepting(name):
        text += " (or a custom scene)"
    return text


# --------------------------------------------------------------------------- scenes
@dataclasses.dataclass(frozen=True)
class Scene:
    """A parsed scene: builder, the arguments given (schema names → checked values, paths
    absolute), a name (the built-in's, or the file's stem), where it came from (for
    messages) and its file (None for a built-in scene).

    ``values`` holds only what the file (or an override) gave: everything else takes the
    builder's default. Output keys (``Output``) are in ``values`` too.
    """

    builder: str
    values: dict
    name: str
    source: str
    file: str | None = None

    def builder_kwargs(self) -> dict:
        """The keyword arguments for ``BUILDERS[self.builder]``."""
        return {k: v for k, v in self.values.items() if k not in RUN_NAMES}

    def probes(self, dx: float | None = None, dim: int | None = None):
        """The ``[probes]`` of this scene as a ``Probes`` (None without any).

        The wall probes (``wall_pressure``: a point on a wall face and the normal into the
        fluid) are placed dx/2 inside the fluid as ``wall_probe`` does and follow the
        pressure probes. ``dx`` (m) and ``dim``: the case's (``build`` passes them); default
        the scene's ``[scene] dx`` and ``dim``. Wall probes without any dx: ValueError.
        """
        given = {k: self.values[k] for k in PROBE_NAMES if k in self.values}
        if not given:
            return None
        pressure = [tuple(p) for p in given.get("probe_pressure", ())]
        walls = given.get("probe_wall_pressure")
        if walls:
            dx = self.values.get("dx") if dx is None else dx
            dim = self.values.get("dim") if dim is None else dim
            if dx is None:
                raise ValueError(f"{self.source}: [probes] wall_pressure needs the particle "
                                 "spacing to place its probes dx/2 inside the fluid: give "
                                 "[scene] dx (or build the scene: the case's dx is used)")
            pressure += list(wall_probes(walls, float(dx), dim, name="wall_pressure"))
        mode = str(given.get("probe_gauge_mode", GAUGE_MODES[0])).lower()
        return Probes(pressure=pressure, velocity=given.get("probe_velocity", ()),
                      gauge=given.get("probe_gauge", ()), gauge_mode=mode)

    def output(self) -> Output:
        """The run's outputs, defaults filled in (``out``: runs/<name>.h5)."""
        given = {k: v for k, v in self.values.items() if k in OUTPUT_NAMES}
        out = Output(**given)
        if out.out is None:
            out = dataclasses.replace(out, out=str(Path("runs") / f"{self.name}.h5"))
        return out

    def with_overrides(self, overrides: dict, *, origin: str = "the command line") -> "Scene":
        """This scene with ``overrides`` (schema name → value, e.g. from ``jaxsph run``
        flags) on top, checked like file values; paths relative to the working directory.

        Raises ValueError naming the flags that do not apply to this scene's builder, and
        ``UnknownSceneKey`` (a KeyError and a ValueError) for a name that is no scene key,
        with its close matches and the allowed keys.
        """
        if not overrides:
            return self
        overrides = _renamed(overrides)
        takes = set(builder_arguments(self.builder)) | set(RUN_NAMES)
        unknown = [n for n in overrides if n not in BY_NAME]
        if unknown:
            allowed = [k.name for k in KEYS if k.name in takes and k.kind != "entries"
                       and k.name not in FILE_ONLY]
            raise UnknownSceneKey(
                "; ".join(f"{_key_shown(n)} is not a scene key"
                          f"{_did_you_mean(n, as_name=True)}" for n in map(str, unknown))
                + f"; allowed keys of a {self.builder} scene: "
                + ", ".join(allowed))
        foreign = [n for n in overrides if n not in takes]
        if foreign:
            flags = {n: "/".join([BY_NAME[n].flag] + [a[0] for a in BY_NAME[n].aliases])
                     for n in foreign}
            raise ValueError("; ".join(f"{flags[n]} applies to {_misplaced(n, self.builder)}"
                                       for n in foreign)
                             + f": {self.source} is a {self.builder} scene")
        values = dict(self.values)
        for n, v in overrides.items():
            key = BY_NAME[n]
            if key.kind == "entries":  # [[fluid]] / [[obstacle]]: a list of tables
                values[n] = _entries(key.table, v, key.name, Path.cwd())
                continue
            values[n] = _convert(key.kind, v, n, key.help, key.flag, Path.cwd(), key.choices,
                                 key.check)
            if key.kind == "path" and n != "out" and n != "movie":
                _check_path(values[n], key.flag, n)
        return dataclasses.replace(self, values=values)

    def estimate(self) -> dict:
        """Particle counts and peak memory of building and running this scene, without
        building it (``registry.estimate``): n_fluid, n_boundary, n_wheel, n_total, bytes
        (peak estimate), available_bytes. A bad argument raises as ``build`` does."""
        try:
            return estimate(self.builder, **self.builder_kwargs())
        except ValueError as e:
            raise ValueError(f"{self.source}: {e}") from e

    def build(self, force: bool = False) -> Case:
        """The ``Case``; a builder's ValueError comes back prefixed with the scene's source.

        Refused (ValueError "… ~X GiB needed, Y GiB available on this machine: raise --dx or
        pass --force") when ``estimate()`` exceeds the memory available, unless ``force``.
        The ``[probes]`` are attached to the built case (``scenes.probing.with_probes``).
        """
        try:
            case = BUILDERS[self.builder](**self.builder_kwargs(), force=bool(force))
            # wall probes go dx/2 inside the fluid at the spacing the case has (a builder's
            # default dx when the scene gives none)
            probes = self.probes(dx=case.config.dx, dim=case.config.dim)
            self._check_wall_probes(case, probes)
            return case if probes is None else with_probes(case, probes)
        except ValueError as e:
            raise ValueError(f"{self.source}: {e}") from e


    def _check_wall_probes(self, case, probes) -> None:
        """ValueError naming the ``wall_pressure`` entry whose probe (dx/2 from its point)
        lies outside the tank: ``with_probes`` would name it as a plain pressure probe."""
        walls = self.values.get("probe_wall_pressure") or ()
        if not walls:
            return
        lo = np.asarray(case.geometry["tank_lower"], float)
        hi = np.asarray(case.geometry["tank_upper"], float)
        tol = 1e-9 * max(1.0, float(np.max(np.abs(hi))))
        placed = probes.pressure[len(probes.pressure) - len(walls):]
        for j, (entry, pt) in enumerate(zip(walls, placed)):
            if np.any(np.asarray(pt) < lo - tol) or np.any(np.asarray(pt) > hi + tol):
                raise ValueError(f"wall_pressure[{j}]={entry} puts its probe at "
                                 f"{[round(c, 12) for c in pt]}, outside the tank "
                                 f"{lo.tolist()}–{hi.tolist()} m: give a point on a wall face "
                                 "of the tank and the normal pointing into the fluid")
        if case.config.boundary_pressure == "akinci":
            # measured: experiments/wall_pressure.py, the README's probe paragraph
            warnings.warn(
                f"{self.source}: wall_pressure probes read the first fluid layer, which "
                "boundary_pressure='akinci' (the default: its one-sided wall term does no "
                "work) leaves about +40 % over the hydrostatic pressure at rest; for wall "
                "loads set boundary_pressure = \"adami\" ([numerics], or --boundary-pressure "
                "adami: +1 % at rest)", UserWarning, stacklevel=3)


def parse_scene(text: str, source: str = "<scene>", base=None, name: str = "scene", *,
                _chain: tuple = ()) -> Scene:
    """A ``Scene`` from TOML text. ``base``: the folder relative paths are taken from
    (default: the working directory); ``source`` names it in error messages.

    ``[scene] extends = "waterwheel"`` (a built-in scene's name, or a scene file relative
    to this one) starts from that scene: its builder and values, this text's keys on top
    (an array of tables, [[fluid]] or [[obstacle]], replaces the extended one's)."""
    base = Path.cwd() if base is None else Path(base)
    # A byte-order mark (Windows editors write one) is no TOML: the text starts after it.
    text = text.removeprefix("\ufeff")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        # tomllib names the place, not the text: show the line (e.g. a key given twice).
        at = re.search(r"at line (\d+)", str(e))
        lines = text.splitlines()
        line = lines[int(at.group(1)) - 1].strip() if at and 0 < int(at.group(1)) <= len(
            lines) else ""
        raise ValueError(f"{source}: not valid TOML: {e}"
                         + (f": {line if len(line) <= 200 else line[:197] + '…'}" if line
                            else "")) from e
    allowed_tables = [f"[{t}]" if t not in ENTRY_KEYS else f"[[{t}]]" for t in TABLES]
    for table, content in doc.items():
        is_table = isinstance(content, dict) or (
            isinstance(content, list) and content and all(isinstance(c, dict) for c in content))
        if not is_table:
            # ``key = value`` above the first [table] header: TOML puts it in no table.
            raise ValueError(f"{source}: {_key_shown(table)} = {_shown(content)} is a key "
                             "outside any table (above the first [table] header): "
                             f"{_home(table)}")
        if isinstance(content, list) and table in TABLES and table not in ENTRY_KEYS:
            raise ValueError(f"{source}: [[{table}]] is an array of tables, but [{table}] is "
                             f"one table: write its header once as [{table}]")
        if table not in TABLES:
            close = difflib.get_close_matches(str(table).lower(), list(TABLES), n=1,
                                              cutoff=0.6)
            hint = (f" (did you mean {allowed_tables[list(TABLES).index(close[0])]}?)"
                    if close else "")
            raise ValueError(f"{source}: unknown table [{_key_shown(table)}]{hint}; allowed: "
                             f"{', '.join(allowed_tables)}")
    scene = doc.get("scene", {})
    parent = None
    if isinstance(scene, dict) and "extends" in scene:
        parent = _extended(scene["extends"], f"{source} [scene]", base, _chain + (source,))
    if not isinstance(scene, dict) or ("builder" not in scene and parent is None):
        raise ValueError(f"{source}: [scene] needs builder = one of "
                         f"{', '.join(repr(b) for b in BUILDERS)} (or extends = a scene to "
                         "start from)")
    builder = parent.builder if "builder" not in scene else _convert(
        "str", scene["builder"], "builder", "the scenario builder", f"{source} [scene]", base,
        tuple(BUILDERS)).lower()
    takes = set(builder_arguments(builder)) | set(RUN_NAMES)
    values = {}
    if parent is not None:  # its values first, this file's on top
        foreign = [n for n in parent.values if n not in takes]
        if foreign:
            raise ValueError(f"{source}: extends {parent.source}, a {parent.builder} scene, "
                             f"whose {', '.join(foreign)} do not apply to builder '{builder}'")
        values.update(parent.values)
    for table, content in doc.items():
        if table in ENTRY_KEYS:
            name_ = TABLES[table][next(iter(TABLES[table]))].name
            if name_ not in takes:
                raise ValueError(f"{source}: [[{table}]] does not apply to builder '{builder}' "
                                 f"(it goes with {_misplaced(name_, builder)})")
            values[name_] = _entries(table, content, source, base)
            continue
        if not isinstance(content, dict):
            raise ValueError(f"{source}: {table} must be a table, written [{table}]")
        where = f"{source} [{table}]"
        for k, v in content.items():
            key = TABLES[table].get(k)
            if key is None and (table, k) in OLD_KEYS:  # a renamed key: read, and say so
                key = OLD_KEYS[table, k]
                if key.key in content:
                    raise ValueError(f"{where}: {k} and {key.key} are the same key ({k} is "
                                     f"its old name): give {key.key} only")
                warnings.warn(f"{where}: {k} is deprecated: write {key.key} = "
                              f"{_shown(v)} (the key's name now)", DeprecationWarning,
                              stacklevel=2)
            if key is None:
                elsewhere = [f"[{t}]" for t, ks in TABLES.items() if k in ks and t != table]
                raise UnknownSceneKey(
                    f"{where}: unknown key {k!r}"
                    + (f" (it belongs in {' or '.join(elsewhere)})" if elsewhere
                       else _did_you_mean(k, as_name=False, table=table))
                    + f"; allowed keys in [{table}]: {', '.join(TABLES[table])}")
            if key.name in FILE_ONLY:
                continue
            if key.name not in takes:
                raise ValueError(f"{where}: {k} does not apply to builder '{builder}' (it goes "
                                 f"with {_misplaced(key.name, builder)})")
            values[key.name] = _convert(key.kind, v, k, key.help, where, base, key.choices,
                                        key.check)
            if key.kind == "path" and key.name not in ("out", "movie"):
                _check_path(values[key.name], where, k)
    return Scene(builder=builder, values=values, name=name, source=source)


def _extended(target, where: str, folder: Path, chain: tuple) -> Scene:
    """The scene ``[scene] extends = target`` names (``parse_scene``); ``chain``: the
    sources extending it, for the cycle check."""
    if not isinstance(target, str) or not target:
        raise ValueError(f"{where}: extends={target!r} must be a built-in scene's name "
                         f"({', '.join(BUILTIN)}) or a scene file (a string)")
    path = Path(target).expanduser()
    path = path if path.is_absolute() else folder / path
    if target in BUILTIN and not path.is_file():
        path = SCENE_DIR / f"{target}.toml"
        source = f"built-in scene {target!r}"
    elif path.is_file():
        source = str(path)
    else:
        raise ValueError(f"{where}: extends={target!r} is no built-in scene ({', '.join(BUILTIN)}"
                         f") and no file ({path} does not exist)")
    if source in chain:
        raise ValueError(f"{where}: extends={target!r} makes a cycle: "
                         f"{' → '.join(chain + (source,))}")
    return parse_scene(_read_text(path), source, base=path.resolve().parent, name=path.stem,
                       _chain=chain)


def _key_shown(key) -> str:
    """A key (or table name) as TOML writes it: bare (``dx``) when it can be, else a quoted
    string with escapes (``"wid th"``, ``"a\\nb"``): always on one line."""
    key = str(key)
    if key and all(c.isascii() and (c.isalnum() or c in "_-") for c in key):
        return key
    return json.dumps(key, ensure_ascii=False)


def _shown(value) -> str:
    """A value as a message shows it, in TOML's words (``true``, ``"a"``): short, one line."""
    try:
        text = json.dumps(value, ensure_ascii=False, default=str)
    except (TypeError, ValueError):
        text = repr(value)
    text = text.replace("\n", " ")
    return text if len(text) <= 40 else text[:37] + "…"


def _home(name: str) -> str:
    """Where key ``name`` (found above the first table) goes: 'move it into [wheel] …'."""
    name = str(name)
    if name in ENTRY_KEYS:
        return (f"{name} entries are tables, one [[{name}]] header each with its keys "
                f"({', '.join(ENTRY_KEYS[name])}) below it")
    homes = [f"[{t}]" for t, ks in TABLES.items() if name in ks and t not in ENTRY_KEYS]
    entries = [f"a [[{t}]] entry" for t, keys in ENTRY_KEYS.items() if name in keys]
    if homes or entries:
        return f"move it into {' or '.join(homes + entries)}, below that header"
    key = BY_NAME.get(name)
    if key is not None and key.kind != "entries":
        return f"write it as {key.key} = … in [{key.table}]"
    close = _close_matches(name)
    if close:
        return ("no scene key has that name (did you mean "
                + " or ".join(f"{k.key} in [{k.table}]" for k in close)
                + "?); keys go below their table's header, e.g. [scene] builder = …")
    return ("no scene key has that name; keys go below their table's header, e.g. "
            "[scene] builder = … (jaxsph scene NAME prints a complete file)")


def _read_text(path: Path) -> str:
    """A scene file's text: UTF-8 (with or without a byte-order mark), or UTF-16 with one."""
    data = path.read_bytes()
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        encoding = "utf-16"
    else:
        encoding = "utf-8-sig"
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start}): save the "
                         "scene file as UTF-8") from None


def load_scene(name_or_path) -> Scene:
    """A built-in scene by name (``BUILTIN``), a builder's defaults by its name
    (``registry.BUILDERS``: ``poiseuille``) or a scene file (.toml)."""
    text = str(name_or_path)
    if text in BUILTIN and not Path(text).is_file():
        path = SCENE_DIR / f"{text}.toml"
        return parse_scene(path.read_text(), f"built-in scene {text!r}", base=path.parent,
                           name=text)
    if text in BUILDERS and not Path(text).is_file():  # a builder alone: its defaults
        return Scene(builder=text, values={}, name=text, source=f"builder {text!r}")
    path = Path(name_or_path)
    if path.is_dir():
        raise IsADirectoryError(f"{path} is a folder, not a scene file: give a .toml file "
                                "(jaxsph scene NAME > my.toml writes one to start from)")
    if not path.is_file():
        raise ValueError(f"unknown scenario {text!r}: choose one of {', '.join(BUILTIN)} or "
                         "give a scene file (.toml)"
                         + (f"; {path} does not exist" if path.suffix else ""))
    scene = parse_scene(_read_text(path), str(path), base=path.resolve().parent,
                        name=path.stem)
    return dataclasses.replace(scene, file=str(path.resolve()))


def scene_text(name: str) -> str:
    """The complete, commented scene file of built-in scene ``name`` (``BUILTIN``) or of a
    builder (``registry.BUILDERS``: its defaults), what ``jaxsph scene NAME`` prints.

    Generated from the scene schema: the shipped file's header, then every table its
    builder takes, each key set in the shipped file with its value (and the file's comment
    on it), every other key commented out with its default for this builder and its help.
    The shipped files hold only what differs from the defaults; this text parses to the
    same scene (``load_scene(name)``)."""
    if name not in BUILTIN and name not in BUILDERS:
        raise ValueError(f"unknown scene {name!r}: choose one of {', '.join(BUILTIN)} (or a "
                         f"builder: {', '.join(b for b in BUILDERS if b not in BUILTIN)})")
    scene = load_scene(name)
    shipped = (SCENE_DIR / f"{name}.toml").read_text() if name in BUILTIN else ""
    return _scene_header(name, scene.builder, shipped) + _scene_body(scene, shipped)


_WIDTH = 92  # the printed file's line width
_TEXT_OFFSET = 27  # where a key's comment starts


def _scene_header(name: str, builder: str, shipped: str) -> str:
    lines = []
    for line in shipped.splitlines():
        if not line.startswith("#") or line.startswith("# This file holds only"):
            break
        lines.append(line)
    while lines and lines[-1].strip() == "#":
        lines.pop()
    if not lines:
        lines = [f"# jaxsph scene: the {builder} builder's defaults"]
    where = f"{BUILDERS[builder].__module__.removeprefix('jaxsph.scenes.')}.{builder}"
    lines += ["#", *textwrap.wrap(
        f"Every key below is a keyword argument of the builder {where} (a key `k` of table "
        "[t] is the argument `t_k` where one has that name: [tank] length → tank_length) and "
        "a flag of `jaxsph run` (--tank-length). Set keys are this scene's; a commented-out "
        "key shows its default here. Units are SI; paths are relative to this file.",
        _WIDTH - 2, initial_indent="# ", subsequent_indent="# ")]
    return "\n".join(lines) + "\n"


def _scene_body(scene: "Scene", shipped: str) -> str:
    """The tables of ``scene``'s builder, keys set or commented out (``scene_text``)."""
    specs = argument_specs(scene.builder)
    notes = _key_comments(shipped)
    defaults = {**builder_arguments(scene.builder),
                **{f.name: f.default for f in dataclasses.fields(Output)}}
    # a key's help, and its default in words where the commented-out line cannot show it
    helps = {n: a.help if a.default is None and d not in (None, ())
             else f"{a.help} (default {default_words(a, d)})" for n, (a, d) in specs.items()}
    out = []
    for table, keys in TABLES.items():
        mine = [k for k in keys.values() if k.name in defaults or k.name in PROBE_NAMES
                or k.name == "builder"]  # (no extends: the text is complete)
        if not mine:
            continue
        if table in ENTRY_KEYS:
            out += _entries_text(table, mine[0], scene.values.get(mine[0].name),
                                 helps.get(mine[0].name, mine[0].help))
            continue
        out += ["", f"[{table}]" + _comment(f"[{table}]", TABLE_HELP.get(table, ""))]
        for key in mine:
            note = notes.get((table, key.key))
            help_ = helps.get(key.name, key.help)
            if key.name == "builder":
                out.append(f"builder = {_toml(scene.builder)}"
                           + _comment(f"builder = {_toml(scene.builder)}", " | ".join(BUILDERS)))
            elif key.name in scene.values:
                line = f"{key.key} = {_toml(scene.values[key.name])}"
                out.append(line + _comment(line, note or help_))
            else:
                value = defaults.get(key.name)
                line = f"# {key.key} =" + ("" if value is None else f" {_toml(value)}")
                out.append(line + _comment(line, help_))
    return "\n".join(out) + "\n"


def _entries_text(table: str, key: "Key", entries, help_: str) -> list:
    """An array of tables ([[obstacle]], [[fluid]]): each entry given, or a commented-out
    one listing the entry keys."""
    out = ["", *textwrap.wrap(help_, _WIDTH - 2, initial_indent="# ", subsequent_indent="# ")]
    for entry in entries or [None]:
        out.append(f"[[{table}]]" if entry is not None else f"# [[{table}]]")
        for k, (kind, words) in ENTRY_KEYS[table].items():
            if entry is not None and k in entry:
                line = f"{k} = {_toml(entry[k])}"
            else:
                line = f"# {k} ="
            out.append(line + _comment(line, words))
    return out


def _comment(line: str, text: str) -> str:
    """``text`` as a comment after ``line``, wrapped onto comment lines aligned with it."""
    if not text:
        return ""
    pad = max(_TEXT_OFFSET - len(line), 1)
    first = _WIDTH - max(len(line) + pad, _TEXT_OFFSET) - 2
    words = textwrap.wrap(text, max(first, 30))
    rest = textwrap.wrap(" ".join(words[1:]), _WIDTH - _TEXT_OFFSET - 2) if len(words) > 1 \
        else []
    return (" " * pad + "# " + words[0]
            + "".join("\n" + " " * _TEXT_OFFSET + "# " + w for w in rest))


def _key_comments(text: str) -> dict:
    """(table, key) → the comment after that key's line in a scene file's text."""
    notes, table = {}, None
    for line in text.splitlines():
        m = re.match(r"\s*\[\[?(\w+)\]\]?", line)
        if m:
            table = m.group(1)
            continue
        m = re.match(r"\s*(\w+)\s*=[^#]*#\s*(.+)$", line)
        if m and table:
            notes[table, m.group(1)] = m.group(2).strip()
    return notes


def _toml(value) -> str:
    """``value`` (a checked scene value: number, string, bool, list) as TOML writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")  # pragma: no cover - a schema error


# --------------------------------------------------------------------------- command line
def add_arguments(parser) -> None:
    """One ``jaxsph run`` option per schema key (grouped by table): ``--dx``, ``--tank-length``,
    ``--wheel-friction``, ``--plot/--no-plot`` … Every default is None, meaning "as the
    scene says"; ``overrides(args)`` collects the ones given."""
    for table, keys in TABLES.items():
        group = parser.add_argument_group(f"[{table}]", TABLE_HELP.get(table))
        for key in keys.values():
            if key.kind == "entries" or key.name in FILE_ONLY:
                continue
            help = key.help + (f"; one of {', '.join(key.choices)}" if key.choices else "")
            options = dict(dest=key.name, default=None, help=help)
            if key.kind == "bool":
                options["action"] = argparse.BooleanOptionalAction
            elif key.kind in ("floats", "number_or_floats"):
                options.update(type=float, nargs="+", metavar="X")
            elif key.kind == "points":  # repeated: one point per flag
                options.update(type=float, nargs="+", metavar="X", action="append")
            else:
                options["type"] = {"int": int, "float": float}.get(key.kind, str)
            group.add_argument(key.flag, **options)
            for flag, value, alias_help in key.aliases:
                group.add_argument(flag, dest=key.name, action="store_const", const=value,
                                   help=alias_help)
            for flag in key.old_flags:  # the same values as key.flag, and a warning
                old = {k: v for k, v in options.items() if k not in ("action", "help")}
                group.add_argument(flag, **old, action=_old_flag(options.get("action"),
                                                                 key.flag),
                                   help=f"deprecated: {key.flag}")


def _old_flag(action, new: str):
    """An argparse action for a renamed flag: warns (DeprecationWarning naming ``new``),
    then stores (``action`` None) or appends (``action`` 'append') as the new flag does."""

    class OldFlag(argparse.Action):
        def __call__(self, parser, namespace, values, option_string=None):
            # (attributed to this module, not argparse: a filter on jaxsph's warnings, as
            # the command line may set, shows it)
            warnings.warn(f"{option_string} is deprecated: use {new}", DeprecationWarning)
            if action == "append":
                values = list(getattr(namespace, self.dest, None) or []) + [values]
            setattr(namespace, self.dest, values)

    assert action in (None, "append"), action  # (no renamed flag of another kind yet)
    return OldFlag


def _renamed(values: dict) -> dict:
    """``values`` (schema name → value) with former names (``RENAMED``) as the names now,
    each with a DeprecationWarning; both spellings of one key: ValueError."""
    out = dict(values)
    for old, new in RENAMED.items():
        if old in out:
            if new in out:
                raise ValueError(f"{old!r} and {new!r} are the same key ({old!r} is its old "
                                 f"name): give {new!r} only")
            warnings.warn(f"the scene key name {old!r} is deprecated: use {new!r}",
                          DeprecationWarning, stacklevel=3)
            out[new] = out.pop(old)
    return out


def overrides(args) -> dict:
    """The schema values given as flags in ``args`` (an argparse Namespace from a parser
    set up by ``add_arguments``)."""
    given = {}
    for key in KEYS:
        value = getattr(args, key.name, None)
        if value is None or key.kind == "entries" or key.name in FILE_ONLY:
            continue
        if key.kind == "number_or_floats" and len(value) == 1:
            value = value[0]
        given[key.name] = value
    return given
