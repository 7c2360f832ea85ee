"""The tree is the architecture: commands on top, library by role below, no cycles, one vocabulary."""

from __future__ import annotations

import argparse
import ast
import importlib
import re
import sys
from pathlib import Path

import pytest
import tomllib

import fadnet_nas
from fadnet_nas import cli
from fadnet_nas.cli import VERBS

from .helpers import ROOT

PACKAGE = Path(fadnet_nas.__file__).resolve().parent
COMMANDS = {module for module, _ in VERBS.values()} | {"fadnet_nas.__main__"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _imports(name: str, path: Path) -> set[str]:
    """Every fadnet_nas module ``name`` imports, at module level or inside functions."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.add(target)
            found.update(f"{target}.{alias.name}" for alias in node.names)  # `from pkg import submodule`
    return {m for m in found if m in MODULES and m != name}


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _is_command(name: str) -> bool:
    return name in COMMANDS or name.endswith(".__main__")


def test_every_top_level_module_is_a_command():
    top = {name for name in MODULES if name.count(".") == 1 and not (PACKAGE / name.split(".")[1]).is_dir()}
    assert top - COMMANDS == {"fadnet_nas.errors"}  # the one error module is the only other top-level module
    assert {m for m in MODULES if m.endswith(".__main__")} <= COMMANDS


@pytest.mark.parametrize("name", sorted(m for m in MODULES if not _is_command(m)))
def test_library_modules_import_no_command_and_not_the_cli(name):
    bad = sorted(m for m in GRAPH[name] if _is_command(m) or m == "fadnet_nas.cli" or m.startswith("fadnet_nas.cli."))
    if name.startswith("fadnet_nas.cli"):  # the commands' shell runs commands by name, never imports one
        bad = [m for m in bad if not m.startswith("fadnet_nas.cli")]
    assert not bad, f"{name} imports {bad}"


def test_no_import_cycle():
    index, low, on_stack, stack, cycles = {}, {}, set(), [], []

    def visit(node: str) -> None:  # Tarjan's strongly connected components
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in GRAPH[node]:
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10000))
    for node in GRAPH:
        if node not in index:
            visit(node)
    assert not cycles, f"import cycles: {cycles}"


def test_the_graph_sees_imports_inside_functions():
    assert "fadnet_nas.cost.paper_profiles" in GRAPH["fadnet_nas.profile"]  # imported inside main()


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_a_command_is_a_parser_and_main(verb):
    module = importlib.import_module(VERBS[verb][0])
    assert callable(module.main) and callable(module.console) and callable(module.build_parser)
    tree = ast.parse(Path(module.__file__).read_text(encoding="utf-8"))
    public = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and not n.name.startswith("_")}
    assert public <= {"build_parser", "main"}, f"{verb} defines library code: {sorted(public)}"


def test_pyproject_lists_every_package_and_one_script_per_command():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    packages = set(config["tool"]["setuptools"]["packages"])
    folders = {_module_name(p) for p in PACKAGE.rglob("__init__.py")} | {"fadnet_nas.spaces"}
    assert packages == folders
    assert config["tool"]["setuptools"]["package-dir"] == {"fadnet_nas.spaces": "spaces"}
    scripts = config["project"]["scripts"]
    expected = {f"fadnet-{verb}": f"{module}:console" for verb, (module, _) in VERBS.items()}
    assert scripts == {"fadnet": "fadnet_nas.__main__:console", **expected}


# -- one CLI vocabulary ------------------------------------------------------------------------------

def _parser(verb: str) -> argparse.ArgumentParser:
    parser = importlib.import_module(VERBS[verb][0]).build_parser()
    if verb == "data":  # a command with subcommands: the vocabulary applies to each
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices["preview"]
    return parser


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {s: a for a in parser._actions for s in a.option_strings if a.help != argparse.SUPPRESS}


# what each command has of the shared vocabulary (export prices nothing and runs no network)
VOCABULARY = {
    "info": {"size", "device", "json", "runtime"},
    "train": {"size", "device", "out", "progress", "json"},
    "evaluate": {"size", "device", "progress", "json", "runtime"},
    "predict": {"size", "device", "out", "json", "runtime"},
    "search": {"size", "device", "out", "progress", "json", "runtime"},
    "export": {"out", "json"},
    "profile": {"size", "device", "out", "progress", "json", "runtime"},
    "data": {"size", "out", "json"},
    "supernet": {"size", "device", "progress", "json"},
    "deploy": {"size", "out", "json"},
}
# (deploy has a --precision of its own: the exported graph's float type, fp32 or fp16)
SPELLING = {"size": ("--height", "--width"), "device": ("--device",), "out": ("-o", "--out"),
            "progress": ("--no-progress",), "json": ("--json",), "runtime": ("--backend",)}
OLD_SPELLINGS = ("--size", "--synthetic-size", "--output", "--output-dir", "--quiet", *cli.SUPERNET_OLD_SPELLINGS)


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_every_command_spells_the_shared_options_the_same_way(verb):
    assert set(VOCABULARY) == set(VERBS)
    options = _options(_parser(verb))
    for concept, spellings in SPELLING.items():
        present = [s in options for s in spellings]
        assert all(present) if concept in VOCABULARY[verb] else not any(present), (verb, concept)
    assert not set(OLD_SPELLINGS) & set(options), f"{verb} shows a deprecated spelling in --help"
    if "device" in VOCABULARY[verb]:
        assert options["--device"].default == "auto"
    if "progress" in VOCABULARY[verb]:
        assert options["--no-progress"].default is False


@pytest.mark.parametrize("verb, old, args, expected", [
    ("train", "--size", ["--spec", "fadnet-t", "--size", "128x256"], {"height": 128, "width": 256}),
    ("profile", "--quiet", ["--quiet"], {"no_progress": True}),
    ("profile", "--output", ["--output", "p.yaml"], {"out": "p.yaml"}),
    ("profile", "--output-dir", ["--fit-published", "--output-dir", "d"], {"out": "d"}),
    ("evaluate", "--synthetic-size", ["--spec", "s", "--weights", "w", "--synthetic-size", "64x128"],
     {"synthetic_size": "64x128"}),
    ("search", "--supernet-max", ["--budget-ms", "66", "--supernet-max", "2,2"], {"supernet_max_ratios": "2,2"}),
    ("search", "--supernet-random", ["--budget-ms", "66", "--supernet-random", "2"], {"supernet_random_subnets": 2}),
    ("search", "--supernet-val-samples", ["--budget-ms", "66", "--supernet-val-samples", "8"],
     {"supernet_score_samples": 8}),
])
def test_old_spellings_still_work_with_a_deprecation_warning(verb, old, args, expected, capsys):
    parsed = _parser(verb).parse_args(args)
    for key, value in expected.items():
        assert getattr(parsed, key) == value
    assert f"warning: {old} is deprecated; use " in capsys.readouterr().err


def test_a_supernet_setting_has_one_definition_and_one_name_in_search_and_supernet():
    search, supernet = _options(_parser("search")), _options(_parser("supernet"))
    for name in cli.SUPERNET_SETTINGS:
        ours, theirs = search[f"--supernet-{name}"], supernet[f"--{name}"]
        assert (ours.type, ours.choices, ours.metavar) == (theirs.type, theirs.choices, theirs.metavar), name
        if name not in ("root", "max-ratios"):  # (their defaults: OUT/supernets; the pairs within the budget)
            assert (ours.default, ours.help.split("; deprecated")[0]) == (theirs.default, theirs.help), name
    # search has no supernet option but these, and supernet spells none of them another way
    assert {o for o in search if o.startswith("--supernet-")} == {f"--supernet-{n}" for n in cli.SUPERNET_SETTINGS}
    dests = {a.dest for a in _parser("supernet")._actions}
    assert {n.replace("-", "_") for n in cli.SUPERNET_SETTINGS} <= dests


# -- the command shell knows the flags, the library its own words -------------------------------------

FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
#: ``--flag`` strings the library may hold: not options of ours (module -> strings, and why)
FOREIGN_FLAGS = {
    "fadnet_nas.deploy.kernel_library": {"--version"},  # asks the C++ compiler its version
}


def _strings(tree: ast.AST) -> list[tuple[int, str]]:
    """Every string literal of a module but its docstrings (f-strings by their literal parts)."""
    docstrings = {id(node.body[0].value) for node in ast.walk(tree)
                  if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body
                  and isinstance(node.body[0], ast.Expr) and isinstance(node.body[0].value, ast.Constant)}
    return [(node.lineno, node.value) for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings]


@pytest.mark.parametrize("name", sorted(m for m in MODULES if not _is_command(m) and not m.startswith("fadnet_nas.cli")))
def test_no_command_line_flag_in_the_library(name):
    tree = ast.parse(MODULES[name].read_text(encoding="utf-8"))
    found = [f"{MODULES[name].name}:{line}: {flag}" for line, text in _strings(tree) for flag in FLAG.findall(text)
             if flag not in FOREIGN_FLAGS.get(name, ())]
    assert not found, f"{name} names command-line options (name the field; cli/flags.py maps it): {found}"


# -- another library's insides ---------------------------------------------------------------------------

PRIVATE = re.compile(r"^(sqlalchemy(\.|$)|optuna(\.[a-z]\w*)*\._)")


def _imported(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names += [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
    return names


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_import_of_sqlalchemy_or_of_optunas_private_modules(name):
    bad = sorted({m for m in _imported(MODULES[name]) if PRIVATE.match(m)})
    assert not bad, f"{name} imports {bad}: write Optuna's storage through its public API"


def test_no_two_modules_share_a_file_name():
    """A name says one role: ``kernel_model.py`` and ``kernels.py``, not two ``kernels.py`` (packages' ``__init__``
    and ``__main__`` aside)."""
    seen: dict[str, list[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        if path.name not in ("__init__.py", "__main__.py"):
            seen.setdefault(path.name, []).append(str(path.relative_to(PACKAGE)))
    assert not {name: paths for name, paths in seen.items() if len(paths) > 1}
