"""Disparity metrics on tiny arrays whose answers are worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from fadnet_nas.evaluation.metrics import MetricAccumulator, bad, d1_all, epe, rms, stereo_metrics

# Errors 1, 4, 0, 5 against ground truth 10, 20, 40, 1.
GT = np.array([[10.0, 20.0], [40.0, 1.0]])
PRED = np.array([[11.0, 24.0], [40.0, 6.0]])
ALL = np.ones((2, 2), dtype=bool)


def test_single_metrics_by_hand() -> None:
    assert epe(PRED, GT, ALL) == pytest.approx(2.5)
    assert rms(PRED, GT, ALL) == pytest.approx(math.sqrt((1 + 16 + 0 + 25) / 4))
    # D1: 4 px on 20 (> 3 and > 1.0) and 5 px on 1 count; 1 px does not.
    assert d1_all(PRED, GT, ALL) == pytest.approx(50.0)
    assert bad(PRED, GT, ALL, 1.0) == pytest.approx(50.0)  # an error of exactly 1.0 is not > 1.0
    assert bad(PRED, GT, ALL, 4.0) == pytest.approx(25.0)
    assert bad(PRED, GT, ALL, 0.5) == pytest.approx(75.0)


def test_d1_needs_both_the_absolute_and_the_relative_error() -> None:
    gt = torch.tensor([100.0, 100.0, 10.0])
    pred = torch.tensor([104.0, 106.0, 13.5])  # 4 px = 4 % (no), 6 px = 6 % (yes), 3.5 px = 35 % (yes)
    assert d1_all(pred, gt, torch.ones(3, dtype=torch.bool)) == pytest.approx(200.0 / 3)


def test_mask_selects_pixels_and_empty_mask_is_nan() -> None:
    mask = np.array([[True, False], [True, False]])
    assert epe(PRED, GT, mask) == pytest.approx(0.5)
    assert d1_all(PRED, GT, mask) == 0.0
    assert math.isnan(epe(PRED, GT, np.zeros((2, 2), dtype=bool)))
    with pytest.raises(TypeError):
        epe(PRED, GT, np.ones((2, 2)))  # a float "mask" is a bug, not a selection


def test_batch_reductions_differ_as_defined() -> None:
    # Image 0: one masked pixel with error 2. Image 1: three masked pixels with error 1.
    gt = torch.full((2, 1, 2, 2), 10.0)
    pred = gt.clone()
    mask = torch.zeros((2, 1, 2, 2), dtype=torch.bool)
    pred[0, 0, 0, 0], mask[0, 0, 0, 0] = 12.0, True
    pred[1] += 1.0
    mask[1, 0, :, :] = True
    mask[1, 0, 1, 1] = False
    per_image = stereo_metrics(pred, gt, mask)  # default: "image"
    pooled = stereo_metrics(pred, gt, mask, reduction="pixel")
    assert per_image.epe == pytest.approx((2 + 1) / 2)
    assert pooled.epe == pytest.approx((2 + 3) / 4)
    assert per_image.rms == pytest.approx((2 + 1) / 2)
    assert pooled.rms == pytest.approx(math.sqrt((4 + 3) / 4))
    assert per_image.bad_1 == pytest.approx(50.0)  # 100 % in image 0, 0 % in image 1
    assert pooled.bad_1 == pytest.approx(25.0)
    assert (per_image.num_images, per_image.num_pixels) == (2, 4)


def test_channel_axis_does_not_broadcast_across_the_batch() -> None:
    gt = torch.tensor([[[1.0]], [[2.0]]])  # (B=2, H=1, W=1)
    pred = gt[:, None] + torch.tensor([1.0, 3.0])[:, None, None, None]  # (B, 1, H, W)
    result = stereo_metrics(pred, gt, gt > 0, reduction="pixel")
    assert result.epe == pytest.approx(2.0) and result.num_pixels == 2


def test_images_without_masked_pixels_are_left_out_of_the_average() -> None:
    gt = np.full((2, 3, 3), 5.0)
    pred = gt + 2.0
    mask = np.zeros_like(gt, dtype=bool)
    mask[0] = True
    result = stereo_metrics(pred, gt, mask)
    assert result.epe == pytest.approx(2.0) and result.num_images == 1
    empty = stereo_metrics(pred, gt, np.zeros_like(mask))
    assert math.isnan(empty.epe) and empty.num_images == 0


@pytest.mark.parametrize("reduction", ["image", "pixel"])
def test_accumulator_matches_one_big_batch(reduction: str) -> None:
    rng = np.random.default_rng(1)
    gt = rng.uniform(1, 50, size=(5, 1, 4, 6))
    pred = gt + rng.normal(0, 3, size=gt.shape)
    mask = rng.random(gt.shape) > 0.3
    acc = MetricAccumulator(reduction)
    for start in (0, 2, 3):
        stop = {0: 2, 2: 3, 3: 5}[start]
        acc.update(pred[start:stop], gt[start:stop], mask[start:stop])
    whole = stereo_metrics(pred, gt, mask, reduction=reduction)
    got = acc.compute()
    assert len(acc) == 5
    for key, value in whole.as_dict().items():
        assert getattr(got, key) == pytest.approx(value)
    acc.reset()
    assert acc.compute().num_images == 0


def test_unknown_reduction_is_rejected() -> None:
    with pytest.raises(ValueError):
        stereo_metrics(PRED, GT, ALL, reduction="mean")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        MetricAccumulator("batch")  # type: ignore[arg-type]


@pytest.mark.parametrize("broken", [float("nan"), float("inf"), -float("inf")])
def test_a_non_finite_prediction_is_an_error_of_infinity(broken):
    gt = torch.full((1, 1, 2, 2), 10.0)
    pred = gt.clone()
    pred[..., 0, 0] = broken
    mask = torch.ones_like(gt, dtype=torch.bool)
    for reduction in ("image", "pixel"):
        m = stereo_metrics(pred, gt, mask, reduction)
        assert math.isinf(m.epe) and math.isinf(m.rms)
        assert m.d1_all == m.bad_1 == m.bad_4 == 25.0  # the one broken pixel of four is wrong, never right
    assert math.isinf(epe(pred, gt, mask)) and math.isinf(rms(pred, gt, mask))
    assert d1_all(pred, gt, mask) == 25.0 and bad(pred, gt, mask, 1.0) == 25.0
    masked_out = mask.clone()
    masked_out[..., 0, 0] = False  # where nothing is scored, a broken prediction changes nothing
    assert stereo_metrics(pred, gt, masked_out).epe == 0.0
