"""python -m fadnet_nas.predict on hostile input: unwritable outputs, huge pairs, other run sizes."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

import fadnet_nas
from fadnet_nas.model.inference import predict_pair

from .helpers import run_cli

SPEC = fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)


@pytest.fixture
def setup(tmp_path):
    spec = tmp_path / "tiny.yaml"
    fadnet_nas.dump_spec(SPEC, spec)
    fadnet_nas.save_checkpoint(tmp_path / "w.pth", fadnet_nas.build_model(SPEC))
    for side in ("l", "r"):
        cv2.imwrite(str(tmp_path / f"{side}.png"), np.full((64, 128, 3), 80, np.uint8))
    return tmp_path, ["--spec", str(spec), "--weights", str(tmp_path / "w.pth"), "--device", "cpu"]


def _pair(tmp_path, height, width):
    for side in ("bl", "br"):
        cv2.imwrite(str(tmp_path / f"{side}.png"), np.zeros((height, width, 3), np.uint8))
    return [str(tmp_path / "bl.png"), str(tmp_path / "br.png")]


@pytest.mark.parametrize("out, message", [
    ("{tmp}/file/d.png", "--out {tmp}/file/d.png: cannot write there"),  # (under a file: not even root can)
    ("{tmp}", "is a folder; give a file name"),
])
def test_an_unwritable_output_fails_before_the_model_runs(setup, out, message):
    tmp_path, args = setup
    (tmp_path / "file").write_text("")
    result = run_cli("fadnet_nas.predict", *args, str(tmp_path / "l.png"), str(tmp_path / "r.png"),
                     "-o", out.format(tmp=tmp_path))
    assert result.returncode != 0 and result.stderr.count("\n") == 1 and message.format(tmp=tmp_path) in result.stderr, \
        result.stderr


def test_a_pair_too_large_for_memory_is_refused_unless_the_bound_is_lifted(setup):
    tmp_path, args = setup
    left, right = _pair(tmp_path, 3000, 4000)
    result = run_cli("fadnet_nas.predict", *args, left, right, "-o", str(tmp_path / "d.png"))
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert "running at 4032x3008 is 12.1 MP, more than --max-pixels 6.0 MP" in result.stderr and "--max-pixels 0" in result.stderr
    smaller = run_cli("fadnet_nas.predict", *args, left, right, "-o", str(tmp_path / "d.png"), "--height", "192",
                      "--width", "256", "--json")
    assert smaller.returncode == 0, smaller.stderr
    assert '"width": 4000' in smaller.stdout and (tmp_path / "d.png").is_file()


def test_running_at_another_size_rescales_the_disparity():
    class Constant(torch.nn.Module):  # predicts 10 px everywhere, whatever size it runs at
        def forward(self, left, right):
            return torch.full((left.shape[0], 1, *left.shape[2:]), 10.0)

    image = np.zeros((64, 256, 3), np.uint8)
    full = predict_pair(Constant(), image, image, torch.device("cpu"))
    half = predict_pair(Constant(), image, image, torch.device("cpu"), size=(64, 128))
    assert full.shape == half.shape == (64, 256)
    assert np.allclose(full, 10.0) and np.allclose(half, 20.0)  # 10 px at half width are 20 px at full width
