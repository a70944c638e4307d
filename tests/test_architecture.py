"""The import graph, read from the source with ``ast`` (nothing is imported).

(a) Layers, lowest first: ``errors``/``version``/``filesafety`` ← ``core`` ← ``neighbours`` ← ``scenes`` ← ``io``
    ← ``run`` ← ``viz`` ← ``cli`` and ``jaxsph/__init__.py``. A module imports only from its own
    layer or lower ones: every ``import`` counts, inside functions and ``if TYPE_CHECKING:`` too.
(b) Heavy or optional third-party packages stay out of the low layers (direct imports; the
    layer rule keeps them out indirectly).
(c) Code outside the package (tests/, experiments/, the notebooks' code cells) uses only public
    names of jaxsph modules: no ``from jaxsph.m import _x``, no ``m._x`` on a jaxsph module.
(d) No import cycle between modules, inside a layer too (``from .x import y`` is an edge to
    module x; ``from . import x`` to x when x is a module): each module can be read, and
    imported, after the ones it uses.

Each violation is reported as ``file:line: the import``.
"""
from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "jaxsph"

#: Layer of each top-level name in jaxsph (``jaxsph/__init__.py`` itself: the top).
LAYERS = {"errors": 0, "version": 0, "filesafety": 0, "core": 1, "neighbours": 2, "scenes": 3, "io": 4, "run": 5,
          "viz": 6, "cli": 7}
TOP = 7
LAYER_NAMES = {0: "errors/version/filesafety", 1: "core", 2: "neighbours", 3: "scenes", 4: "io", 5: "run",
               6: "viz", 7: "cli/jaxsph"}
_CORE_LIMITS = {"h5py", "matplotlib", "scipy", "jax_md", "trimesh", "tqdm", "optax"}
#: Third-party packages a layer must not import itself.
FORBIDDEN = {0: _CORE_LIMITS, 1: _CORE_LIMITS, 2: {"h5py", "matplotlib"}, 3: {"matplotlib"},
             4: {"matplotlib"}, 5: {"matplotlib"}}
#: Modules allowed a package their layer bans: file safety reads HDF5 below every layer.
ALLOWED = {"jaxsph.filesafety": {"h5py"}}


# ----------------------------------------------------------------------------- reading imports
def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def imports(tree: ast.AST, name: str, package: bool):
    """``(line, module, names, text)`` for every import in ``tree`` (relative ones resolved).

    ``module`` is the absolute module imported from, ``names`` the names imported from it
    (``None`` for ``import a.b``). ``importlib.import_module("x")`` with a literal counts too.
    """
    here = name.split(".") if package else name.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, None, f"import {alias.name}"
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - (node.level - 1)] if node.level - 1 <= len(here) else []
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names = [alias.name for alias in node.names]
            yield node.lineno, module, names, \
                f"from {'.' * node.level}{node.module or ''} import {', '.join(names)}"
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name)
                       and node.func.id in ("import_module", "__import__")))):
            yield node.lineno, node.args[0].value, None, ast.unparse(node)


def layer_of(module: str):
    """The layer of a jaxsph module (``None``: not jaxsph; ``-1``: not in any layer)."""
    parts = module.split(".")
    if parts[0] != "jaxsph":
        return None
    if len(parts) == 1:
        return TOP
    return LAYERS.get(parts[1], -1)


def targets(module: str, names):
    """The jaxsph modules an import reaches: ``from jaxsph import core`` reaches jaxsph.core."""
    if module == "jaxsph" and names:
        return [f"jaxsph.{n}" if n in LAYERS else "jaxsph" for n in names]
    return [module]


def package_files():
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def rel(path: Path) -> str:
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def layer_violations(files, root: Path = ROOT):
    found = []
    for path in files:
        name = module_name(path, root)
        own = layer_of(name)
        if own == -1:
            found.append(f"{rel(path)}:1: {name} is in no layer (add it to LAYERS)")
            continue
        for line, module, names, text in imports(ast.parse(path.read_text()), name,
                                                 is_package(path)):
            for target in targets(module, names):
                layer = layer_of(target)
                if layer is None:
                    continue
                if layer == -1:
                    found.append(f"{rel(path)}:{line}: {text}  ({target} is in no layer)")
                elif layer > own:
                    found.append(f"{rel(path)}:{line}: {text}  ({LAYER_NAMES[own]} imports "
                                 f"{LAYER_NAMES[layer]}: {target})")
    return sorted(found, key=_line)


