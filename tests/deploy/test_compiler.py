"""--backend compiled without a C++ compiler is one line that names the compiler and the other backends (issue 28):
refused, not run eagerly in its place, since a latency measured with one backend is not another's."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from fadnet_nas import cli, info
from fadnet_nas.deploy.runtime import check_runtime, compiler_problem
from fadnet_nas.errors import UsageError

from ..helpers import ROOT

INFO = ["--spec", "fadnet-t", "--height", "64", "--width", "128", "--latency", "--device", "cpu", "--backend", "compiled"]


@pytest.mark.parametrize("cxx, problem", [
    ("/nonexistent", "CXX=/nonexistent is not found"),
    ("/bin/false", "CXX=/bin/false does not compile C++"),
    ("no-such-compiler++", "CXX=no-such-compiler++ is not found on PATH"),
])
def test_a_missing_or_broken_compiler_is_named(monkeypatch, cxx, problem):
    monkeypatch.setenv("CXX", cxx)
    assert compiler_problem().startswith(problem)
    with pytest.raises(UsageError, match="choose the eager") as error:
        check_runtime("compiled", "fp32", "cpu")
    assert problem in str(error.value) and "\n" not in str(error.value)
    assert check_runtime("eager", "fp32", "cpu").backend == "eager"  # the other backends do not need one


def test_no_compiler_on_path(monkeypatch, tmp_path):
    monkeypatch.delenv("CXX", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    assert compiler_problem() == "g++ (the default; set CXX to choose another) is not found on PATH"


def test_the_compiler_that_is_here_passes():
    if compiler_problem() is not None:
        pytest.skip(f"no working C++ compiler here: {compiler_problem()}")
    assert check_runtime("compiled", "fp32", "cpu").backend == "compiled"


def test_a_command_says_it_in_one_line(monkeypatch, capsys):
    monkeypatch.setenv("CXX", "/nonexistent")
    assert cli.run(info.main, INFO) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert err.startswith("error: --backend compiled: torch.compile builds C++ and needs a C++ compiler, but "
                          "CXX=/nonexistent is not found; install g++ or set CXX")


def test_as_a_user_runs_it(tmp_path):
    env = {**os.environ, "CXX": "/bin/false", "PYTHONPATH": str(ROOT)}
    result = subprocess.run([sys.executable, "-m", "fadnet_nas.info", *INFO], capture_output=True, text=True, cwd=tmp_path,
                            env=env, timeout=300)
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert "CXX=/bin/false does not compile C++" in result.stderr and result.stdout == ""
