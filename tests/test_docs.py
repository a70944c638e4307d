"""The documentation: the site builds with warnings as errors (the tutorials executed), every
Python and shell code block in README.md and docs/ runs, every TOML block is a scene file
that parses, and the README stays a front door.

Each page's blocks run in order in a fresh empty folder, the Python ones in one namespace
(a later block may use an earlier one's names), the shell ones command by command (a
``jaxsph`` line through ``jaxsph.cli.main`` in this process, any other with ``bash -euo
pipefail`` and this environment's ``jaxsph`` first on PATH). A block that cannot run here
is preceded by ``<!-- skip: next "the reason" -->`` (Sybil's skip directive; a reason is
required); a block too slow for CI at the size a reader should use is preceded by
``<!-- ci-size: "members=32" -> "members=4" -->``: CI runs it with those replacements (the
page shows the real call, the test says what it shrank).
"""
import os
import re
import shutil
import subprocess
import sys
import unittest
from pathlib import Path

import jax
import pytest
from sybil import Sybil
from sybil.parsers.markdown import CodeBlockParser, PythonCodeBlockParser, SkipParser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))
RUN_LANGUAGES = ("python", "bash", "sh", "shell", "console")
FENCE = re.compile(r"^ {0,3}```(\S*)", re.M)
CI_SIZE = re.compile(r"<!-- ci-size: (.*?) -->\n(```\w*\n.*?^```)", re.S | re.M)
PAIR = re.compile(r'"([^"]*)" -> "([^"]*)"')


def ci_sized(text: str) -> str:
    """The page with each ``ci-size`` directive's replacements made in the block after it
    (line count unchanged, so failures point at the page's own lines)."""
    def shrink(match):
        block = match.group(2)
        pairs = PAIR.findall(match.group(1))
        assert pairs, f"ci-size without replacements: {match.group(0)[:80]!r}"
        for old, new in pairs:
            assert old in block, f"ci-size: {old!r} is not in the block it precedes"
            block = block.replace(old, new)
        return match.group(0).replace(match.group(2), block)
    return CI_SIZE.sub(shrink, text)


#: What makes a line more than one command with its arguments (and at most ``> file``).
SHELL_SYNTAX = re.compile(r"[|&;<`$(){}]|>>|\d>")


def _commands(block: str) -> list[str]:
    """The block's commands, one per entry: comments dropped, ``\\`` continuations joined."""
    text = re.sub(r"\\\n", " ", block)
    lines = (re.sub(r"(^|\s)#.*", "", line).strip() for line in text.splitlines())
    return [line for line in lines if line]


def _in_process_argv(line: str):
    """(argv, file its stdout goes to or None) of a line ``_jaxsph_in_process`` can run:
    ``jaxsph`` and its arguments, at most a final ``> file``; None for any other line."""
    import shlex

    if SHELL_SYNTAX.search(line):
        return None
    argv = shlex.split(line)
    if not argv or argv[0] != "jaxsph":
        return None
    if argv.count(">") == 1 and argv[-2] == ">" and ">" not in argv[-1]:
        return argv[:-2], argv[-1]
    return (argv, None) if not any(">" in a for a in argv) else None


def _jaxsph_in_process(line: str, folder: Path):
    """Run one ``jaxsph …`` line (``> file`` allowed) through ``jaxsph.cli.main``, the
    function the ``jaxsph`` script calls, in ``folder``: (exit code, stdout, stderr).

    In this process, not a new one: the runs of a page share this worker's compiled
    programs instead of each paying ~2 s of imports and their compiles again. The
    process-wide state a command may change is put back (the working folder, x64)."""
    import contextlib
    import io

    from jaxsph.cli import main

    argv, out_file = _in_process_argv(line)
    out, err = io.StringIO(), io.StringIO()
    x64, cwd = jax.config.jax_enable_x64, os.getcwd()
    os.chdir(folder)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv[1:])
            except SystemExit as stop:  # argparse: --help, a bad flag
                code = stop.code if isinstance(stop.code, int) else 2
        if out_file is not None:
            Path(out_file).write_text(out.getvalue())
    finally:
        os.chdir(cwd)
        jax.config.update("jax_enable_x64", x64)
    return code or 0, out.getvalue(), err.getvalue()


