"""Every numeric option of every command has a documented range and refuses, in one line, what lies outside it.

The options are read from the commands' parsers, so an option added later is covered without editing this file.
"""

from __future__ import annotations

import argparse
import functools
import importlib

import pytest

from fadnet_nas import cli
from fadnet_nas.cli import VERBS, Number
from fadnet_nas.cli.numbers import options

from ..helpers import run_cli

#: the arguments each command needs before any option is given (an option tested replaces its own here)
REQUIRED = {
    "info": ["--spec", "fadnet-t"],
    "train": ["--spec", "fadnet-t"],
    "evaluate": ["--spec", "fadnet-t", "--weights", "w.pth"],
    "predict": ["--spec", "fadnet-t", "--weights", "w.pth", "-o", "d.png", "left.png", "right.png"],
    "search": ["--budget-ms", "66"],
    "export": ["--study-name", "s"],
    "profile": [],
    "data": ["preview", "-o", "out"],
    "supernet": ["--budget-ms", "66"],
    "deploy": ["--spec", "fadnet-t", "-o", "m.onnx"],
}
HOSTILE = ("nan", "inf", "-1", "0")


@functools.cache  # parsing leaves a parser as it was: one per command will do
def _parser(verb: str) -> argparse.ArgumentParser:
    return importlib.import_module(VERBS[verb][0]).build_parser()


def _numeric_options() -> list[tuple[str, str]]:
    found = []
    for verb in sorted(VERBS):
        for _, action in options(_parser(verb)):
            if isinstance(action.type, Number):
                found.append((verb, action.option_strings[-1]))
    return found


NUMERIC = _numeric_options()


def _action(verb: str, option: str) -> tuple[argparse.ArgumentParser, argparse.Action]:
    return next((p, a) for p, a in options(_parser(verb)) if option in a.option_strings)


def _argv(verb: str, option: str, value: str) -> list[str]:
    base = list(REQUIRED[verb])
    if option in base:
        i = base.index(option)
        del base[i:i + 2]
    return [*base, f"{option}={value}"]  # '=': a value such as -1 is not taken for an option


def test_the_parsers_have_numeric_options_and_none_is_a_bare_int_or_float():
    assert len(NUMERIC) > 50 and {verb for verb, _ in NUMERIC} == set(VERBS) - {"export"}
    bare = [(verb, a.option_strings) for verb in VERBS for _, a in options(_parser(verb)) if a.type in (int, float)]
    assert not bare, f"numeric options without a range (use a type from fadnet_nas.cli.numbers): {bare}"


@pytest.mark.parametrize("verb, option", NUMERIC)
def test_help_documents_the_range(verb, option):
    parser, action = _action(verb, option)
    if action.help == argparse.SUPPRESS:
        return
    assert action.type.describe() in " ".join(parser.format_help().split())


@pytest.mark.parametrize("value", HOSTILE)
@pytest.mark.parametrize("verb, option", NUMERIC)
def test_a_value_outside_the_range_is_one_line_exit_2_and_one_inside_is_kept(verb, option, value, capsys):
    parser, action = _action(verb, option)
    parse = _parser(verb).parse_args
    try:
        parsed = parse(_argv(verb, option, value))
    except SystemExit as exc:
        out, err = capsys.readouterr()
        assert exc.code == 2 and out == ""
        assert err.count("\n") == 1 and err.startswith(f"error: {'/'.join(action.option_strings)}: "), err
        assert "Traceback" not in err
        as_number = float(value)
        assert (int(as_number) if action.type.kind is int and as_number.is_integer() else as_number) not in action.type, \
            f"{verb} {option}={value} is inside the documented range ({action.type.describe()}) but refused: {err}"
        return
    accepted = getattr(parsed, action.dest)
    assert accepted in action.type, f"{verb} {option}={value} accepted as {accepted!r}, outside {action.type.describe()}"
    assert float(value) == accepted


def test_the_range_checks_read_as_documented():
    assert 0 not in cli.positive_int and 1 in cli.positive_int and 1.5 not in cli.positive_int
    assert 0 in cli.nonneg_int and -1 not in cli.nonneg_int and True not in cli.nonneg_int
    assert float("nan") not in cli.nonneg_float and float("inf") not in cli.finite_positive_float
    assert 0.0 not in cli.finite_positive_float and 1e-9 in cli.finite_positive_float
    assert 0.0 in cli.fraction and 1.0 not in cli.fraction and cli.fraction.describe() == "a finite number in [0, 1)"
    assert cli.seed.describe() == "an integer in [0, 4294967295]" and 2**32 not in cli.seed
    assert cli.int_range(1, 4).describe() == "an integer in [1, 4]"
    with pytest.raises(argparse.ArgumentTypeError, match="expected an integer, got '1.5'"):
        cli.positive_int("1.5")


