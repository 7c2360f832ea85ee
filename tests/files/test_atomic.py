"""Atomic writes (checkpoints, specs, exports): temp file + rename, with the usual file mode; only regular files
are replaced, symbolic links are written through, and a write that fails (a full disk) leaves no file.

None of these tests writes to a system path: the FIFO, socket, device node, links and the full file system are
made by the test inside its own ``tmp_path``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import stat
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

import fadnet_nas
import fadnet_nas.cli
from fadnet_nas.errors import EXIT_BAD_INPUT, EXIT_FAILURE, OutputError, OutputPathError
from fadnet_nas.files.atomic import atomic_write_text, write_target

from ..helpers import run_cli


def test_atomic_writes_get_the_usual_file_mode(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "new.yaml", "a: 1\n")
        assert (tmp_path / "new.yaml").stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600
        (tmp_path / "kept.yaml").write_text("a: 0\n")
        (tmp_path / "kept.yaml").chmod(0o640)
        atomic_write_text(tmp_path / "kept.yaml", "a: 2\n")
        assert (tmp_path / "kept.yaml").stat().st_mode & 0o777 == 0o640
    finally:
        os.umask(old)


# ---- what stands at the path -------------------------------------------------------------------------------


def _fifo(path: Path) -> None:
    os.mkfifo(path)


def _socket(path: Path) -> None:
    if len(str(path)) > 100:  # AF_UNIX paths are short
        pytest.skip("tmp_path too long for a UNIX socket")
    server = socket.socket(socket.AF_UNIX)
    server.bind(str(path))
    server.close()  # the socket file stays


def _device(path: Path) -> None:
    # a character device node of our own (major 1, minor 3: what /dev/null is), inside tmp_path
    try:
        os.mknod(path, stat.S_IFCHR | 0o600, os.makedev(1, 3))
    except (PermissionError, OSError) as exc:
        pytest.skip(f"cannot make a device node here ({exc})")


def _folder(path: Path) -> None:
    path.mkdir()


KINDS = {"fifo": (_fifo, stat.S_ISFIFO, "is a FIFO"), "socket": (_socket, stat.S_ISSOCK, "is a socket"),
         "device": (_device, stat.S_ISCHR, "is a character device"), "folder": (_folder, stat.S_ISDIR, "is a folder")}


@pytest.mark.parametrize("through_link", [False, True], ids=["direct", "via-symlink"])
@pytest.mark.parametrize("kind", KINDS)
def test_a_path_that_is_not_a_regular_file_is_refused_and_left_alone(tmp_path, kind, through_link):
    make, still, message = KINDS[kind]
    thing = tmp_path / "thing"
    make(thing)
    path = thing
    if through_link:
        path = tmp_path / "link"
        path.symlink_to(thing)
    with pytest.raises(OutputPathError, match=message) as raised:
        atomic_write_text(path, "x: 1\n")
    assert raised.value.exit_status == EXIT_BAD_INPUT and str(thing) in str(raised.value)
    assert still(os.lstat(thing).st_mode)  # not replaced by a regular file
    assert through_link == os.path.islink(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted({"thing", path.name})  # no temporary file left


def test_a_symbolic_link_is_written_through_and_stays_a_link(tmp_path):
    (tmp_path / "real").mkdir()
    target = tmp_path / "real" / "spec.yaml"
    target.write_text("old: 1\n")
    link = tmp_path / "spec.yaml"
    link.symlink_to(Path("real") / "spec.yaml")
    atomic_write_text(link, "new: 2\n")
    assert link.is_symlink() and target.read_text() == "new: 2\n"
    assert [p.name for p in (tmp_path / "real").iterdir()] == ["spec.yaml"]  # the temporary file lived beside the target
    # a link to a file that does not exist yet (in a folder that does) creates it, as open() would
    fresh = tmp_path / "fresh.yaml"
    fresh.symlink_to(tmp_path / "real" / "fresh.yaml")
    atomic_write_text(fresh, "a: 1\n")
    assert fresh.is_symlink() and (tmp_path / "real" / "fresh.yaml").read_text() == "a: 1\n"
    assert write_target(fresh) == (tmp_path / "real" / "fresh.yaml").resolve()


def test_a_link_into_a_missing_folder_is_refused(tmp_path):
    link = tmp_path / "dangling"
    link.symlink_to(tmp_path / "nowhere" / "x.yaml")
    with pytest.raises(OutputPathError, match="whose folder does not exist"):
        atomic_write_text(link, "a: 1\n")
    assert not (tmp_path / "nowhere").exists() and link.is_symlink()


def _one_error_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("command", ["deploy", "profile", "predict"])
def test_commands_refuse_a_fifo_as_output_before_any_work(tmp_path, capsys, command):
    fifo = tmp_path / "out"
    os.mkfifo(fifo)
    args = {
        "deploy": ("fadnet_nas.deploy.__main__", ["--spec", "fadnet-t", "--height", "64", "--width", "512", "-o", str(fifo)]),
        "profile": ("fadnet_nas.profile", ["--name", "x", "-o", str(fifo), "--device", "cpu"]),
        "predict": ("fadnet_nas.predict", ["--spec", "fadnet-t", "--weights", "none.pth", "l.png", "r.png",
                                           "-o", str(tmp_path / "ok.png"), "--pfm", str(fifo)]),
    }[command]
    module = __import__(args[0], fromlist=["main"])
    assert fadnet_nas.cli.run(module.main, args[1]) == EXIT_BAD_INPUT
    line = _one_error_line(capsys.readouterr().err)
    assert f"{fifo}: is a FIFO, not a regular file" in line
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


# ---- a full disk -------------------------------------------------------------------------------------------


@pytest.fixture
def full_folder(tmp_path):
    """A folder on a tiny tmpfs that the test fills up (needs the right to mount: root; skipped otherwise)."""
    folder = tmp_path / "full"
    folder.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k,mode=0700", "tmpfs", str(folder)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {(mounted.stderr or '').strip() or mounted.returncode}")
    try:
        with open(folder / "filler", "wb", buffering=0) as filler, contextlib.suppress(OSError):
            while True:
                filler.write(b"\0" * 4096)
        yield folder
    finally:
        if subprocess.run(["umount", str(folder)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(folder)], capture_output=True)


def _writers(tiny_spec):
    from fadnet_nas.data.pfm import write_pfm
    from fadnet_nas.deploy.onnx import export_onnx
    from fadnet_nas.evaluation.visualize import write_png
    from fadnet_nas.model.checkpoint import save_checkpoint
    from fadnet_nas.spec import dump_spec
    from fadnet_nas.training.curve import plot_learning_curve
    from fadnet_nas.training.schedule import dump_schedule, load_schedule

    model = fadnet_nas.build_model(tiny_spec).eval()
    point = {"round": 1, "epoch": 1, "global_step": 1, "train_epe": 3.0, "val_epe": 2.5}
    return {
        "spec.yaml": lambda p: dump_spec(tiny_spec, p),
        "schedule.yaml": lambda p: dump_schedule(load_schedule("synthetic"), p),
        "summary.json": lambda p: atomic_write_text(p, json.dumps({"rounds": [1, 2, 3]}) + "\n"),
        "metrics.csv": lambda p: atomic_write_text(p, "round,epe\n1,2.5\n"),
        "disparity.pfm": lambda p: write_pfm(p, np.ones((16, 32), np.float32)),
        "disparity.png": lambda p: write_png(p, np.full((16, 32), 7, np.uint16)),
        "curve.png": lambda p: plot_learning_curve(p, [point], [point], None, title="t"),
        "last.pth": lambda p: save_checkpoint(p, model),
        "model.onnx": lambda p: export_onnx(model, p, 64, 128),
    }


FORMATS = ["spec.yaml", "schedule.yaml", "summary.json", "metrics.csv", "disparity.pfm", "disparity.png", "curve.png",
           "last.pth", "model.onnx"]


@pytest.mark.parametrize("name", FORMATS)
def test_a_full_disk_is_an_error_and_leaves_no_file(full_folder, tiny_spec, name):
    write = _writers(tiny_spec)[name]
    with pytest.raises(OutputError) as raised:
        write(full_folder / name)
    assert raised.value.exit_status == EXIT_FAILURE
    assert str(full_folder) in str(raised.value) and name in str(raised.value)
    assert sorted(p.name for p in full_folder.iterdir()) == ["filler"]  # no partial file, no temporary file


@pytest.mark.parametrize("name", FORMATS)
def test_a_failed_fsync_is_an_error_and_leaves_the_old_file(tmp_path, tiny_spec, monkeypatch, name):
    # where mounting a full file system is not allowed this still checks every writer; it also checks that
    # the file already there survives
    write = _writers(tiny_spec)[name]
    (tmp_path / name).write_bytes(b"old")

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OutputError, match="No space left on device"):
        write(tmp_path / name)
    assert (tmp_path / name).read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == [name]


def test_deploy_onto_a_full_disk_is_one_line_exit_1_and_no_file(full_folder):
    result = run_cli("fadnet_nas.deploy", "--spec", "fadnet-t", "--height", "64", "--width", "128",
                     "-o", str(full_folder / "x.onnx"))
    assert result.returncode == EXIT_FAILURE
    assert f"{full_folder}: cannot write x.onnx (No space left on device)" in _one_error_line(result.stderr)
    assert sorted(p.name for p in full_folder.iterdir()) == ["filler"]


def test_torch_save_onto_a_full_disk_keeps_no_partial_checkpoint(full_folder):
    from fadnet_nas.files import atomic_save

    with pytest.raises(OutputError, match="cannot write big.pth"):
        atomic_save(full_folder / "big.pth", lambda f: torch.save(torch.zeros(100_000), f))
    assert sorted(p.name for p in full_folder.iterdir()) == ["filler"]
