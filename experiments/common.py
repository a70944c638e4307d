"""What the experiments share: timing a jitted call, and writing a results table for the
documentation.

* ``timed``: a jitted call's wall time, after a warm-up call that compiles it, over several
  repeats (the machines are shared and noisy: report medians).
* ``write_result``: an experiment writes its table to ``docs/results/<name>.md`` with the
  command that made it, and the pages include that file (``--8<-- "results/<name>.md"``),
  so no number in the docs is copied by hand from a run.

The experiments are scripts (``python experiments/NAME.py``): Python puts their folder on
the path, so ``from common import ...`` finds this module beside them.
"""
from __future__ import annotations

import datetime
import shlex
import statistics
import sys
import time
from pathlib import Path

import jax

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"


def this_command() -> str:
    """The command line that runs this experiment, as a reader would type it."""
    script = f"experiments/{Path(sys.argv[0]).name}"
    return " ".join(["python", script, *(shlex.quote(a) for a in sys.argv[1:])])


def write_result(name: str, table: str, *, command: str | None = None) -> Path:
    """Write the markdown ``table`` to docs/results/<name>.md, followed by a line naming
    ``command`` (default: this process's own command line) and today's date; returns the
    path. Pages include it; rerunning the experiment updates every page that shows it."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.md"
    stamp = datetime.date.today().isoformat()
    path.write_text(f"{table.rstrip()}\n\n*Written by `{command or this_command()}` on "
                    f"{stamp}.*\n", encoding="utf-8")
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
