"""--backend compiled without a C++ compiler is one line that names the compiler and the other backends (issue 28):
refused, not run eagerly in its place, since a latency measured with one backend is not another's."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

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


@pytest.mark.parametrize("env, problem", [
    ({"CXX": "/nonexistent"}, "CXX=/nonexistent is not found; install g++ or set CXX"),
    ({"CXX": "/bin/false"}, "CXX=/bin/false does not compile C++"),
    ({"CXX": "", "PATH": "{empty}"}, "g++ (the default; set CXX to choose another) is not found on PATH"),
])
def test_a_command_says_it_in_one_line(tmp_path, env, problem):
    """As a user runs it, in a process of its own: the compiler check and the kernel library are looked up once per
    process, so a missing compiler set in this one would stay behind for the tests after it."""
    (tmp_path / "empty").mkdir()
    environment = {**os.environ, "PYTHONPATH": str(ROOT), **{k: v.format(empty=tmp_path / "empty") for k, v in env.items()}}
    if not environment["CXX"]:
        del environment["CXX"]
    result = subprocess.run([sys.executable, "-m", "fadnet_nas.info", *INFO], capture_output=True, text=True, cwd=tmp_path,
                            env=environment, timeout=300)
    assert result.returncode == 2 and result.stdout == "" and "Traceback" not in result.stderr
    assert result.stderr.count("\n") == 1, result.stderr
    assert result.stderr.startswith("error: --backend compiled: torch.compile builds C++ and needs a C++ compiler, but ")
    assert problem in result.stderr and "choose the eager (or onnxruntime) backend" in result.stderr
