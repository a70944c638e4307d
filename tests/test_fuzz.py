"""Fuzzing (hypothesis): bad values on ``jaxsph run`` and in the scenario builders.

Properties
    ``jaxsph run`` with 1–3 flags drawn from the scene schema (``scenefile.KEYS``, so every
    new key is fuzzed too) on top of a cheap base (``dambreak``/``waterwheel``/
    ``hydrostatic_tank`` at ``--dx 0.1 --t-end 0.01 --no-plot``), values finite, inf, nan, 0,
    negative, huge, tiny or strings: either it runs (exit 0, and every stored frame and the
    summary are finite) or it exits with code 2 and a one-line stderr message that names a
    flag or value given — never a traceback, a hang or a silent NaN. The builders
    (``jaxsph.dambreak``, ``hydrostatic_tank``, ``waterwheel``, ``custom``) with 1–3
    keyword arguments drawn likewise: a ``Case`` with a finite state, or ValueError /
    TypeError with a one-line message naming an argument given. ``jaxsph run FILE.toml``
    on scene files with a byte-order mark, keys above the first table, misspelt or odd key
    names (spaces, dots, unicode, empty, a newline …): it loads (building is stubbed out:
    no run per example) or exits 2 with one line naming a bad key; a BOM alone loads.

    Expensive cases are excluded by construction, not by luck: positive values of the keys
    that set the particle count or the number of steps (``dx``, lengths, ``paddles``,
    ``chunk_length``, ``t_end``, ``dt``, ``iterations``) stay in a small range; the point is
    bad values, not big runs. Every example is time-boxed (SIGALRM, ``EXAMPLE_S`` seconds;
    a process-wide faulthandler backstop ends the run if even that does not return).

Budget
    CI default: a few dozen examples (about a minute on one core; jax compiles are cached in
    the process, so the CLI is called in-process). The draws are derandomized: the same
    examples every run. More on demand::

        JAXSPH_FUZZ_EXAMPLES=500 python -m pytest -p no:xdist tests/test_fuzz.py

    (the number of examples of each property, failures then shrunk to a minimal example;
    ``JAXSPH_FUZZ_SEED=N`` draws another reproducible set instead of the derandomized one.)
"""
from __future__ import annotations

import contextlib
import faulthandler
import io
import itertools
import json
import math
import os
import re
import signal
import sys

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, Phase, example, given, seed, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import jax  # noqa: E402

import jaxsph  # noqa: E402
from jaxsph.cli import main  # noqa: E402
from jaxsph.scenes import scenefile  # noqa: E402
from jaxsph.neighbours.system import BACKENDS  # noqa: E402
from jaxsph.scenes.registry import builder_arguments  # noqa: E402

EXAMPLES = int(os.environ.get("JAXSPH_FUZZ_EXAMPLES", "0") or 0)
SEED = os.environ.get("JAXSPH_FUZZ_SEED")
#: Seconds one example may take (a run of the cheap base is about 2–5 s with its compile).
EXAMPLE_S = 40


def fuzz_settings(default: int):
    # No shrinking in the CI budget: a failing example (1–3 flags) is small already, and
    # shrinking one that hangs costs a time box per try.
    phases = [Phase.explicit, Phase.generate] + ([Phase.shrink] if EXAMPLES else [])
    s = settings(max_examples=EXAMPLES or default, deadline=None, derandomize=SEED is None,
                 database=None, print_blob=True, phases=phases,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                        HealthCheck.function_scoped_fixture])

    def wrap(f):
        f = s(f)
        return seed(int(SEED))(f) if SEED is not None else f

    return wrap


class Hang(Exception):
    """An example ran past its time box."""


