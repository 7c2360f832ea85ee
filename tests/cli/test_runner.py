"""How every command ends: exit statuses, one-line errors on stderr, the verb table."""

from __future__ import annotations

import json

import pytest

from fadnet_nas.cli import VERBS, run
from fadnet_nas.errors import (
    CheckpointError,
    CorruptSampleError,
    DataError,
    FadnetError,
    NoFeasibleCandidate,
    ProfileError,
    SearchError,
    SpecError,
    TrainingError,
    UsageError,
)

from ..helpers import run_cli


@pytest.mark.parametrize("error, status", [
    (UsageError, 2), (SpecError, 2), (ProfileError, 2), (CheckpointError, 2), (DataError, 2), (CorruptSampleError, 2),
    (TrainingError, 1), (SearchError, 1), (NoFeasibleCandidate, 1),
])
def test_each_error_carries_its_exit_status_and_prints_one_line_on_stderr(error, status, capsys):
    def main(argv):
        raise error("something\nwent wrong")

    assert issubclass(error, FadnetError)
    assert run(main, []) == status
    out, err = capsys.readouterr()
    assert out == "" and err == "error: something went wrong\n"


def test_ctrl_c_is_exit_status_130(capsys):
    def main(argv):
        raise KeyboardInterrupt

    assert run(main, []) == 130
    assert capsys.readouterr().err == "interrupted\n"


def test_python_m_fadnet_nas_lists_and_runs_the_verbs():
    listing = run_cli("fadnet_nas")
    assert listing.returncode == 2 and all(verb in listing.stdout for verb in VERBS)
    assert run_cli("fadnet_nas", "--help").returncode == 0
    unknown = run_cli("fadnet_nas", "trian")
    assert unknown.returncode == 2 and unknown.stderr.startswith("error: unknown command 'trian'")
    info = run_cli("fadnet_nas", "info", "--spec", "fadnet-t", "--height", "64", "--width", "128", "--json")
    assert info.returncode == 0, info.stderr
    assert json.loads(info.stdout)["run_input"] == [64, 128]


def test_a_usage_error_is_one_line_and_its_status_is_returned(capsys):
    from fadnet_nas import info

    assert run(info.main, ["--spec", "fadnet-t", "--repeats", "many"]) == 2
    assert capsys.readouterr().err == "error: --repeats: expected an integer, got 'many'\n"
    assert run(info.main, []) == 2
    assert capsys.readouterr().err == "error: the following arguments are required: --spec\n"
    assert run(info.main, ["--help"]) == 0
    assert "usage: python -m fadnet_nas.info" in capsys.readouterr().out
