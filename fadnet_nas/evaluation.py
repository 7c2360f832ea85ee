"""Running a model over a data set and scoring it the way each benchmark does.

Scored pixels: ``all`` = pixels with valid ground truth; ``noc`` = the non-occluded ones
(the data set's mask where it has one, else the same as ``all``). SceneFlow and the synthetic
set also drop ``gt >= max_disp`` as the FADNet++ code does. Each data set has a headline
metric: EPE (SceneFlow, synthetic), D1-all on ``all`` (KITTI), bad-2.0 on ``noc``
(Middlebury), bad-1.0 on ``noc`` (ETH3D).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from .metrics import MetricAccumulator, Reduction, StereoMetrics

#: data set name -> (headline metric, pixel set, drop gt >= max_disp)
HEADLINES: dict[str, tuple[str, str, bool]] = {
    "synthetic": ("epe", "all", True),
    "sceneflow": ("epe", "all", True),
    "sceneflow-finalpass": ("epe", "all", True),
    "kitti2015": ("d1_all", "all", False),
    "kitti2012": ("d1_all", "all", False),
    "middlebury": ("bad_2", "noc", False),
    "middlebury2014": ("bad_2", "noc", False),
    "eth3d": ("bad_1", "noc", False),
}


@dataclass(frozen=True)
class EvaluationResult:
    """Metrics of one data set on ``all`` and ``noc`` pixels, plus its headline figure."""

    name: str
    all: StereoMetrics
    noc: StereoMetrics
    headline_metric: str
    headline_pixels: str

    @property
    def headline(self) -> float:
        return getattr(self.all if self.headline_pixels == "all" else self.noc, self.headline_metric)

    def to_dict(self) -> dict:
        return {"data": self.name, "headline": {"metric": self.headline_metric, "pixels": self.headline_pixels,
                                                "value": self.headline},
                "all": self.all.as_dict(), "noc": self.noc.as_dict()}


def evaluate(model: nn.Module, dataset: Dataset, name: str = "synthetic", device: torch.device | str = "cpu",
             max_disp: float = 192.0, reduction: Reduction = "image", max_samples: int | None = None,
             progress: bool = False, workers: int = 0) -> EvaluationResult:
    """Eval-mode metrics of ``model`` over ``dataset`` (items from :class:`EvalTransform`).

    >>> # evaluate(model, build_dataset("synthetic:16", "val", EvalTransform()))  # doctest: +SKIP
    """
    metric, pixels, cap = HEADLINES.get(name, ("epe", "all", False))
    device = torch.device(device)
    was_training = model.training
    model.eval()
    every = MetricAccumulator(reduction)
    nonocc = MetricAccumulator(reduction)
    count = len(dataset) if max_samples is None else min(max_samples, len(dataset))
    loader = DataLoader(torch.utils.data.Subset(dataset, range(count)), batch_size=1, num_workers=workers)
    try:
        with torch.inference_mode():
            for batch in tqdm(loader, desc=f"eval {name}", disable=not progress, leave=False):
                left, right = batch["left"].to(device), batch["right"].to(device)
                pred = model(left, right).float().cpu()
                gt = batch["disparity"]
                keep = gt < max_disp if cap else torch.ones_like(gt, dtype=torch.bool)
                every.update(pred, gt, batch["valid"] & keep)
                nonocc.update(pred, gt, batch["nonocc"] & keep)
    finally:
        model.train(was_training)
    return EvaluationResult(name, every.compute(), nonocc.compute(), metric, pixels)
