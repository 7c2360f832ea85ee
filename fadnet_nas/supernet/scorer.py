"""Scoring a subnet of a trained supernet: slice, recalibrate BN, validation EPE.

BN running statistics are not shared meaningfully between widths, so every subnet gets its own:
reset, then a cumulative average over a fixed set of training batches (the same batches for every
candidate, in train-mode forward passes without gradients), then eval-mode validation. The score is
a deterministic function of (supernet weights, spec, calibration and validation sets): the search's
cache by content hash stays sound.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor, nn
from torch.utils.data import Dataset

from ..data import TrainTransform
from ..deploy.runtime import Runtime, prepare
from ..evaluation import evaluate
from ..training.batches import mix_seed
from .slicing import Supernet


def calibration_batches(train_data: Dataset, crop: tuple[int, int], batches: int, batch_size: int,
                        seed: int = 0) -> list[tuple[Tensor, Tensor]]:
    """``batches`` fixed training batches (left, right) without colour jitter: the BN calibration set.

    A curriculum's samples are those of its last stage (what indexing it gives, and what validation uses).
    """
    out = []
    for b in range(batches):
        items = []
        for s in range(batch_size):
            index = mix_seed(seed, 0xCA11B, b, s) % len(train_data)
            generator = torch.Generator().manual_seed(mix_seed(seed, 0xCA11B, b, s, 1))
            items.append(TrainTransform(crop, None, generator)(train_data[int(index)]))
        out.append((torch.stack([i["left"] for i in items]), torch.stack([i["right"] for i in items])))
    return out


def recalibrate_bn(model: nn.Module, batches: list[tuple[Tensor, Tensor]], device: torch.device | str = "cpu") -> nn.Module:
    """Reset every BatchNorm's running statistics and re-estimate them on ``batches`` (cumulative mean)."""
    norms = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    momenta = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # None: cumulative moving average, every batch weighs the same
    was_training = model.training
    model.train()
    try:
        with torch.no_grad():
            for left, right in batches:
                model(left.to(device), right.to(device))
    finally:
        for m, momentum in zip(norms, momenta):
            m.momentum = momentum
        model.train(was_training)
    return model


class CachedDataset(Dataset):
    """``dataset``'s items, each made once and then kept: a search scores every candidate on the same validation pairs,
    and a generated pair costs more to make than a small subnet's forward pass (about 1 MB a pair at 128x256)."""

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset
        self._items: dict[int, object] = {}

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> object:
        if index not in self._items:
            self._items[index] = self.dataset[index]
        return self._items[index]


#: the scorer's validation pairs per forward pass
SCORE_BATCH = 8


@dataclass
class SupernetScorer:
    """Validation EPE of any (E, D) a supernet covers; ``score(spec)`` is what the search calls."""

    supernet: Supernet
    val_data: Dataset
    calibration: list[tuple[Tensor, Tensor]]
    data_name: str = "synthetic"
    device: str = "cpu"
    val_samples: int | None = None
    cache: dict[tuple[int, int, str], float] = field(default_factory=dict)
    #: validation pairs per forward pass: 8 of the synthetic 128x256 pairs run 1.7-1.9x faster a pair than one at a
    #: time on a 2-core CPU (E1/D1 and E4/D3); the EPE is per image, equal up to summation order
    batch_size: int = SCORE_BATCH

    def subnet(self, encoder_ratio: int, decoder_ratio: int, name: str | None = None) -> nn.Module:
        """The extracted subnet with recalibrated BN statistics, in eval mode."""
        model = self.supernet.extract(encoder_ratio, decoder_ratio, name).to(self.device)
        return recalibrate_bn(model, self.calibration, self.device).eval()

    def score_ratios(self, encoder_ratio: int, decoder_ratio: int, precision: str = "fp32") -> float:
        """Validation EPE of subnet (E, D), run in ``precision`` (eager PyTorch)."""
        key = (encoder_ratio, decoder_ratio, precision)
        if key not in self.cache:
            model = self.subnet(encoder_ratio, decoder_ratio)
            if precision != "fp32":
                model = prepare(model, Runtime("eager", precision), self.device)
            result = evaluate(model, self.val_data, self.data_name, self.device, self.supernet.spec.max_disp,
                              max_samples=self.val_samples, batch_size=self.batch_size)
            self.cache[key] = float(result.all.epe)
        return self.cache[key]
