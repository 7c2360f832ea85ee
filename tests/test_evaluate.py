"""python -m fadnet_nas.evaluate: a broken model never scores well; bad counts are one line."""

from __future__ import annotations

import json
import math

import pytest
import torch

import fadnet_nas

from .helpers import run_cli

SPEC = fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)


@pytest.fixture
def nan_weights(tmp_path):
    spec = tmp_path / "tiny.yaml"
    fadnet_nas.dump_spec(SPEC, spec)
    model = fadnet_nas.build_model(SPEC)
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.fill_(float("nan"))
    fadnet_nas.save_checkpoint(tmp_path / "nan.pth", model)
    return ["--spec", str(spec), "--weights", str(tmp_path / "nan.pth"), "--device", "cpu"]


def test_non_finite_predictions_score_as_wrong_everywhere(nan_weights):
    result = run_cli("fadnet_nas.evaluate", *nan_weights, "--data", "synthetic:2", "--height", "64", "--width", "128",
                     "--json")
    assert result.returncode == 0, result.stderr
    scores = json.loads(result.stdout)[0]
    for pixels in ("all", "noc"):
        metrics = scores[pixels]
        assert math.isinf(metrics["epe"]) and math.isinf(metrics["rms"])
        assert metrics["d1_all"] == metrics["bad_1"] == metrics["bad_4"] == 100.0


@pytest.mark.parametrize("count", ["0", "-1"])
def test_max_samples_must_be_positive(nan_weights, count):
    result = run_cli("fadnet_nas.evaluate", *nan_weights, "--max-samples", count)
    assert result.returncode == 2 and result.stderr == f"error: --max-samples: must be at least 1, got {count}\n"


@pytest.mark.parametrize("args, message", [
    (["--synthetic-size", "10x10"], "error: --synthetic-size: height and width must be multiples of 64, got 10x10"),
    (["--synthetic-size", "big"], "error: --synthetic-size: expected HEIGHTxWIDTH such as 384x768, got 'big'"),
    (["--height", "100", "--width", "128"], "error: --height/--width: height and width must be multiples of 64"),
])
def test_size_errors_name_the_option_that_was_given(nan_weights, args, message):
    result = run_cli("fadnet_nas.evaluate", *nan_weights, *args)
    assert result.returncode == 2 and result.stderr.strip().splitlines()[-1].startswith(message), result.stderr