@contextlib.contextmanager
def time_box(seconds: float):
    def alarm(signum, frame):
        raise Hang(f"no result after {seconds} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    # If a C++ call never returns to Python the alarm cannot fire: dump the stacks and end
    # the process rather than hang CI.
    faulthandler.dump_traceback_later(3 * seconds + 60, exit=True, file=sys.__stderr__)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        faulthandler.cancel_dump_traceback_later()


# --------------------------------------------------------------------------- values
NUMBER_WORDS = ["0", "-0", "-1", "-1e-3", "1e30", "-1e30", "nan", "-nan", "inf", "-inf",
                "1e400", "1e-30"]
STRING_WORDS = ["abc", "", " ", "1,2", "0x10", "None", "--", "-", "true", "1e3e3"]
INT_WORDS = ["0", "-1", "-7", "100000000000", "2.5", "1e3", "abc", "", "99999999999999999999"]
#: Keys whose (positive) values make the run expensive: a small safe range, no huge/tiny.
SAFE_RANGE = {
    "dx": (0.08, 0.3), "width": (0.05, 1.5), "height": (0.05, 2.0), "fill": (0.05, 1.5),
    "tank_length": (0.05, 6.0), "tank_height": (0.05, 3.0), "depth": (0.05, 1.0),
    "hub_radius": (0.01, 0.5), "paddle_length": (0.01, 1.0), "paddle_thickness": (0.01, 0.4),
    "wheel_width": (0.01, 1.0), "t_end": (1e-6, 0.03), "dt": (1e-4, 0.05),
    "support_radius": (0.05, 0.6), "skin": (0.0, 0.3), "capacity_multiplier": (0.5, 4.0),
    "wheel_mesh_scale": (0.1, 2.0),
}
INT_RANGE = {"layers": (1, 6), "paddles": (1, 40), "iterations": (1, 30),
             "chunk_length": (1, 80), "frame_every": (1, 200), "dim": (0, 5)}
#: Words that would make an expensive (not a bad) case for these keys.
EXPENSIVE_WORDS = {
    # tiny spacing or time step: a huge particle or step count
    "dx": {"1e-30"}, "dt": {"1e-30"},
    # long runs
    "t_end": {"1e30"}, "chunk_length": {"100000000000", "99999999999999999999"},
    # lengths: a huge finite box is a huge particle count
    **{k: {"1e30"} for k in ("width", "height", "fill", "tank_length", "tank_height", "depth",
                             "paddle_length", "hub_radius", "wheel_width")},
    "paddles": {"100000000000", "99999999999999999999"},
    "layers": {"100000000000", "99999999999999999999"},
}
#: Not fuzzed: the outputs (the base sets them), the 3D dimension (valid and slow).
SKIP_KEYS = {"builder", "out", "movie", "plot"}


def fmt(x: float) -> str:
    return repr(float(x))


def number_word(key: str, kind: str):
    lo, hi = SAFE_RANGE.get(key, (-1e6, 1e6))
    words = [w for w in NUMBER_WORDS if w not in EXPENSIVE_WORDS.get(key, ())]
    typical = st.floats(min_value=lo, max_value=hi, allow_nan=False).map(fmt)
    return st.one_of(st.sampled_from(words), typical, st.sampled_from(STRING_WORDS[:4]))


def int_word(key: str):
    lo, hi = INT_RANGE.get(key, (-5, 1000))
    words = [w for w in INT_WORDS if w not in EXPENSIVE_WORDS.get(key, ())]
    if key == "dim":
        return st.sampled_from(["0", "1", "2", "4", "-2", "2.0", "abc"])  # not 3: slow
    return st.one_of(st.sampled_from(words), st.integers(lo, hi).map(str))


def flag_strategy(key):
    """(argv tokens, key name, the words given) for one schema key."""
    if key.kind == "bool":
        return st.sampled_from([[key.flag], ["--no-" + key.flag[2:]]]).map(
            lambda t: (t, key.name, []))
    if key.kind == "int":
        values = int_word(key.name).map(lambda w: [w])
    elif key.kind == "float":
        values = number_word(key.name, key.kind).map(lambda w: [w])
    elif key.kind in ("floats", "number_or_floats", "points"):
        values = st.lists(number_word(key.name, key.kind), min_size=1, max_size=3)
    elif key.kind == "path":
        values = st.sampled_from(["missing.stl", "", "/", ".", "x.h5"]).map(lambda w: [w])
    else:  # str
        choices = list(key.choices) or (["auto", *BACKENDS]
                                        if key.name == "neighbour_backend" else [])
        values = st.sampled_from(choices + [c.upper() for c in choices[:1]] + STRING_WORDS) \
            .map(lambda w: [w])
    out = st.tuples(st.just(key.flag), values).map(lambda fv: ([fv[0], *fv[1]], key.name, fv[1]))
    if key.aliases:
        alias = st.sampled_from([(list(a[:1]), key.name, [a[1]]) for a in key.aliases])
        out = st.one_of(out, alias)
    return out


RUN_KEYS = [k for k in scenefile.KEYS if k.kind != "entries" and k.name not in SKIP_KEYS]
FLAG = st.sampled_from(RUN_KEYS).flatmap(flag_strategy)
FLAGS = st.lists(FLAG, min_size=1, max_size=3, unique_by=lambda f: f[1])
SCENES = st.sampled_from(["dambreak", "waterwheel", "hydrostatic_tank"])


# --------------------------------------------------------------------------- the property
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?(?:inf|nan)", re.I)


def _as_float(word):
    try:
        return float(word)
    except (TypeError, ValueError):
        return None


def names_one_of(message: str, given) -> bool:
    """Whether ``message`` names one of ``given`` — (flag or argument name, values) pairs —
    by its flag, its name (also with spaces) or one of its values (as typed or as a number)."""
    lowered = message.lower()
    numbers = [_as_float(m) for m in _NUMBER.findall(message)]
    for name, values in given:
        bare = name.lstrip("-")
        for form in {name, bare, bare.replace("-", "_"), bare.replace("_", " "),
                     bare.replace("-", " ")}:
            if re.search(rf"(?<![\w-]){re.escape(form.lower())}(?![\w-])", lowered):
                return True
        for v in values:
            text = str(v)
            if text.strip() and len(text.strip()) > 1 and text.lower() in lowered:
                return True
            f = v if isinstance(v, float) else _as_float(text)
            # small whole numbers (0, -1, 2 …) turn up in any message: not evidence
            if f is not None and not (math.isfinite(f) and f.is_integer() and abs(f) <= 10):
                for n in numbers:
                    if n is not None and (n == f or (math.isnan(n) and math.isnan(f))
                                          or math.isclose(n, f, rel_tol=1e-3)):
                        return True
    return False


def one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert "Traceback" not in err, err
    assert len(lines) == 1, f"not one line:\n{err}"
    return lines[0]


def check_finite_run(path):
    traj = jaxsph.read_trajectory(path)
    assert traj.n_frames >= 1, "no frames"
    for i in range(traj.n_frames):
        fr = traj.frame(i)
        for name in ("position", "velocity", "density", "pressure", "wheel_position"):
            if name in fr:
                assert np.isfinite(np.asarray(fr[name])).all(), f"frame {i}: {name} not finite"
    for k, v in (traj.summary or {}).items():
        if isinstance(v, float):
            assert math.isfinite(v), f"summary {k}={v}"


_COUNTER = itertools.count()


def cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with time_box(EXAMPLE_S), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@fuzz_settings(default=15)
@given(scene=SCENES, flags=FLAGS)
# The repros, always tried (first):
@example(scene="dambreak", flags=[(["--iterations", "100000000000"], "iterations", ["1e11"])])
@example(scene="dambreak", flags=[(["--viscosity", "-1e-3"], "viscosity", ["-1e-3"])])
@example(scene="dambreak", flags=[(["--rest-density", "1e20"], "rest_density", ["1e20"])])
@example(scene="dambreak", flags=[(["--stiffness", "0"], "stiffness", ["0"])])
@example(scene="dambreak", flags=[(["--stiffness", "inf"], "stiffness", ["inf"])])
@example(scene="dambreak", flags=[(["--gravity", "0"], "gravity", ["0"])])
@example(scene="dambreak", flags=[(["--dx", "5"], "dx", ["5"])])
@example(scene="dambreak", flags=[(["--width", "0.01"], "width", ["0.01"])])
@example(scene="dambreak", flags=[(["--viscosity", "1e6"], "viscosity", ["1e6"])])
@example(scene="waterwheel", flags=[(["--wheel-omega", "nan"], "wheel_omega", ["nan"])])
@example(scene="waterwheel", flags=[(["--paddle-length", "5"], "paddle_length", ["5"])])
@example(scene="waterwheel", flags=[(["--tank-length", "1.25"], "tank_length", ["1.25"])])
def test_run_flags_run_or_name_the_bad_value(workdir, scene, flags):
    out = workdir / f"r{next(_COUNTER)}.h5"
    argv = ["run", scene, "--dx", "0.1", "--t-end", "0.01", "--no-plot", "--quiet",
            "--out", str(out)]
    for tokens, _, _ in flags:
        argv += tokens
    given_ = [(name, values) for _, name, values in flags] + \
        [(tokens[0], values) for tokens, _, values in flags]
    rc, stdout, err = cli(argv)
    if rc == 0:
        assert "Traceback" not in err, err
        check_finite_run(out)
        return
    message = one_line(err)
    if rc == 1 and any(t[0] == "--no-check-dt" for t, _, _ in flags):
        return  # the user switched the time-step check off: a blow-up is reported, exit 1
    assert rc == 2, f"exit {rc}: {message}"
    assert names_one_of(message, given_), f"the message names none of {given_}: {message}"


# --------------------------------------------------------------------------- scene files
#: A cheap valid scene file: the mutations below make it odd (a BOM) or bad (stray keys).
SCENE_BASE = [("scene", [("builder", '"dambreak"'), ("dx", "0.2")]),
              ("column", [("width", "1.0"), ("height", "1.0")]),
              ("params", [("viscosity", "1e-6")]),
              ("output", [("t_end", "0.01"), ("plot", "false")])]
#: Key names nobody means: spaces, dots, unicode, empty, a newline, leading digits, case.
ODD_KEYS = ["wid th", "", " ", "a.b", "wídth", "a\nb", "1dx", "DX", "-", "ключ", "tab\tkey",
            "x" * 60, "dx ", "'q'"]


def _toml_key(key: str) -> str:
    bare = key and all(c.isascii() and (c.isalnum() or c in "_-") for c in key)
    return key if bare else json.dumps(key)  # a TOML basic string is a JSON string


def _misspell(key: str, how: int) -> str:
    if how == 0 and len(key) > 1:  # a letter dropped
        return key[:-1]
    if how == 1 and len(key) > 2:  # two letters swapped
        return key[0] + key[2] + key[1] + key[3:]
    if how == 2:  # a letter doubled
        return key + key[-1]
    return key.upper() if how == 3 else "x" + key


SCHEMA_KEYS = sorted({k.key for k in scenefile.KEYS} | {k.name for k in scenefile.KEYS})
TABLE_NAMES = [t for t, _ in SCENE_BASE]


@st.composite
def scene_mutation(draw):
    """(kind, table or None, key, value text): one thing wrong (or odd) with the file."""
    kind = draw(st.sampled_from(["bom", "above", "misspelt", "odd", "odd_above", "entry"]))
    value = draw(st.sampled_from(["1.0", '"wheel.stl"', "true", "[1.0, 2.0]", "-3"]))
    if kind == "bom":
        return kind, None, "", ""
    if kind == "above":  # a real key (or a schema name) above the first header
        return kind, None, draw(st.sampled_from(SCHEMA_KEYS)), value
    if kind == "odd_above":
        return kind, None, draw(st.sampled_from(ODD_KEYS)), value
    if kind == "entry":  # an [[obstacle]] entry with a stray key
        key = draw(st.sampled_from(ODD_KEYS + ["lowr", "uper", "Mesh", "scal"]))
        return kind, "obstacle", key, value
    table = draw(st.sampled_from(TABLE_NAMES))
    if kind == "odd":
        return kind, table, draw(st.sampled_from(ODD_KEYS)), value
    real = draw(st.sampled_from(sorted(scenefile.TABLES[table])))
    return kind, table, _misspell(real, draw(st.integers(0, 4))), value


def scene_text(mutations) -> bytes:
    """The base scene with ``mutations`` applied, as the bytes of a file."""
    above = [f"{_toml_key(k)} = {v}" for kind, _, k, v in mutations if kind.endswith("above")]
    lines = list(above)
    for table, items in SCENE_BASE:
        lines.append(f"[{table}]")
        taken = {k for k, _ in items}
        lines += [f"{k} = {v}" for k, v in items]
        lines += [f"{_toml_key(k)} = {v}" for kind, t, k, v in mutations
                  if t == table and kind in ("misspelt", "odd") and k not in taken]
    for kind, _, k, v in mutations:
        if kind == "entry":
            lines += ["[[obstacle]]", "lower = [0.5, 0.0]", "upper = [0.7, 0.3]",
                      f"{_toml_key(k)} = {v}"]
    data = ("\n".join(lines) + "\n").encode()
    return (b"\xef\xbb\xbf" + data) if any(m[0] == "bom" for m in mutations) else data


def names_the_key(message: str, key: str) -> bool:
    """``key`` in ``message``: quoted (repr or TOML) for any key, or bare as a word."""
    if repr(key) in message or _toml_key(key) in message and _toml_key(key) != key:
        return True
    return bool(key.strip()) and re.search(rf"(?<![\w-]){re.escape(key)}(?![\w-])",
                                           message) is not None


class _Built(Exception):
    """Raised in place of building the scene: the CLI loaded and checked it."""


@fuzz_settings(default=6)
@given(mutations=st.lists(scene_mutation(), min_size=1, max_size=3,
                          unique_by=lambda m: (m[0] == "bom", m[2])))
# The issues' repros, always tried (first):
@example(mutations=[("bom", None, "", "")])
@example(mutations=[("above", None, "mesh", '"wheel.stl"')])
@example(mutations=[("misspelt", "column", "widht", "1.0")])
@example(mutations=[("odd", "params", "a\nb", "1.0"), ("bom", None, "", "")])
def test_scene_files_load_or_name_the_bad_key(workdir, mutations):
    """``jaxsph run FILE.toml`` on a scene file with a BOM, keys above the first table,
    misspelt or odd keys: it loads (the run would start: building is stubbed out) or it
    exits 2 with one line naming a bad key. A BOM alone always loads."""
    path = workdir / f"s{next(_COUNTER)}.toml"
    path.write_bytes(scene_text(mutations))
    argv = ["run", str(path), "--no-plot", "--quiet", "--out", str(path.with_suffix(".h5"))]

    def build(self, force=False):
        raise _Built(self)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(scenefile.Scene, "build", build)
        try:
            rc, _, err = cli(argv)
        except _Built as built:
            scene = built.args[0]
            assert scene.builder == "dambreak" and scene.values["dx"] == 0.2
            return
    message = one_line(err)
    bad = [k for kind, _, k, _ in mutations if kind != "bom"]
    assert bad, f"a BOM alone must load: {message}"
    assert rc == 2, f"exit {rc}: {message}"
    assert any(names_the_key(message, k) for k in bad), \
        f"the message names none of {bad!r}: {message}"


# --------------------------------------------------------------------------- builders
BASE = {
    "dambreak": {"dx": 0.1},
    "hydrostatic_tank": {"dx": 0.1},
    "waterwheel": {"dx": 0.1},
    "custom": {"dx": 0.1, "tank_length": 2.0, "tank_height": 1.5,
               "fluid": [{"lower": [0.0, 0.0], "upper": [0.6, 1.0]}]},
}
BUILDER_SKIP = {"wheel_mesh"}  # a file path: the CLI fuzz covers it
NASTY = [0, 0.0, -0.0, -1, -1e-3, 1e30, -1e30, 1e-30, float("nan"), float("inf"),
         float("-inf"), None, "abc", "", [], [1.0], [1.0, 2.0, 3.0, 4.0],
         {"a": 1}, 10**11, 2.5, np.float32(np.nan), np.array([1.0, float("nan")])]


def builder_value(name):
    words = EXPENSIVE_WORDS.get(name, set())
    nasty = [v for v in NASTY if not (isinstance(v, (int, float)) and not isinstance(v, bool)
                                      and _fmt_word(v) in words)]
    if name in SAFE_RANGE:
        lo, hi = SAFE_RANGE[name]
        typical = st.floats(min_value=lo, max_value=hi, allow_nan=False)
    elif name in INT_RANGE:
        lo, hi = INT_RANGE[name]
        typical = st.integers(lo, hi) if name != "dim" else st.sampled_from([0, 1, 2, 4, 2.0])
    else:
        typical = st.floats(-1e6, 1e6, allow_nan=False)
    if name in ("obstacles", "fluid"):
        nasty = nasty + [[{"lower": [0.0, float("nan")], "upper": [0.5, 0.5]}],
                         [{"lower": [0.5, 0.5], "upper": [0.0, 0.0]}], [{"upper": [1, 1]}],
                         [{"lower": [0, 0], "upper": [0.5, 0.5], "junk": 1}], ["abc"]]
    if name in ("axle", "gravity", "wheel_mesh_translate"):
        typical = st.one_of(typical, st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=4))
    return st.one_of(st.sampled_from(nasty), typical)


