"""The best constant guess: the median of the scored pixels, and no other constant does better."""

from __future__ import annotations

import torch

from fadnet_nas.data import EvalTransform, SyntheticConfig, build_dataset
from fadnet_nas.evaluation import ConstantDisparity, constant_guess, evaluate


def test_the_constant_guess_is_the_median_and_beats_nearby_constants() -> None:
    val = build_dataset("synthetic:3", "val", EvalTransform(), synthetic=SyntheticConfig(64, 128))
    guess = constant_guess(val, "synthetic", 192.0)
    pixels = torch.cat([val[i]["disparity"].flatten() for i in range(3)])
    assert abs(guess.value - float(pixels.median())) < 1e-6
    for other in (guess.value - 2.0, guess.value + 2.0, float(pixels.mean())):
        assert evaluate(ConstantDisparity(other), val, "synthetic").all.epe >= guess.epe - 0.05
    assert guess.epe == evaluate(ConstantDisparity(guess.value), val, "synthetic").all.epe
