"""Disparity error metrics: EPE, KITTI D1-all, bad-N, RMS, and their aggregation over a data set.

Every metric is computed over a boolean ``mask`` (valid, or non-occluded, ground truth):

* ``epe``: mean absolute disparity error, in pixels.
* ``d1_all``: percent of pixels whose error is > 3 px AND > 5 % of the true disparity (KITTI).
* ``bad(t)``: percent of pixels whose error is > ``t`` px (Middlebury/ETH3D bad 1.0 … 4.0).
* ``rms``: root of the mean squared error, in pixels.

Percentages are in 0..100, as benchmarks report them. A mask with no pixel gives NaN. A
prediction that is not finite (NaN, ±inf) at a scored pixel is an error of +inf there: it counts
as wrong for D1 and every bad-N, and makes EPE and RMS infinite, so a broken model never scores well.

Aggregation over several images has two conventions, chosen explicitly by ``reduction``:
``"image"`` (the default) computes each metric per image and averages over the images that
have at least one masked pixel — what SceneFlow and most stereo papers (and the FADNet++ code,
which averages per-batch means at batch size 1) report; ``"pixel"`` pools all masked pixels of
all images as if they were one image.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
import torch

Reduction = Literal["image", "pixel"]
BAD_THRESHOLDS_PX: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0)
D1_ABSOLUTE_PX = 3.0
D1_RELATIVE = 0.05

ArrayLike = torch.Tensor | np.ndarray


def _tensors(pred: ArrayLike, gt: ArrayLike, mask: ArrayLike) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """float64 prediction and truth and a bool mask, broadcast, on the prediction's device.

    Staying on the prediction's device avoids copying full-size maps off the GPU; float64
    keeps sums over millions of pixels exact enough.
    """
    p = torch.as_tensor(pred).detach()
    g = torch.as_tensor(gt).detach().to(p.device)
    m = torch.as_tensor(mask).detach().to(p.device)
    if m.dtype != torch.bool:
        raise TypeError(f"mask must be boolean, got {m.dtype}")
    # (B, 1, H, W) network outputs next to (B, H, W) ground truth would broadcast to
    # (B, B, H, W); drop the channel axis first.
    p, g, m = (t.squeeze(1) if t.dim() == 4 and t.shape[1] == 1 else t for t in (p, g, m))
    p, g, m = torch.broadcast_tensors(p.double(), g.double(), m)
    return p, g, m


def _abs_error(p: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """``|p - g|``, with +inf wherever the prediction is not finite."""
    return torch.where(torch.isfinite(p), (p - g).abs(), torch.full_like(p, math.inf))


def _masked(pred: ArrayLike, gt: ArrayLike, mask: ArrayLike) -> tuple[torch.Tensor, torch.Tensor]:
    """Absolute errors and true disparities at the masked pixels, as flat tensors."""
    p, g, m = _tensors(pred, gt, mask)
    return _abs_error(p[m], g[m]), g[m].abs()


def d1_outliers(err: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """Where the KITTI D1 rule calls a pixel wrong: error > 3 px and > 5 % of the true disparity."""
    return (err > D1_ABSOLUTE_PX) & (err > D1_RELATIVE * truth.abs())


def _percent(hits: torch.Tensor) -> float:
    return float(hits.double().mean() * 100.0) if hits.numel() else math.nan


def epe(pred: ArrayLike, gt: ArrayLike, mask: ArrayLike) -> float:
    """Mean absolute error (pixels) over ``mask``.

    >>> epe(np.array([1.0, 2.0, 5.0]), np.array([1.5, 2.0, 1.0]), np.array([True, True, False]))
    0.25
    """
    err, _ = _masked(pred, gt, mask)
    return float(err.mean()) if err.numel() else math.nan


def d1_all(pred: ArrayLike, gt: ArrayLike, mask: ArrayLike) -> float:
    """KITTI D1: percent of masked pixels with error > 3 px and > 5 % of the true disparity."""
    err, truth = _masked(pred, gt, mask)
    return _percent(d1_outliers(err, truth))


def bad(pred: ArrayLike, gt: ArrayLike, mask: ArrayLike, threshold: float) -> float:
    """Percent of masked pixels with error > ``threshold`` pixels (bad 1.0, 2.0, 3.0, 4.0)."""
    err, _ = _masked(pred, gt, mask)
    return _percent(err > threshold)


def rms(pred: ArrayLike, gt: ArrayLike, mask: ArrayLike) -> float:
    """Root mean squared error (pixels) over ``mask``."""
    err, _ = _masked(pred, gt, mask)
    return float(err.square().mean().sqrt()) if err.numel() else math.nan


@dataclass(frozen=True)
class StereoMetrics:
    """The metrics of a batch or a data set; percentages in 0..100, errors in pixels."""

    epe: float
    d1_all: float
    bad_1: float
    bad_2: float
    bad_3: float
    bad_4: float
    rms: float
    num_images: int
    num_pixels: int

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


class _Sums:
    """Per-image sums from which both reductions are exact."""

    FIELDS = ("abs", "sq", "d1", "bad_1", "bad_2", "bad_3", "bad_4", "n")

    def __init__(self, pred: ArrayLike, gt: ArrayLike, mask: ArrayLike) -> None:
        p, g, m = _tensors(pred, gt, mask)
        if p.dim() < 2:
            raise ValueError(f"expected (H, W), (B, H, W) or (B, 1, H, W) arrays, got shape {tuple(p.shape)}")
        batch = 1 if p.dim() == 2 else p.shape[0]
        p, g, m = (t.reshape(batch, -1) for t in (p, g, m))
        err = torch.where(m, _abs_error(p, g), torch.zeros((), dtype=p.dtype))
        mf = m.double()
        counts = {
            "abs": err.sum(1),
            "sq": err.square().sum(1),
            "d1": (d1_outliers(err, g).double() * mf).sum(1),
            "n": mf.sum(1),
        }
        for i, threshold in enumerate(BAD_THRESHOLDS_PX, 1):
            counts[f"bad_{i}"] = ((err > threshold).double() * mf).sum(1)
        self.per_image = torch.stack([counts[k] for k in self.FIELDS], dim=1).cpu()  # (B, fields)


def _reduce(per_image: torch.Tensor, reduction: Reduction) -> StereoMetrics:
    if reduction not in ("image", "pixel"):
        raise ValueError(f"reduction must be 'image' or 'pixel', got {reduction!r}")
    index = {k: i for i, k in enumerate(_Sums.FIELDS)}
    n = per_image[:, index["n"]]
    used = per_image[n > 0]
    num_images, num_pixels = int(used.shape[0]), int(n.sum())
    if num_images == 0:
        return StereoMetrics(*([math.nan] * 7), num_images=0, num_pixels=0)
    if reduction == "pixel":
        totals = used.sum(0)
        value = {k: float(totals[index[k]] / totals[index["n"]]) for k in _Sums.FIELDS}
    else:
        ratios = used / used[:, index["n"] : index["n"] + 1]
        value = {k: float(ratios[:, index[k]].mean()) for k in _Sums.FIELDS}
        value["sq"] = float(ratios[:, index["sq"]].sqrt().mean())  # mean of per-image RMS
    return StereoMetrics(
        epe=value["abs"],
        d1_all=value["d1"] * 100.0,
        bad_1=value["bad_1"] * 100.0,
        bad_2=value["bad_2"] * 100.0,
        bad_3=value["bad_3"] * 100.0,
        bad_4=value["bad_4"] * 100.0,
        rms=value["sq"] if reduction == "image" else math.sqrt(value["sq"]),
        num_images=num_images,
        num_pixels=num_pixels,
    )


def stereo_metrics(pred: ArrayLike, gt: ArrayLike, mask: ArrayLike, reduction: Reduction = "image") -> StereoMetrics:
    """All metrics of a batch; ``(H, W)`` is one image, ``(B, H, W)``/``(B, 1, H, W)`` are B.

    ``reduction`` is ``"image"`` (default: per-image metrics averaged over images with a
    masked pixel) or ``"pixel"`` (all masked pixels pooled); see the module docstring.

    >>> gt = torch.full((2, 1, 2, 2), 10.0)
    >>> stereo_metrics(gt + 1.0, gt, gt > 0).epe
    1.0
    """
    return _reduce(_Sums(pred, gt, mask).per_image, reduction)


class MetricAccumulator:
    """Aggregates :func:`stereo_metrics` over a data set, batch by batch, in either reduction.

    >>> acc = MetricAccumulator()
    >>> for pred, gt, mask in []:  # an evaluation loop
    ...     acc.update(pred, gt, mask)
    >>> acc.compute().num_images
    0
    """

    def __init__(self, reduction: Reduction = "image") -> None:
        if reduction not in ("image", "pixel"):
            raise ValueError(f"reduction must be 'image' or 'pixel', got {reduction!r}")
        self.reduction = reduction
        self._parts: list[torch.Tensor] = []

    def update(self, pred: ArrayLike, gt: ArrayLike, mask: ArrayLike) -> StereoMetrics:
        """Add a batch; returns that batch's own metrics (same reduction) for logging."""
        per_image = _Sums(pred, gt, mask).per_image
        self._parts.append(per_image)
        return _reduce(per_image, self.reduction)

    def compute(self) -> StereoMetrics:
        """Metrics over everything added so far."""
        if not self._parts:
            return _reduce(torch.zeros((0, len(_Sums.FIELDS)), dtype=torch.float64), self.reduction)
        return _reduce(torch.cat(self._parts), self.reduction)

    def reset(self) -> None:
        self._parts.clear()

    def __len__(self) -> int:
        return sum(int(p.shape[0]) for p in self._parts)