def _fmt_word(v):
    return {1e30: "1e30", 1e-30: "1e-30", 10**11: "100000000000"}.get(v, "")


def kwargs_strategy(builder):
    names = [n for n in builder_arguments(builder) if n not in BUILDER_SKIP and n != "dim"]
    names = names + ["dim"]
    pairs = st.sampled_from(names).flatmap(lambda n: st.tuples(st.just(n), builder_value(n)))
    return st.lists(pairs, min_size=1, max_size=3, unique_by=lambda p: p[0]).map(dict)


BUILDS = st.sampled_from(list(BASE)).flatmap(lambda b: st.tuples(st.just(b), kwargs_strategy(b)))


@fuzz_settings(default=30)
@given(build=BUILDS)
@example(build=("dambreak", {"gravity": 0.0}))
@example(build=("dambreak", {"support_radius": 0.05}))
@example(build=("hydrostatic_tank", {"fill": 0}))
@example(build=("hydrostatic_tank", {"fill": -1}))
@example(build=("dambreak", {"width": float("nan")}))
@example(build=("dambreak", {"dtype": jax.numpy.int32}))
@example(build=("dambreak", {"v_ref": float("nan")}))
@example(build=("waterwheel", {"wheel_inertia": ""}))  # found by the fuzzer (seed 11)
def test_builders_build_finite_cases_or_name_the_argument(build):
    builder, kwargs = build
    args = {**BASE[builder], **kwargs}
    with time_box(EXAMPLE_S):
        try:
            case = getattr(jaxsph, builder)(**args)
        except (ValueError, TypeError) as e:
            message = str(e)
            assert "\n" not in message.strip(), f"not one line: {message}"
            given_ = [(k, [v] if not isinstance(v, (list, tuple)) else list(v))
                      for k, v in kwargs.items()]
            assert names_one_of(message, given_), \
                f"{builder}({kwargs}): the message names none of them: {message}"
            return
    assert isinstance(case, jaxsph.Case)
    for leaf in jax.tree_util.tree_leaves(case.state):
        a = np.asarray(leaf)
        if a.dtype.kind == "f":
            assert np.isfinite(a).all(), f"{builder}({kwargs}): non-finite initial state"
    assert np.asarray(case.state.fluid.x).dtype.kind == "f", "positions are not floats"
    for leaf in jax.tree_util.tree_leaves(case.params):
        assert np.isfinite(np.asarray(leaf)).all(), f"{builder}({kwargs}): non-finite params"
    c = case.config
    assert math.isfinite(c.dt) and c.dt > 0, f"dt={c.dt}"
    assert case.n_fluid > 0


