"""What the experiments share: timing a jitted call, and writing a results table for the
documentation.

* ``timed``: a jitted call's wall time, after a warm-up call that compiles it, over several
  repeats (the machines are shared and noisy: report medians).
* ``write_result``: an experiment writes its table to ``docs/results/<name>.md`` with the
  command that made it, and the pages include that file (``--8<-- "results/<name>.md"``),
  so no number in the docs is copied by hand from a run. With ``row=True`` the file holds
  only table rows, for a table whose header is on the page (validation.md's benchmarks:
  one ``--8<--`` line per row file, directly under the header); such a row names its
  command and date in a cell of its own (``stamp()``).

The experiments are scripts (``python experiments/NAME.py``): Python puts their folder on
the path, so ``from common import ...`` finds this module beside them. ``JAXSPH_RESULTS``
(a folder) redirects the tables, e.g. for a quick trial run that must not replace the
docs' files.
"""
from __future__ import annotations

import datetime
import os
import shlex
import statistics
import sys
import time
from pathlib import Path

import jax

RESULTS = Path(os.environ.get("JAXSPH_RESULTS")
               or Path(__file__).resolve().parents[1] / "docs" / "results")


def this_command() -> str:
    """The command line that runs this experiment, as a reader would type it."""
    script = f"experiments/{Path(sys.argv[0]).name}"
    return " ".join(["python", script, *(shlex.quote(a) for a in sys.argv[1:])])


def stamp(command: str | None = None) -> str:
    """``command`` (default: this process's own) as inline code and today's date, for a
    table cell: "`python experiments/x.py` (2026-12-21)"."""
    return f"`{command or this_command()}` ({datetime.date.today().isoformat()})"


def write_result(name: str, table: str, *, command: str | None = None,
                 row: bool = False) -> Path:
    """Write the markdown ``table`` to docs/results/<name>.md, followed by a line naming
    ``command`` (default: this process's own command line) and today's date; returns the
    path. Pages include it; rerunning the experiment updates every page that shows it.

    ``row=True``: ``table`` is one or more rows of a table whose header the page holds, and
    the file holds those rows alone: no stamp line and no final newline (snippets turns a
    file's last newline into a blank line, which would end the table); put ``stamp()``
    into one of the row's cells instead."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.md"
    if row:
        lines = table.strip().splitlines()
        if not lines or not all(ln.startswith("|") for ln in lines):
            raise ValueError(f"{name}: row=True takes table rows only, each '| … |'")
        path.write_text("\n".join(lines), encoding="utf-8")
        return path
    path.write_text(f"{table.rstrip()}\n\n*Written by `{command or this_command()}` on "
                    f"{datetime.date.today().isoformat()}.*\n", encoding="utf-8")
    return path


def timed(fn, *args, repeats: int = 5):
    """(median s, fastest s) of ``repeats`` calls of ``fn(*args)`` after one warm-up call,
    each waited for with ``jax.block_until_ready``."""
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)
