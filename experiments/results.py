"""Results tables for the documentation: an experiment writes its table to
``docs/results/<name>.md`` with the command that made it, and the pages include that file
(``--8<-- "results/<name>.md"``), so no number in the docs is copied by hand from a run."""
from __future__ import annotations

import datetime
import shlex
import sys
from pathlib import Path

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
