"""Every command the README and the documentation write down still exists, with every option it uses.

The shell code blocks of README.md, docs/**/*.md and benchmarks/README.md are read; each command that
runs ``python -m fadnet_nas...`` (also under ``torchrun -m``), a ``fadnet-<verb>`` script, a benchmark
script or a make target is run with ``--help`` appended, in this process (the commands' own parsers,
so it takes seconds), and every ``-o``/``--option`` written in it must appear in that help. A renamed or
removed option, an invalid choice or a command that no longer exists fails here, naming the file and
line. The generated command reference (docs/hooks/commands.py) is checked to list every option.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import io
import re
import runpy
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from fadnet_nas.cli import VERBS, run

from .helpers import ROOT

DOCUMENTS = [ROOT / "README.md", ROOT / "benchmarks" / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
SHELL_LANGUAGES = {"sh", "bash", "shell", "console", ""}
#: python -m <module> -> the verb that runs it (fadnet_nas.search is the package of fadnet_nas.search.__main__)
MODULES = {module.removesuffix(".__main__"): verb for verb, (module, _) in VERBS.items()}
FENCE = re.compile(r"^(\s*)(```|~~~)\s*([\w-]*)")


@dataclass(frozen=True)
class Command:
    path: Path
    line: int
    argv: tuple[str, ...]

    def __str__(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}: {shlex.join(self.argv)}"


def shell_blocks(path: Path) -> list[tuple[int, list[str]]]:
    """The shell code blocks of a Markdown file: (line number of their first line, their lines)."""
    blocks, current, start, fence = [], None, 0, ""
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        match = FENCE.match(line)
        if current is None and match:
            fence, language = match.group(2), match.group(3).lower()
            current, start = ([] if language in SHELL_LANGUAGES else None), number + 1
            if current is None:  # a block of another language: skip to its closing fence
                current, fence = "skip", match.group(2)
            continue
        if current is not None and line.strip().startswith(fence):
            if current != "skip":
                blocks.append((start, current))
            current = None
            continue
        if isinstance(current, list):
            current.append(line)
    return blocks


def commands_in(path: Path) -> list[Command]:
    found = []
    for start, lines in shell_blocks(path):
        logical, first = "", None
        for offset, line in enumerate(lines):
            first = start + offset if first is None else first
            if line.rstrip().endswith("\\"):
                logical += line.rstrip()[:-1] + " "
                continue
            logical += line
            for part in re.split(r"\s(?:&&|;|\|\|)\s", logical):
                argv = _split(part)
                if argv and documented_command(argv):
                    found.append(Command(path, first, tuple(argv)))
            logical, first = "", None
    return found


def _split(line: str) -> list[str]:
    """Shell words of one command line without its comment (an apostrophe in a comment is no quote).

    A block without a language may be prose (a folder tree): a line shlex cannot read is skipped there
    unless it names a command, which must be quoted right.
    """
    try:
        return shlex.split(line, comments=True)
    except ValueError:
        try:
            return shlex.split(re.sub(r"(^|\s)#.*$", "", line))
        except ValueError:
            if "fadnet" in line or "benchmarks/" in line:
                raise ValueError(f"unbalanced quotes in a documented command: {line!r}") from None
            return []


def documented_command(argv: list[str]) -> bool:
    if not argv or not re.fullmatch(r"(\S*/)?(python3?|torchrun|fadnet(-\w+)?|make)", argv[0]):
        return False
    return _fadnet_argv(argv) is not None or _script(argv) is not None or argv[0] == "make"


def _fadnet_argv(argv: list[str]) -> tuple[str, list[str]] | None:
    """(verb, its arguments) of a fadnet_nas command line, else None."""
    if "-m" in argv:
        i = argv.index("-m")
        module, rest = (argv[i + 1], argv[i + 2:]) if i + 1 < len(argv) else ("", [])
        if module == "fadnet_nas":
            return (rest[0], rest[1:]) if rest else ("", [])
        if module.startswith("fadnet_nas."):
            return MODULES.get(module, module), rest
        return None
    if argv[0] == "fadnet":
        return (argv[1], argv[2:]) if len(argv) > 1 else ("", [])
    if argv[0].startswith("fadnet-"):
        return argv[0].removeprefix("fadnet-"), argv[1:]
    return None


def _script(argv: list[str]) -> Path | None:
    if len(argv) > 1 and Path(argv[0]).name.startswith("python") and argv[1].startswith("benchmarks/"):
        return ROOT / argv[1]
    return None


DOCUMENTED = [c for path in DOCUMENTS for c in commands_in(path)]


def _run_help(command: Command) -> tuple[int, str, str]:
    """Run ``command`` with --help appended in this process: (exit status, stdout, stderr)."""
    argv = list(command.argv)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            fadnet = _fadnet_argv(argv)
            if fadnet is not None:
                verb, args = fadnet
                assert verb in VERBS, f"{command}: no command {verb!r} (commands: {', '.join(VERBS)})"
                main = importlib.import_module(VERBS[verb][0]).main
                status = run(main, [*args, "--help"])
            else:
                script = _script(argv)
                assert script is not None and script.is_file(), f"{command}: no such script"
                saved_argv, saved_path = sys.argv, list(sys.path)
                own = argv[2:argv.index("--")] if "--" in argv else argv[2:]  # after --: another command's arguments
                sys.argv, sys.path[:0] = [str(script), *own, "--help"], [str(script.parent)]
                try:
                    runpy.run_path(str(script), run_name="__main__")
                    status = 0
                finally:
                    sys.argv, sys.path[:] = saved_argv, saved_path
        except SystemExit as exc:
            status = exc.code if isinstance(exc.code, int) else 1
    return status, out.getvalue(), err.getvalue()


def _options(argv: list[str]) -> list[str]:
    """The options of ``argv`` up to a bare ``--`` (what follows it a benchmark passes on to the command it runs)."""
    own = argv[:argv.index("--")] if "--" in argv else argv
    return [a.split("=", 1)[0] for a in own if re.match(r"^--?[A-Za-z]", a)]


def _fadnet_or_script(command: Command) -> bool:
    return command.argv[0] != "make"


def test_the_documents_have_commands():
    assert len([c for c in DOCUMENTED if _fadnet_or_script(c)]) >= 40
    assert {c.path.name for c in DOCUMENTED} >= {"README.md", "tutorial.md", "search.md"}


@pytest.mark.parametrize("command", [c for c in DOCUMENTED if _fadnet_or_script(c)], ids=str)
def test_documented_command_and_its_options_exist(command):
    status, help_text, errors = _run_help(command)
    assert status == 0, f"{command}\n--help exited {status}: {errors.strip()}"
    missing = [o for o in _options(list(command.argv)) if o != "-m"
               and not re.search(rf"(?<![\w-]){re.escape(o)}(?![\w-])", help_text)]
    assert not missing, f"{command}\noption(s) {', '.join(missing)} not in its --help"


def _make_targets() -> set[str]:
    text = (ROOT / "Makefile").read_text(encoding="utf-8")
    return set(re.findall(r"^([A-Za-z][\w-]*):", text, flags=re.M))


@pytest.mark.parametrize("command", [c for c in DOCUMENTED if not _fadnet_or_script(c)], ids=str)
def test_documented_make_target_exists(command):
    targets = [a for a in command.argv[1:] if "=" not in a and not a.startswith("-")]
    assert targets and set(targets) <= _make_targets(), f"{command}: no such make target"


def _hook():
    spec = importlib.util.spec_from_file_location("docs_commands_hook", ROOT / "docs" / "hooks" / "commands.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_command_reference_lists_every_option_of_every_command():
    hook = _hook()
    shared, reference = hook.generate()
    for verb, (module, _) in VERBS.items():
        parser = importlib.import_module(module).build_parser()
        for p in [parser, *hook.subcommands(parser).values()]:
            for action in hook.documented(p):
                for option in action.option_strings:
                    assert f"{option}" in reference, f"{verb}: {option} missing from the command reference"
        assert f'id="{verb}"' in reference or f"{{#{verb}}}" in reference
    assert all(f"(#{verb}-" in shared for verb in VERBS)


def test_the_hook_reads_what_help_shows():
    """The one reader of argparse's private attributes still sees the arguments --help prints."""
    hook = _hook()
    parser = importlib.import_module(VERBS["search"][0]).build_parser()
    shown = {o for a in hook.documented(parser) for o in a.option_strings}
    option_lines = re.findall(r"^  (-.*?)(?:\s{2,}|$)", parser.format_help(), flags=re.M)
    helped = {o for line in option_lines for o in re.findall(r"(?<![\w-])(--?[a-z][\w-]*)", line)} - {"-h", "--help"}
    assert shown == helped
    assert isinstance(hook.actions(parser)[0], argparse.Action)
