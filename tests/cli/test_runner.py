"""How every command ends: exit statuses, one-line errors on stderr, the verb table."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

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


_MANY_CONVOLUTIONS = """
import sys, torch
from fadnet_nas.cli import run

def main(argv):
    x = torch.randn(2, 4, 8, 8)
    convs = [torch.nn.Conv2d(4, c, 3) for c in range(1, 1101)]  # 1,100 shapes: more than oneDNN's default 1,024
    with torch.no_grad():
        for _ in range(2):
            for conv in convs:
                conv(x)
    return 0

sys.exit(run(main) if sys.argv[1] == "command" else main(None))
"""


@pytest.mark.parametrize("how", ["command", "library"])
def test_a_command_keeps_every_onednn_primitive_of_a_run_that_makes_more_than_the_default_1024(how, tmp_path):
    """A supernet's subnets make a few thousand convolution primitives: at oneDNN's default capacity they are made
    again step after step; a command keeps them all, and its second pass over the same shapes makes none (a
    library caller keeps oneDNN's default, and makes every one again)."""
    script = tmp_path / "many.py"
    script.write_text(_MANY_CONVOLUTIONS)
    env = {k: v for k, v in os.environ.items() if not k.endswith("PRIMITIVE_CACHE_CAPACITY")}
    env.update(ONEDNN_VERBOSE="2", OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, str(script), how], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    made, found = out.stdout.count("create:cache_miss"), out.stdout.count("create:cache_hit")
    assert made >= 1100
    assert found == (made if how == "command" else 0)  # the second pass: every primitive found, or none


def test_a_primitive_cache_capacity_the_user_set_wins(monkeypatch):
    from fadnet_nas.cli.runner import prepare_process

    monkeypatch.setenv("ONEDNN_PRIMITIVE_CACHE_CAPACITY", "64")
    prepare_process()
    assert os.environ["ONEDNN_PRIMITIVE_CACHE_CAPACITY"] == "64"
    monkeypatch.delenv("ONEDNN_PRIMITIVE_CACHE_CAPACITY")
    monkeypatch.setenv("DNNL_PRIMITIVE_CACHE_CAPACITY", "64")
    prepare_process()
    assert "ONEDNN_PRIMITIVE_CACHE_CAPACITY" not in os.environ


_REUSE = """
import resource, sys, torch
from fadnet_nas.cli.runner import prepare_process
prepare_process()
faults = []
for _ in range(6):  # what a sandwich step does: many tensors of a few MB, all freed at once at its end
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    tensors = [torch.ones(2 << 20) for _ in range(12)]  # 12 x 8 MB
    del tensors
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(max(faults[2:]))
"""


@pytest.mark.skipif(sys.platform != "linux" or platform.libc_ver()[0] != "glibc", reason="glibc's malloc")
def test_every_command_keeps_freed_memory_for_its_next_allocations(tmp_path):
    script = tmp_path / "reuse.py"
    script.write_text(_REUSE)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_TUNABLES"))}
    out = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    pages = 12 * (8 << 20) // 4096
    # the 96 MB came back from the heap, not as fresh pages (without the setting: every step faults all 24,576 in
    # again); the heap may still grow once by one tensor's 2,048 pages, in the second step or the third
    assert int(out.stdout.strip()) < pages // 4


def test_a_malloc_setting_the_user_made_wins(monkeypatch):
    from fadnet_nas.cli.runner import keep_freed_memory

    for name in ("MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_", "GLIBC_TUNABLES"):
        monkeypatch.setenv(name, "1")
        assert keep_freed_memory() is False
        monkeypatch.delenv(name)