# the cases the hostile-input round found accepted or crashing (issue 28), each by the command's own main
@pytest.mark.parametrize("verb, argv, message", [
    ("search", ["--trials", "0"], "--trials: must be at least 1, got 0"),
    ("search", ["--proxy-steps", "0"], "--proxy-steps: must be at least 1, got 0"),
    ("search", ["--timeout", "nan"], "--timeout: must be a finite number, got 'nan'"),
    ("search", ["--timeout=-1"], "--timeout: must be greater than 0, got -1"),
    ("search", ["--prune-factor=-1"], "--prune-factor: must be at least 1, got -1"),
    ("search", ["--prune-factor", "nan"], "--prune-factor: must be a finite number"),
    ("search", ["--max-failures=-1"], "--max-failures: must be at least 0, got -1"),
    ("search", ["--supernet-distill", "nan"], "--supernet-distill: must be a finite number"),
    ("search", ["--seed=-1"], "--seed: must be at least 0, got -1"),
    ("supernet", ["--budget-ms", "inf"], "--budget-ms: must be a finite number, got 'inf'"),
    ("supernet", ["--seed=-1"], "--seed: must be at least 0"),
    ("train", ["--val-samples=-1"], "--val-samples: must be at least 0, got -1"),
    ("train", ["--seed=-1"], "--seed: must be at least 0"),
    ("train", ["--workers=-1"], "--workers: must be at least 0, got -1"),
    ("predict", ["--max-pixels", "nan"], "--max-pixels: must be a finite number"),
    ("predict", ["--max-disp-colour", "0"], "--max-disp-colour: must be greater than 0, got 0"),
    ("data", ["--round", "99"], "--round: must be at most 4, got 99"),
    ("profile", ["--seed=-1"], "--seed: must be at least 0"),
    ("profile", ["--balance", "inf"], "--balance: must be a finite number, got 'inf'"),
    ("deploy", ["--batch", "0"], "--batch: must be at least 1, got 0"),
])
def test_the_reported_cases_are_refused_in_one_line(verb, argv, message, capsys):
    main = importlib.import_module(VERBS[verb][0]).main
    base = [] if verb == "supernet" and "--budget-ms" in argv[0] else REQUIRED[verb]
    status = cli.run(main, [*base, *argv])
    err = capsys.readouterr().err
    assert status == 2 and err.startswith(f"error: {message}") and err.count("\n") == 1, err


@pytest.mark.parametrize("verb, argv, message", [
    ("search", ["--tiers", "nan"], "--tiers: expected positive milliseconds"),
    ("search", ["--supernet-max-ratios=-1,-1"], "--supernet-max-ratios: '-1,-1': E and D must be at least 1"),
    ("supernet", ["--max-ratios", "0,4"], "--max-ratios: '0,4': E and D must be at least 1"),
    ("profile", ["--name", "p", "-o", "p.yaml", "--calibration", "0:1,2:2"], "--calibration: '0:1': E and D must be"),
    ("train", ["--data", "synthetic:-1"], "--data 'synthetic:-1': synthetic takes no path, only an optional sample count"),
])
def test_numbers_inside_text_options_are_checked_too(verb, argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing may be written, but if it were, not in the project
    main = importlib.import_module(VERBS[verb][0]).main
    base = [] if verb == "supernet" else REQUIRED[verb]
    status = cli.run(main, [*base, *argv])
    err = capsys.readouterr().err
    assert status == 2 and err.startswith(f"error: {message}") and err.count("\n") == 1, err


def test_as_a_user_runs_it_one_line_and_exit_2():
    result = run_cli("fadnet_nas.search", "--budget-ms", "66", "--trials", "0")
    assert result.returncode == 2 and result.stderr == "error: --trials: must be at least 1, got 0\n"
    result = run_cli("fadnet_nas.data", "preview", "-o", "never-written", "--round", "99")
    assert result.returncode == 2 and result.stderr == "error: --round: must be at most 4, got 99\n"
    help_text = " ".join(run_cli("fadnet_nas.train", "--help").stdout.split())
    assert "DataLoader worker processes (0: load in the training process) [an integer in [0, 256]] (default: 0)" in help_text