def third_party_violations(files, root: Path = ROOT):
    found = []
    for path in files:
        name = module_name(path, root)
        banned = FORBIDDEN.get(layer_of(name), set()) - ALLOWED.get(name, set())
        for line, module, _, text in imports(ast.parse(path.read_text()), name,
                                             is_package(path)):
            top = module.split(".")[0]
            if top in banned:
                found.append(f"{rel(path)}:{line}: {text}  ({LAYER_NAMES[layer_of(name)]} must "
                             f"not import {top})")
    return sorted(found, key=_line)


# ----------------------------------------------------------------------------- private names
def private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def is_module(dotted: str, package_root: Path = ROOT) -> bool:
    path = package_root.joinpath(*dotted.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


_DOTTED = re.compile(r"^jaxsph(\.[A-Za-z_]\w*)+$")


def private_uses(source: str, where: str, package_root: Path = ROOT):
    """Uses of private names of jaxsph modules in one file's (or cell's) source."""
    tree = ast.parse(source)
    found = []
    bound = {}  # local name -> the jaxsph module it is bound to
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] != "jaxsph":
                    continue
                if any(private(p) for p in parts):
                    found.append(f"{where}:{node.lineno}: import {alias.name}")
                if alias.asname:
                    bound[alias.asname] = alias.name
                else:
                    bound[parts[0]] = parts[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                and node.module.split(".")[0] == "jaxsph":
            bad = [a.name for a in node.names if private(a.name)]
            if any(private(p) for p in node.module.split(".")) or bad:
                found.append(f"{where}:{node.lineno}: from {node.module} import "
                             f"{', '.join(a.name for a in node.names)}")
            for alias in node.names:
                if is_module(f"{node.module}.{alias.name}", package_root):
                    bound[alias.asname or alias.name] = f"{node.module}.{alias.name}"

    def module_of(expr):
        """The jaxsph module ``expr`` (a name or an attribute chain) stands for, if any."""
        if isinstance(expr, ast.Name):
            return bound.get(expr.id)
        if isinstance(expr, ast.Attribute):
            base = module_of(expr.value)
            if base and is_module(f"{base}.{expr.attr}", package_root):
                return f"{base}.{expr.attr}"
        return None

    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and private(node.attr):
            base = module_of(node.value)
            if base:
                found.append(f"{where}:{node.lineno}: {ast.unparse(node)}  ({base}.{node.attr})")
        elif isinstance(node, ast.Call):  # setattr(module, "_x", …), monkeypatch.setattr(…)
            func = node.func
            fname = func.id if isinstance(func, ast.Name) else \
                func.attr if isinstance(func, ast.Attribute) else None
            if fname in ("getattr", "setattr", "hasattr", "delattr") and len(node.args) >= 2 \
                    and isinstance(node.args[1], ast.Constant) \
                    and isinstance(node.args[1].value, str) and private(node.args[1].value):
                base = module_of(node.args[0])
                if base:
                    found.append(f"{where}:{node.lineno}: {ast.unparse(node)}")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and _DOTTED.match(node.value) \
                and any(private(p) for p in node.value.split(".")):  # mock.patch("jaxsph.m._x")
            found.append(f"{where}:{node.lineno}: {node.value!r}")
    return sorted(found, key=_line)


def _line(violation: str):
    """Sort key: ``file:line: …`` by file, then line number."""
    where, line, _ = re.match(r"(.*?):(\d+): (.*)", violation, re.S).groups()
    return where, int(line)


def notebook_cells(path: Path):
    """``(cell number, source)`` of each code cell; IPython magics and shell lines blanked."""
    cells = json.loads(path.read_text())["cells"]
    for k, cell in enumerate(cells, 1):
        if cell.get("cell_type") != "code":
            continue
        source = cell["source"] if isinstance(cell["source"], str) else "".join(cell["source"])
        lines = ["" if line.lstrip().startswith(("%", "!")) else line
                 for line in source.splitlines()]
        yield k, "\n".join(lines)


def outside_files():
    files = [p for folder in ("tests", "experiments") for p in sorted((ROOT / folder).rglob("*.py"))
             if "__pycache__" not in p.parts]
    return files + sorted((ROOT / "notebooks").glob("*.ipynb"))


def private_violations(files, package_root: Path = ROOT):
    found = []
    for path in files:
        if path.suffix == ".ipynb":
            for k, source in notebook_cells(path):
                found += private_uses(source, f"{rel(path)}:cell {k}", package_root)
        else:
            found += private_uses(path.read_text(), rel(path), package_root)
    return found


def import_graph(files, root: Path = ROOT) -> dict:
    """jaxsph module → the jaxsph modules it imports (every import, as in (a))."""
    graph = {}
    for path in files:
        name = module_name(path, root)
        edges = set()
        for _, module, names, _ in imports(ast.parse(path.read_text()), name, is_package(path)):
            if module.split(".")[0] != "jaxsph":
                continue
            subs = [f"{module}.{n}" for n in (names or ()) if is_module(f"{module}.{n}", root)]
            edges.update(t for t in (subs or [module]) if t != name)
        graph[name] = edges
    return graph


def import_cycles(graph: dict) -> list:
    """The strongly connected sets of more than one module (Tarjan), each sorted."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                on.discard(w)
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                found.append(sorted(part))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def report(violations, what):
    return f"{len(violations)} {what}:\n" + "\n".join(violations)


# ----------------------------------------------------------------------------- the checks
def test_every_module_is_in_a_layer():
    files = package_files()
    layers = {layer_of(module_name(p)) for p in files}
    assert set(LAYER_NAMES) <= layers and -1 not in layers, \
        [module_name(p) for p in files if layer_of(module_name(p)) == -1]


def test_layer_order():
    violations = layer_violations(package_files())
    assert not violations, report(violations, "imports from a higher layer")


def test_third_party_limits():
    violations = third_party_violations(package_files())
    assert not violations, report(violations, "imports of third-party packages a layer must "
                                              "not use")


def test_no_private_names_outside_the_package():
    violations = private_violations(outside_files())
    assert not violations, report(violations, "uses of private jaxsph names outside the package")


def test_no_import_cycle():
    cycles = import_cycles(import_graph(package_files()))
    assert not cycles, "modules importing each other (in a circle): " + "; ".join(
        " ↔ ".join(c) for c in cycles)


# ----------------------------------------------------------------------------- the checker itself
def test_the_checks_find_violations(tmp_path):
    """A made-up package: each kind of violation is found, with its file and line."""
    pkg = tmp_path / "jaxsph"
    for sub in ("core", "run", "viz"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("from .viz import plots\n")
    (pkg / "errors.py").write_text("class Bad(Exception):\n    pass\n")
    (pkg / "core" / "step.py").write_text(
        "from ..errors import Bad\nfrom . import kernels\n\n\ndef f():\n"
        "    from ..run import fit\n    import scipy.spatial\n    from jaxsph import Config\n")
    (pkg / "core" / "kernels.py").write_text("import jax\nfrom .step import f as _f\n")
    (pkg / "run" / "fit.py").write_text("from ..core import step\nimport matplotlib.pyplot\n"
                                        "from .. import viz\n")
    (pkg / "viz" / "plots.py").write_text("import matplotlib\nfrom ..run.fit import step\n")
    (pkg / "misc.py").write_text("")
    files = sorted(pkg.rglob("*.py"))
    layers = layer_violations(files, tmp_path)
    assert [v.split("  ")[0] for v in layers] == [
        f"{tmp_path}/jaxsph/core/step.py:6: from ..run import fit",
        f"{tmp_path}/jaxsph/core/step.py:8: from jaxsph import Config",
        f"{tmp_path}/jaxsph/misc.py:1: jaxsph.misc is in no layer (add it to LAYERS)",
        f"{tmp_path}/jaxsph/run/fit.py:3: from .. import viz"], layers
    assert "core imports run: jaxsph.run" in layers[0]
    third = third_party_violations(files, tmp_path)
    assert [v.split("  ")[0] for v in third] == [
        f"{tmp_path}/jaxsph/core/step.py:7: import scipy.spatial",
        f"{tmp_path}/jaxsph/run/fit.py:2: import matplotlib.pyplot"], third

    test = tmp_path / "tests" / "test_x.py"
    test.parent.mkdir()
    test.write_text(
        "import jaxsph\nimport jaxsph.core.step as S\nfrom jaxsph.core import kernels\n"
        "from jaxsph.core.step import f, _g\n\n\ndef test(monkeypatch):\n"
        "    jaxsph.core.step._h()\n    S._k\n    kernels._f(1)._cache_size()\n"
        "    monkeypatch.setattr(kernels, '_f', None)\n    monkeypatch.setattr('jaxsph.core._m', 1)\n"
        "    jaxsph.__version__, kernels.f._private, f._also_fine, S.__name__\n")
    notebook = tmp_path / "nb.ipynb"
    notebook.write_text(json.dumps({"cells": [
        {"cell_type": "markdown", "source": ["from jaxsph.core.step import _g"]},
        {"cell_type": "code", "source": ["%matplotlib inline\n", "import jaxsph.core.step\n",
                                         "jaxsph.core.step." + "_g"]}]}))
    found = private_violations([test, notebook], tmp_path)
    assert [v.split("  ")[0] for v in found] == [
        f"{tmp_path}/tests/test_x.py:4: from jaxsph.core.step import f, _g",
        f"{tmp_path}/tests/test_x.py:8: jaxsph.core.step._h",
        f"{tmp_path}/tests/test_x.py:9: S._k",
        f"{tmp_path}/tests/test_x.py:10: kernels._f",
        f"{tmp_path}/tests/test_x.py:11: monkeypatch.setattr(kernels, '_f', None)",
        f"{tmp_path}/tests/test_x.py:12: 'jaxsph.core._m'",
        f"{tmp_path}/nb.ipynb:cell 2:3: jaxsph.core.step._g"], found


def test_the_cycle_check_finds_a_circle_through_a_late_import(tmp_path):
    """builders → cavity → builders (cavity imports builders' helpers, builders imports
    cavity's builder back at its end) is found; the same modules with the helpers in a
    module of their own are not."""
    pkg = tmp_path / "jaxsph" / "scenes"
    pkg.mkdir(parents=True)
    (pkg.parent / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "builders.py").write_text("def _check():\n    pass\n\n\nfrom .cavity import cav\n")
    (pkg / "cavity.py").write_text("from .builders import _check\n\n\ndef cav():\n    pass\n")
    files = sorted((tmp_path / "jaxsph").rglob("*.py"))
    assert import_cycles(import_graph(files, tmp_path)) == [
        ["jaxsph.scenes.builders", "jaxsph.scenes.cavity"]]
    (pkg / "checks.py").write_text("def check():\n    pass\n")
    (pkg / "builders.py").write_text("from . import checks\n")
    (pkg / "cavity.py").write_text("from .checks import check\n")
    (pkg / "registry.py").write_text("from .builders import x\nfrom . import cavity\n")
    files = sorted((tmp_path / "jaxsph").rglob("*.py"))
    assert import_cycles(import_graph(files, tmp_path)) == []


@pytest.mark.parametrize("name, package, source, expect", [
    ("jaxsph.core.step", False, "from . import kernels", "jaxsph.core"),
    ("jaxsph.core.step", False, "from .. import errors", "jaxsph"),
    ("jaxsph.core", True, "from .step import f", "jaxsph.core.step"),
    ("jaxsph.viz.blender", False, "from ..run.analysis import x", "jaxsph.run.analysis"),
    ("jaxsph", True, "from .cli import main", "jaxsph.cli"),
])
def test_relative_imports_resolve(name, package, source, expect):
    [(_, module, _, _)] = imports(ast.parse(source), name, package)
    assert module == expect


def test_the_public_api_has_two_levels():
    """``jaxsph.*`` holds the names a notebook needs; the second level (solvers, kernels,
    state parts, time-step limits) lives in its modules, and ``jaxsph.X`` still finds each
    with a DeprecationWarning naming the module."""
    import importlib
    import warnings

    import jaxsph

    assert all(hasattr(jaxsph, n) for n in jaxsph.__all__)
    assert not set(jaxsph.SECOND_LEVEL) & set(jaxsph.__all__)
    for name, module in jaxsph.SECOND_LEVEL.items():
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            found = getattr(jaxsph, name)
        assert found is getattr(importlib.import_module(module), name)
        assert [w.category for w in caught] == [DeprecationWarning], name
        assert f"{module}.{name}" in str(caught[0].message)
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        jaxsph.nonsense  # noqa: B018
