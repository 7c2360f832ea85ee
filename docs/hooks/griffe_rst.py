"""Griffe extension: the package's reST-flavoured docstrings as the Markdown mkdocstrings renders.

The docstrings are written to read well in ``help()`` and the source: reST roles
(``:class:`~fadnet_nas.errors.FadnetError```), double-backtick literals, ``::`` literal blocks,
doctest examples and, once, a reST simple table. Markdown would show the roles as text, the
doctests as nested block quotes and the table as one paragraph; this extension rewrites each
docstring before it is parsed, so the source stays as it is.
"""

from __future__ import annotations

import re
import textwrap
from typing import Any

import griffe

ROLE = re.compile(r":(?:mod|class|func|data|meth|attr|exc|obj):`(~?)([^`]+)`")
SECTIONS = {"Args", "Arguments", "Returns", "Raises", "Yields", "Examples", "Example", "Note", "Notes", "Attributes"}


def _role(match: re.Match[str], package: str) -> str:
    short, target = match.group(1), match.group(2).strip()
    if target.startswith("."):
        target = f"{package}{target}" if package else target.lstrip(".")
    if short:
        target = target.rsplit(".", 1)[-1]
    return f"`{target}`"


def _fence(lines: list[str], language: str) -> list[str]:
    body = textwrap.dedent("\n".join(lines)).strip("\n").splitlines()
    return [f"```{language}", *body, "```"]


def _inline(line: str, package: str) -> str:
    line = ROLE.sub(lambda m: _role(m, package), line)
    return re.sub(r"``([^`]+?)``", r"`\1`", line)


RULE = re.compile(r"=+( +=+)+")


def convert(text: str, package: str = "") -> str:
    """``text`` (one docstring) in Markdown; ``package`` resolves roles that start with a dot.

    Code (doctests, literal blocks, tables) is fenced as written; roles and double backticks are
    rewritten only in the prose around it.
    """
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if stripped.startswith(">>>"):  # a doctest: prompts and their output, up to a blank line
            block = []
            while i < len(lines) and lines[i].strip():
                block.append(re.sub(r"\s*# doctest: \+\w+", "", lines[i]))
                i += 1
            out.extend(["", *_fence(block, "pycon"), ""])
            continue
        if RULE.fullmatch(stripped):  # a reST simple table: from its top rule to the rule before a blank line
            block = [line]
            i += 1
            while i < len(lines):
                block.append(lines[i])
                i += 1
                if RULE.fullmatch(block[-1].strip()) and (i >= len(lines) or not lines[i].strip()):
                    break
            out.extend(["", *_fence(block, "text"), ""])
            continue
        if stripped.endswith("::") and not stripped.startswith(".."):  # a literal block follows
            label = stripped[:-2].rstrip()
            indent = line[: len(line) - len(line.lstrip())]
            if label in SECTIONS:
                out.append(f"{indent}**{label}**")
            elif label:
                out.append(_inline(line.rstrip()[:-1], package))
            i += 1
            while i < len(lines) and not lines[i].strip():
                i += 1
            block = []
            base = len(indent)
            while i < len(lines) and (not lines[i].strip() or len(lines[i]) - len(lines[i].lstrip()) > base):
                block.append(lines[i])
                i += 1
            language = "sh" if any(b.strip().startswith(("python", "torchrun")) for b in block) else "text"
            out.extend(["", *_fence(block, language), ""])
            continue
        out.append(_inline(line, package))
        i += 1
    return "\n".join(out)


class RestToMarkdown(griffe.Extension):
    """Rewrite every docstring of the loaded package (see the module docstring)."""

    def on_object(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is None:
            return
        module = obj if obj.is_module else obj.module
        is_package = module.is_package or module.is_subpackage or module.parent is None
        package = module if is_package else module.parent
        obj.docstring.value = convert(obj.docstring.value, package.path)

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        # on_object fires for every member, but not for the package that was loaded itself
        self.on_object(obj=pkg)
