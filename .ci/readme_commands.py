"""The README's Quick start, read at run time so that CI types what a newcomer types.

    python3 .ci/readme_commands.py main    the first command (install and run the main job)
    python3 .ci/readme_commands.py test    the second command (install and run the tests)
    python3 .ci/readme_commands.py files   the files the Quick start says the main job leaves
    python3 .ci/readme_commands.py trajectory   the first of them that is a trajectory (.h5)

The Quick start section must hold exactly two ```bash blocks of one command each, and name
the main job's outputs as `runs/...` in its text; anything else is an error, so a README
edit that breaks the promise breaks CI instead of drifting away from it.
"""
import re
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def quick_start(text: str) -> str:
    m = re.search(r"^## Quick start\n(.*?)(?=^## )", text, re.S | re.M)
    if not m:
        sys.exit("README.md has no '## Quick start' section")
    return m.group(1)


def commands(section: str) -> list[str]:
    blocks = re.findall(r"^```bash\n(.*?)^```", section, re.S | re.M)
    cmds = [" ".join(b.split()) for b in blocks]
    if len(cmds) != 2 or any(not c for c in cmds):
        sys.exit(f"README.md's Quick start must hold exactly two bash commands, found {cmds}")
    return cmds


def outputs(section: str) -> list[str]:
    before = section.split("```bash")[0]
    files = list(dict.fromkeys(re.findall(r"`(runs/[^`\s]+)`", before)))
    if not files:
        sys.exit("README.md's Quick start names no `runs/...` output of the main command")
    return files


if __name__ == "__main__":
    section = quick_start(README.read_text())
    what = sys.argv[1] if len(sys.argv) > 1 else ""
    if what == "main":
        print(commands(section)[0])
    elif what == "test":
        print(commands(section)[1])
    elif what == "files":
        print("\n".join(outputs(section)))
    elif what == "trajectory":
        h5 = [f for f in outputs(section) if f.endswith(".h5")]
        if not h5:
            sys.exit("README.md's Quick start names no `runs/....h5` trajectory")
        print(h5[0])
    else:
        sys.exit("usage: readme_commands.py main|test|files|trajectory")
