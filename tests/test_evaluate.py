"""python -m fadnet_nas.evaluate: a broken model never scores well; bad counts are one line."""

from __future__ import annotations

import json
import math

import numpy as np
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


@pytest.mark.parametrize("value, message", [
    (float("nan"), "sceneflow: no pixel of the pairs scored has valid ground truth below max_disp 192; nothing to score"),
    (float("inf"), "sceneflow: no pixel of the pairs scored has valid ground truth below max_disp 192"),
    (500.0, "sceneflow: no pixel of the pairs scored has valid ground truth below max_disp 192"),  # SceneFlow drops >= max_disp
    (-3.0, "pixel(s) of negative disparity (down to -3)"),
])
def test_ground_truth_with_nothing_to_score_is_one_line_exit_2_not_nan(tmp_path, nan_weights, value, message, capsys):
    from fadnet_nas import cli, evaluate

    from .data.test_readers import make_sceneflow

    make_sceneflow(tmp_path / "sf")
    for pfm in (tmp_path / "sf").rglob("*.pfm"):
        fadnet_nas.data.write_pfm(pfm, np.full((8, 12), value, np.float32))
    status = cli.run(evaluate.main, [*nan_weights, "--data", f"sceneflow:{tmp_path / 'sf'}", "--split", "all", "--json",
                                     "--no-progress"])
    out, err = capsys.readouterr()
    assert status == 2 and out == "" and err.count("\n") == 1 and message in err, err


def test_a_data_set_that_calls_nan_ground_truth_valid_is_refused():
    from fadnet_nas.errors import DataError
    from fadnet_nas.evaluation import evaluate

    class Zero(torch.nn.Module):
        def forward(self, left, right):
            return torch.zeros(left.shape[0], 1, *left.shape[2:])

    sample = {"left": torch.zeros(3, 64, 64), "right": torch.zeros(3, 64, 64), "name": "odd/0",
              "disparity": torch.full((1, 64, 64), float("nan")), "valid": torch.ones(1, 64, 64, dtype=torch.bool)}
    sample["nonocc"] = sample["valid"]
    with pytest.raises(DataError, match="sample odd/0: its valid ground truth holds NaN"):
        evaluate(Zero(), [sample], "custom")


def _pair(name: str, height: int, width: int, value: float, seed: int) -> dict:
    g = torch.Generator().manual_seed(seed)
    sample = {"left": torch.rand(3, height, width, generator=g), "right": torch.rand(3, height, width, generator=g),
              "name": name, "disparity": torch.rand(1, height, width, generator=g) * value,
              "valid": torch.rand(1, height, width, generator=g) > 0.2}
    sample["nonocc"] = sample["valid"] & (torch.rand(1, height, width, generator=g) > 0.3)
    return sample


@pytest.mark.parametrize("batch_size", [2, 3, 8])
def test_batched_evaluation_scores_as_one_pair_at_a_time_and_groups_pairs_of_one_size(batch_size):
    from fadnet_nas.errors import DataError
    from fadnet_nas.evaluation import evaluate

    class Shapes(torch.nn.Module):  # a per-pair prediction; records the batches it saw
        def __init__(self):
            super().__init__()
            self.seen = []

        def forward(self, left, right):
            self.seen.append(tuple(left.shape))
            return (left - right).mean(1, keepdim=True).abs() * 20

    # two sizes, interleaved as a real data set can have them
    pairs = [_pair(f"p/{i}", *((64, 128) if i in (0, 1, 2, 5, 6) else (64, 64)), 30.0, i) for i in range(7)]
    one, many = Shapes(), Shapes()
    single, batched = evaluate(one, pairs, "custom"), evaluate(many, pairs, "custom", batch_size=batch_size)
    for a, b in ((single.all, batched.all), (single.noc, batched.noc)):
        assert a.num_images == b.num_images == 7
        for metric in ("epe", "d1_all", "bad_1", "rms"):
            assert getattr(b, metric) == pytest.approx(getattr(a, metric), rel=1e-6)
    assert all(s[0] == 1 for s in one.seen)
    assert sum(s[0] for s in many.seen) == 7 and max(s[0] for s in many.seen) <= batch_size
    # no batch mixes sizes: runs of one size are split where the size changes
    assert len(many.seen) >= 3 and all(s[2:] in ((64, 128), (64, 64)) for s in many.seen)
    # a bad pair inside a batch is named, not the batch's first
    pairs[2]["disparity"][0, 0, 0], pairs[2]["valid"][0, 0, 0] = float("nan"), True
    with pytest.raises(DataError, match="sample p/2: its valid ground truth holds NaN"):
        evaluate(many, pairs, "custom", batch_size=batch_size)
    with pytest.raises(ValueError, match="batch_size"):
        evaluate(many, pairs, "custom", batch_size=0)