def _shell(example):
    """Sybil evaluator: one shell block, in the page's folder; a failure message or None.

    Its commands run one by one, in order: a plain ``jaxsph …`` line in this process
    (``_jaxsph_in_process``), any other line with ``bash -euo pipefail`` and this
    environment's ``jaxsph`` first on PATH."""
    folder = example.namespace["folder"]
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
               MPLBACKEND="Agg")
    for line in _commands(example.parsed):
        if _in_process_argv(line) is not None:
            code, out, err = _jaxsph_in_process(line, folder)
        else:
            done = subprocess.run(["bash", "-euo", "pipefail", "-c", line], cwd=folder,
                                  env=env, capture_output=True, text=True, timeout=900)
            code, out, err = done.returncode, done.stdout, done.stderr
        if code:
            return f"{line}\nexit {code}\n--- stdout\n{out[-3000:]}\n--- stderr\n{err[-3000:]}"
    return None


def _scene_file(example):
    """Sybil evaluator: a TOML block is a scene file: it must parse as one (keys, tables,
    values and any ``extends`` checked as ``jaxsph run`` would)."""
    from jaxsph.scenes.scenefile import parse_scene

    parse_scene(example.parsed, f"{example.path} line {example.line}",
                base=example.namespace["folder"])


SYBIL = Sybil(parsers=[PythonCodeBlockParser(), CodeBlockParser("bash", _shell),
                       CodeBlockParser("sh", _shell), CodeBlockParser("toml", _scene_file),
                       SkipParser()])


def _name(path: Path) -> str:
    return str(path.relative_to(ROOT))


@pytest.mark.parametrize("page", PAGES, ids=_name)
def test_every_code_block_runs(page, tmp_path, monkeypatch):
    text = page.read_text()
    for fence in FENCE.findall(text)[::2]:  # opening fences (each block has two)
        assert fence, f"{_name(page)}: a code block without a language (```python, ```bash, " \
                      "```text, ```toml …)"
        assert fence not in ("shell", "console"), f"{_name(page)}: write ```bash, not ```{fence}"
    bare_skips = re.findall(r"<!-- skip: (?:next|start) -->", text)
    assert not bare_skips, f"{_name(page)}: every skip needs a reason: <!-- skip: next \"why\" -->"

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    x64 = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", False)  # as a user's session starts (conftest sets it)
    sized = tmp_path / ".page" / page.name
    sized.parent.mkdir()
    sized.write_text(ci_sized(text))
    document = SYBIL.parse(sized)
    document.namespace["folder"] = tmp_path
    ran, skipped = 0, []
    try:
        for example in document:
            try:
                example.evaluate()
            except unittest.SkipTest as why:
                skipped.append(f"line {example.line}: {why}")
            else:
                ran += example.region.evaluator is not SYBIL.parsers[-1].skipper
    finally:
        jax.config.update("jax_enable_x64", x64)
        import matplotlib.pyplot as plt
        plt.close("all")
    if skipped:
        print(f"{_name(page)}: {ran} blocks ran, skipped: " + "; ".join(skipped))


def test_docs_build_strictly_with_the_tutorials_executed(tmp_path):
    """``mkdocs build --strict`` on a copy (the notebooks write their files next to
    themselves): any warning — a broken link, a docstring that does not parse, a notebook
    cell that raises — fails it."""
    pytest.importorskip("mkdocs")
    site = tmp_path / "src"
    site.mkdir()
    shutil.copy(ROOT / "mkdocs.yml", site)
    shutil.copytree(ROOT / "docs", site / "docs", symlinks=False)
    (site / "jaxsph").symlink_to(ROOT / "jaxsph")  # mkdocstrings reads the source next to it
    env = dict(os.environ, JAXSPH_DOCS_EXECUTE="true", NO_MKDOCS_2_WARNING="1",
               MPLBACKEND="Agg")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d",
                           str(tmp_path / "site")], cwd=site, env=env, capture_output=True,
                          text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-6000:]
    for page in ("index.html", "reference/cli/index.html", "reference/scene-keys/index.html",
                 "reference/api/index.html", "tutorials/waterwheel/index.html"):
        assert (tmp_path / "site" / page).stat().st_size > 2000, page
    cli = (tmp_path / "site" / "reference/cli/index.html").read_text()
    assert "--tank-length" in cli and "jaxsph export" in cli  # generated, not empty


def test_readme_is_a_front_door():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines; the manual is docs/"
