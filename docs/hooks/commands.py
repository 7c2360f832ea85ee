"""MkDocs hook: the command reference, written from the commands' own argparse parsers at build time.

``docs/reference/commands.md`` holds the marker ``<!-- commands -->``; this hook replaces it with one
section per command of :data:`fadnet_nas.cli.VERBS` (its description, usage and every option of its
``build_parser()``, subcommands included) and the marker ``<!-- shared-options -->`` with a table of
which command takes which shared option. Nothing here is written by hand a second time: a new option
appears in the site with the next build.
"""

from __future__ import annotations

import argparse
import html
import importlib
import re
import textwrap
from typing import Any

PAGE = "reference/commands.md"

#: the options every command spells the same way (fadnet_nas.cli.options), in the order shown
SHARED = ("--spec", "--height", "--width", "--device", "--out", "--no-progress", "--json", "--backend", "--precision")


def actions(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """A parser's arguments in the order they were added.

    argparse has no public way to list them; ``_actions`` has been stable since Python 2.7, and this is
    the one place that reads it (tests/test_docs.py fails if the generated reference loses an option).
    """
    return list(parser._actions)


def exclusive_groups(parser: argparse.ArgumentParser) -> list[list[argparse.Action]]:
    """The mutually exclusive groups of a parser (read once here, for the same reason as ``actions``)."""
    return [list(g._group_actions) for g in parser._mutually_exclusive_groups]


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in actions(parser):
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def documented(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """The arguments ``--help`` shows (deprecated spellings are hidden with SUPPRESS and stay hidden here)."""
    return [a for a in actions(parser)
            if a.help is not argparse.SUPPRESS and not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))]


def _cell(text: str) -> str:
    """Plain help text as a Markdown table cell: no HTML, emphasis or column breaks by accident."""
    text = html.escape(" ".join(str(text).split()), quote=False)
    return text.replace("|", "&#124;").replace("*", "&#42;").replace("_", "&#95;").replace("[", "&#91;")


def _code(text: str, anchor: str | None = None) -> str:
    ident = f' id="{anchor}"' if anchor else ""
    return f"<code{ident}>" + html.escape(text, quote=False).replace("|", "&#124;").replace("[", "&#91;") + "</code>"


def _metavar(action: argparse.Action) -> str:
    if action.nargs == 0:
        return ""
    if action.metavar is not None:
        return str(action.metavar)
    if action.choices is not None:
        return "{" + ",".join(map(str, action.choices)) + "}"
    return action.dest.upper() if action.option_strings else action.dest


def _default(action: argparse.Action) -> str:
    if action.required or not action.option_strings:
        return "required"
    if action.nargs == 0 and action.default is False:
        return "off"
    if action.default is None:
        return "—"
    return _code(str(action.default))


def description(text: str | None) -> str:
    """A parser description (plain text with reST literals) as Markdown: indented runs become code blocks."""
    if not text:
        return ""
    text = textwrap.dedent(text).strip("\n")
    # the summary above already says what the docstring's first line says
    text = re.sub(r"\A``python -m [\w.]+( \w+)?``: [^\n]*(\n[^\n]+)*\n*", "", text)
    text = re.sub(r"``([^`]+)``", r"`\1`", text)
    text = re.sub(r":(?:mod|class|func|data|meth|attr):`~?\.?([^`]+)`", r"`\1`", text)
    out: list[str] = []
    code: list[str] = []

    def flush() -> None:
        if code:
            while code and not code[-1].strip():
                code.pop()
            out.extend(["", "```sh", *textwrap.dedent("\n".join(code)).splitlines(), "```", ""])
            code.clear()

    for line in text.splitlines():
        if line.startswith("    ") or (code and not line.strip()):
            code.append(line)
            continue
        flush()
        out.append(re.sub(r"::$", ":", line))
    flush()
    return "\n".join(out).strip() + "\n"


def options_table(parser: argparse.ArgumentParser, prefix: str) -> str:
    """Every documented argument of ``parser``; each row's option carries the id ``<prefix>-<option>``."""
    groups = exclusive_groups(parser)
    rows = ["| option | default | what it does |", "|---|---|---|"]
    for action in documented(parser):
        names = ", ".join(action.option_strings) or action.dest
        anchor = (action.option_strings[-1] if action.option_strings else action.dest).lstrip("-")
        shown = _code(f"{names} {_metavar(action)}".strip(), f"{prefix}-{anchor}")
        note = ""
        for group in groups:
            if action in group:
                others = [o.option_strings[-1] for o in group if o is not action]
                note = f" (not with {', '.join(others)})" if others else ""
        rows.append(f"| {shown} | {_default(action)} | "
                    f"{_cell((action.help or '') + note)} |")
    return "\n".join(rows) + "\n"


def command_section(verb: str, module_name: str, summary: str) -> str:
    module = importlib.import_module(module_name)
    parser: argparse.ArgumentParser = module.build_parser()
    runs = module_name.removesuffix(".__main__")
    parts = [f"## {verb} {{#{verb}}}", "", f"{summary[0].upper()}{summary[1:]}.", "",
             f"Run as `python -m {runs}`, `python -m fadnet_nas {verb}` or `fadnet-{verb}`.", "",
             "```text", parser.format_usage().strip(), "```", "", description(parser.description), options_table(parser, verb)]
    for name, sub in subcommands(parser).items():
        parts += [f"### {verb} {name} {{#{verb}-{name}}}", "", "```text", sub.format_usage().strip(), "```", "",
                  description(sub.description), options_table(sub, f"{verb}-{name}")]
    return "\n".join(parts)


def shared_table(verbs: dict[str, tuple[str, str]]) -> str:
    """Which command takes which shared option, one row per option (a column per command was too wide)."""
    tables = {}  # verb -> [(anchor prefix, parser)], the subcommands' own tables included
    for verb, (module_name, _) in verbs.items():
        parser = importlib.import_module(module_name).build_parser()
        tables[verb] = [(verb, parser), *((f"{verb}-{name}", sub) for name, sub in subcommands(parser).items())]
    rows = ["| option | commands that take it |", "|---|---|"]
    for option in SHARED:
        links = []
        for verb in verbs:
            where = next((prefix for prefix, p in tables[verb] if any(option in a.option_strings for a in documented(p))), None)
            if where:
                links.append(f"[{where.replace('-', ' ', 1) if where != verb else verb}](#{where}-{option.lstrip('-')})")
        rows.append(f"| `{option}` | " + ", ".join(links) + " |")
    return "\n".join(rows) + "\n"


def generate() -> tuple[str, str]:
    from fadnet_nas.cli import VERBS

    return shared_table(VERBS), "\n".join(command_section(v, m, s) for v, (m, s) in VERBS.items())


def on_page_markdown(markdown: str, page: Any, **kwargs: Any) -> str:
    if page.file.src_uri != PAGE:
        return markdown
    shared, commands = generate()
    return markdown.replace("<!-- shared-options -->", shared).replace("<!-- commands -->", commands)
