"""Running a model over a data set and scoring it the way each benchmark does.

Scored pixels: ``all`` = pixels with valid ground truth; ``noc`` = the non-occluded ones
(the data set's mask where it has one, else the same as ``all``). Each data set's registry
entry (:class:`fadnet_nas.data.DatasetEntry`) gives its headline metric and whether ground
truth at or above ``max_disp`` is dropped (SceneFlow and the synthetic set, as the FADNet++
code does); a name outside the registry is scored by EPE on all valid pixels.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, default_collate
from tqdm import tqdm

from ..data import DATASETS
from ..errors import DataError
from .metrics import MetricAccumulator, Reduction, StereoMetrics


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


def _batches(dataset: Dataset, count: int, batch_size: int, workers: int) -> Iterator[dict]:
    """The first ``count`` items of ``dataset`` collated into batches of up to ``batch_size`` consecutive items of one
    size (a batch ends where the next pair's size differs: real data sets mix sizes)."""
    loader = DataLoader(torch.utils.data.Subset(dataset, range(count)), batch_size=None, num_workers=workers)
    group: list[dict] = []
    for item in loader:
        if group and (len(group) == batch_size or item["left"].shape != group[0]["left"].shape):
            yield default_collate(group)
            group = []
        group.append(item)
    if group:
        yield default_collate(group)


def evaluate(model: nn.Module, dataset: Dataset, name: str = "synthetic", device: torch.device | str = "cpu",
             max_disp: float = 192.0, reduction: Reduction = "image", max_samples: int | None = None,
             progress: bool = False, workers: int = 0, batch_size: int = 1) -> EvaluationResult:
    """Eval-mode metrics of ``model`` over ``dataset`` (items from :class:`EvalTransform`).

    ``batch_size``: pairs per forward pass (consecutive pairs of one size); the metrics are per image whatever it is,
    equal up to floating-point summation order.

    >>> # evaluate(model, build_dataset("synthetic:16", "val", EvalTransform()))  # doctest: +SKIP
    """
    entry = DATASETS.get(name)
    (metric, pixels), cap = (entry.headline, entry.cap_max_disp) if entry else (("epe", "all"), False)
    device = torch.device(device)
    was_training = model.training
    model.eval()
    every = MetricAccumulator(reduction)
    nonocc = MetricAccumulator(reduction)
    count = len(dataset) if max_samples is None else min(max_samples, len(dataset))
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    try:
        with torch.inference_mode():
            batches = _batches(dataset, count, batch_size, workers)
            for batch in tqdm(batches, desc=f"eval {name}", disable=not progress, leave=False,
                              total=-(-count // batch_size)):
                left, right = batch["left"].to(device), batch["right"].to(device)
                pred = model(left, right).float().cpu()
                gt = batch["disparity"]
                bad = (batch["valid"] & ~(torch.isfinite(gt) & (gt >= 0))).flatten(1).any(1)  # NaN, inf or < 0 where valid
                if bad.any():
                    raise DataError(f"{name}: sample {batch['name'][int(bad.nonzero()[0])]}: its valid ground truth holds "
                                    "NaN, infinite or negative disparities")
                keep = gt < max_disp if cap else torch.ones_like(gt, dtype=torch.bool)
                every.update(pred, gt, batch["valid"] & keep)
                nonocc.update(pred, gt, batch["nonocc"] & keep)
    finally:
        model.train(was_training)
    return EvaluationResult(name, every.compute(), nonocc.compute(), metric, pixels)


def require_scored_pixels(result: EvaluationResult, max_disp: float) -> EvaluationResult:
    """``result``, or a :class:`~fadnet_nas.errors.DataError` when it scored no pixel (its metrics are NaN then)."""
    entry = DATASETS.get(result.name)
    below = f" below max_disp {max_disp:g}" if entry is not None and entry.cap_max_disp else ""
    for what, metrics in (("valid ground truth", result.all), ("non-occluded valid ground truth", result.noc)):
        if metrics.num_pixels == 0:
            raise DataError(f"{result.name}: no pixel of the pairs scored has {what}{below}; nothing to score (is the "
                            "ground truth all invalid, NaN or another data set's?)")
    return result


def format_results(results: list[EvaluationResult]) -> str:
    """The table ``python -m fadnet_nas.evaluate`` prints: every metric on all and noc pixels, then headlines."""
    head = f"{'data':16} {'pixels':6} {'EPE':>7} {'D1-all':>7} {'bad-1':>7} {'bad-2':>7} {'bad-3':>7} {'bad-4':>7} {'RMS':>7} {'images':>6}"
    lines = [head]
    for r in results:
        for pixels, m in (("all", r.all), ("noc", r.noc)):
            lines.append(f"{r.name:16} {pixels:6} {m.epe:7.3f} {m.d1_all:7.2f} {m.bad_1:7.2f} {m.bad_2:7.2f} "
                         f"{m.bad_3:7.2f} {m.bad_4:7.2f} {m.rms:7.3f} {m.num_images:6d}")
    lines.append("")
    for r in results:
        unit = " px" if r.headline_metric == "epe" else " %"
        lines.append(f"{r.name}: headline {r.headline_metric} on {r.headline_pixels} pixels = {r.headline:.3f}{unit}")
    return "\n".join(lines)
