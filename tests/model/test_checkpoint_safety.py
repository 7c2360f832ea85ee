"""Loading a checkpoint never runs code from it; every unreadable file is one line."""

from __future__ import annotations

import io
import os
import pickle
import random
import zipfile

import numpy as np
import pytest
import torch

import fadnet_nas
from fadnet_nas import CheckpointError, load_checkpoint

from ..helpers import run_cli

SPEC = fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)


class _Payload:
    """What an attacker puts in a .pth: unpickling it calls os.system."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def _evil(tmp_path, name="evil.pth"):
    marker = tmp_path / "pwned"
    path = tmp_path / name
    model = fadnet_nas.build_model(SPEC)
    torch.save({"state_dict": model.state_dict(), "spec": SPEC.to_dict(), "extra": _Payload(marker)}, path)
    return path, marker


def test_a_checkpoint_that_would_run_code_is_refused(tmp_path):
    path, marker = _evil(tmp_path)
    with pytest.raises(CheckpointError, match=r"refused: it holds the Python object posix.system.*load it as trusted"):
        load_checkpoint(fadnet_nas.build_model(SPEC), path)
    assert not marker.exists()


def test_trust_checkpoint_is_the_explicit_unsafe_way(tmp_path):
    path, marker = _evil(tmp_path)
    load_checkpoint(fadnet_nas.build_model(SPEC), path, trust=True)
    assert marker.exists()  # what --trust-checkpoint warns about


@pytest.mark.parametrize("command", ["predict", "evaluate", "train", "train --init"])
def test_no_command_runs_code_from_a_checkpoint(tmp_path, command):
    spec = tmp_path / "tiny.yaml"
    fadnet_nas.dump_spec(SPEC, spec)
    if command.startswith("train"):
        run = tmp_path / "run"
        run.mkdir()
        if command == "train":
            path, marker = _evil(run, "last.pth")
            source = ["--resume"]
        else:
            path, marker = _evil(tmp_path)
            source = ["--init", str(path)]
        args = ["--spec", str(spec), "--out", str(run), *source, "--device", "cpu", "--height", "64", "--width", "128",
                "--steps", "1", "--val-samples", "0", "--data", "synthetic:2"]
        command = "train"
    else:
        path, marker = _evil(tmp_path)
        args = ["--spec", str(spec), "--weights", str(path), "--device", "cpu"]
        if command == "predict":
            import cv2
            for side in ("l", "r"):
                cv2.imwrite(str(tmp_path / f"{side}.png"), np.zeros((64, 128, 3), np.uint8))
            args += [str(tmp_path / "l.png"), str(tmp_path / "r.png"), "-o", str(tmp_path / "d.png")]
        else:
            args += ["--data", "synthetic:1", "--height", "64", "--width", "128"]
    result = run_cli(f"fadnet_nas.{command}", *args)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "refused" in result.stderr and "Traceback" not in result.stderr
    assert not marker.exists()


def test_a_checkpoint_in_the_released_layout_loads_safely(tmp_path):
    model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    optimizer = torch.optim.Adam(model.parameters(), amsgrad=True)
    released = {"epoch": 12, "arch": "fadnet", "best_EPE": 1.83,
                "state_dict": {f"module.{k}": v for k, v in model.state_dict().items()},
                "optimizer": optimizer.state_dict()}
    path = tmp_path / "fadnet-t.pth"
    torch.save(released, path)
    target = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    assert load_checkpoint(target, path)["epoch"] == 12
    for name, tensor in model.state_dict().items():
        assert torch.equal(tensor, target.state_dict()[name])


def _missing_module_pickle() -> bytes:
    return b"\x80\x04\x95\x1c\x00\x00\x00\x00\x00\x00\x00\x8c\x0cnot_a_module\x94\x8c\x05Thing\x94\x93\x94)\x81\x94."


def test_any_corrupt_file_is_a_one_line_checkpoint_error(tmp_path):
    good = io.BytesIO()
    torch.save(fadnet_nas.build_model(SPEC).state_dict(), good)
    rng = random.Random(0)
    blobs = [bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 4096))) for _ in range(60)]
    blobs += [good.getvalue()[:n] for n in (10, 100, 1000, len(good.getvalue()) // 2)]  # truncated
    blobs += [_missing_module_pickle(), pickle.dumps([1, 2, 3]), b"PK\x03\x04" + b"\x00" * 100]
    zipped = io.BytesIO()
    with zipfile.ZipFile(zipped, "w") as z:
        z.writestr("archive/data.pkl", b"garbage")
    blobs.append(zipped.getvalue())
    model = fadnet_nas.build_model(SPEC)
    for i, blob in enumerate(blobs):
        path = tmp_path / f"junk{i}.pth"
        path.write_bytes(blob)
        with pytest.raises(CheckpointError) as info:
            load_checkpoint(model, path)
        assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value), i
