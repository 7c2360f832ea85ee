"""The best constant guess: the floor a disparity network must beat to have learned to match.

A network that predicts one typical disparity everywhere, whatever the images show, scores
the EPE of a constant map. The best such constant (for absolute error) is the median of the
scored ground-truth pixels. A validation EPE at or above that figure means the model has
learnt the data's typical disparity, not stereo matching; training reports it beside
validation EPE, and the search beside its accuracy estimates.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.utils.data import Dataset

from ..data import DATASETS
from .scoring import evaluate


@dataclass(frozen=True)
class ConstantGuess:
    """The constant (pixels) and the EPE it scores on the data set it was computed from."""

    value: float
    epe: float


class ConstantDisparity(nn.Module):
    """A "model" that predicts ``value`` at every pixel."""

    def __init__(self, value: float) -> None:
        super().__init__()
        self.value = float(value)

    def forward(self, left: Tensor, right: Tensor) -> Tensor:
        return torch.full((left.shape[0], 1, *left.shape[2:]), self.value, dtype=left.dtype, device=left.device)


def constant_guess(dataset: Dataset, name: str = "synthetic", max_disp: float = 192.0,
                   max_samples: int | None = None) -> ConstantGuess:
    """The median disparity of the scored pixels of ``dataset`` (items from ``EvalTransform``) and its EPE.

    Pixels are those :func:`~fadnet_nas.evaluation.evaluate` scores on "all": valid, and below
    ``max_disp`` where the data set caps it.
    """
    entry = DATASETS.get(name)
    cap = entry.cap_max_disp if entry else False
    count = len(dataset) if max_samples is None else min(max_samples, len(dataset))
    values = []
    for i in range(count):
        item = dataset[i]
        gt = torch.as_tensor(item["disparity"])
        keep = torch.as_tensor(item["valid"]).bool()
        if cap:
            keep &= gt < max_disp
        values.append(gt[keep].flatten())
    pixels = torch.cat(values) if values else torch.zeros(0)
    median = float(pixels.median()) if pixels.numel() else 0.0
    result = evaluate(ConstantDisparity(median), dataset, name, "cpu", max_disp, max_samples=count)
    return ConstantGuess(median, float(result.all.epe))