# --------------------------------------------------------------------------- dtype mixes
#: Params, state: "float32"/"float64" (every float leaf cast), "mixed" (params: viscosity
#: of the other dtype), "weak" (params: Python floats), None (state: the case's own).
DTYPE_MIX = st.tuples(st.sampled_from(["float32", "float64"]),
                      st.sampled_from(["float32", "float64", "mixed", "weak"]),
                      st.sampled_from([None, "float32", "float64"]),
                      st.sampled_from(["rollout", "ensemble", "simulate"]))
_DTYPE_CASES = {}


def _cast_floats(tree, dtype):
    return jax.tree_util.tree_map(
        lambda a: a.astype(dtype) if jax.numpy.issubdtype(a.dtype, jax.numpy.floating) else a,
        tree)


@fuzz_settings(default=12)
@given(mix=DTYPE_MIX)
@example(mix=("float32", "float64", None, "rollout"))  # the rollout(c32, c64.params, 2)
@example(mix=("float32", "weak", None, "rollout"))
@example(mix=("float64", "float64", "float32", "simulate"))
def test_dtype_mixes_run_or_name_both_dtypes(mix):
    """A case, params and state of float32/float64 mixed, through rollout, ensemble and
    simulate: a run of the case's dtype, or a one-line ValueError/TypeError naming both."""
    import dataclasses

    case_dtype, params_dtype, state_dtype, driver = mix
    if case_dtype not in _DTYPE_CASES:
        _DTYPE_CASES[case_dtype] = jaxsph.dambreak(dim=2, dx=0.2, dtype=case_dtype)
    case = _DTYPE_CASES[case_dtype]
    other = "float64" if case_dtype == "float32" else "float32"
    if params_dtype == "weak":
        params = dataclasses.replace(case.params, **{
            f.name: float(getattr(case.params, f.name)) for f in dataclasses.fields(case.params)
            if f.name != "gravity" and getattr(case.params, f.name) is not None})
    elif params_dtype == "mixed":
        params = dataclasses.replace(case.params, viscosity=case.params.viscosity.astype(other))
    else:
        params = _cast_floats(case.params, params_dtype)
    state = None if state_dtype is None else _cast_floats(case.state, state_dtype)
    with time_box(EXAMPLE_S):
        try:
            if driver == "rollout":
                final, obs = jaxsph.rollout(case, params, 1, state=state, checkpoint=False)
                ke = np.asarray(obs.kinetic_energy)
            elif driver == "ensemble":
                final, obs = jaxsph.ensemble(case, jaxsph.stack_params([params, params]), 1,
                                             state=state)
                ke = np.asarray(obs.kinetic_energy)
            else:
                res = jaxsph.simulate(case, t_end=case.config.dt, params=params, state=state,
                                      progress=False)
                final, ke = res.state, res.observables["kinetic_energy"]
        except (ValueError, TypeError) as e:
            message = one_line(str(e))
            assert "float32" in message and "float64" in message, f"{mix}: {message}"
            return
    assert np.isfinite(ke).all() and ke.size, f"{mix}: kinetic energy {ke}"
    assert final.fluid.x.dtype == case.state.fluid.x.dtype, f"{mix}: {final.fluid.x.dtype}"
