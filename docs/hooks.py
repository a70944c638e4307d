"""MkDocs hook: the reference pages that must never be copied by hand, generated at build time.

A page holds a marker line and the hook replaces it:

    <!-- generated: cli -->            every `jaxsph` subcommand's --help (jaxsph.cli.build_parser)
    <!-- generated: scene-keys -->     every scene-file key, table by table (scenefile.KEYS)
    <!-- generated: scene NAME -->     the shipped scene NAME as `jaxsph scene NAME` prints it

So a new flag, key or scene appears in the docs the moment it exists in the code.
"""
import argparse
import os
import re

MARKER = re.compile(r"^<!-- generated: ([\w-]+)(?: (\w+))? -->$", re.M)


def _cli() -> str:
    from jaxsph.cli import build_parser

    os.environ["COLUMNS"] = "100"  # argparse wraps help text to the terminal's width
    parser = build_parser()
    parts = ["```text\n" + parser.format_help() + "```\n"]
    for action in parser._actions:  # argparse keeps its subparsers only here
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                parts.append(f"## `jaxsph {name}`\n\n```text\n{sub.format_help()}```\n")
    return "\n".join(parts)


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _scene_keys() -> str:
    from jaxsph.scenes import scenefile

    parts = []
    for table, keys in scenefile.TABLES.items():
        parts.append(f"## `[{table}]`\n\n{scenefile.TABLE_HELP.get(table, '')}\n")
        parts.append("| key | flag | value | meaning |\n| --- | --- | --- | --- |")
        for key in keys.values():
            value = scenefile.kind_words(key.kind)
            if key.choices:
                value = "one of " + ", ".join(f"`{c}`" for c in key.choices)
            flag = "" if key.kind == "entries" or key.name == "builder" else f"`{key.flag}`"
            parts.append(f"| `{key.key}` | {flag} | {_cell(value)} | {_cell(key.help)} |")
        parts.append("")
    return "\n".join(parts)


def _scene(name: str) -> str:
    from jaxsph.scenes.scenefile import scene_text

    return f"```toml\n{scene_text(name)}```\n"


def on_page_markdown(markdown, page, config, files):
    def generate(match):
        what, argument = match.group(1), match.group(2)
        if what == "cli":
            return _cli()
        if what == "scene-keys":
            return _scene_keys()
        if what == "scene" and argument:
            return _scene(argument)
        raise ValueError(f"{page.file.src_path}: unknown generated block {match.group(0)!r}")

    return MARKER.sub(generate, markdown)
