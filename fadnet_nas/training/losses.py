"""The multi-scale disparity loss of FADNet++.

Each of the seven outputs (full resolution … 1/64) is compared with the ground truth
average-pooled to that scale; values stay in full-resolution pixels. Pooling is masked: only
valid pixels contribute, so sparse ground truth (KITTI) is not dragged towards zero; for dense
ground truth this is plain average pooling, as in the paper's code. The per-scale term is a
smooth L1 over pixels with ``0 < gt < max_disp``; the weights change per training round.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor


def pool_ground_truth(disparity: Tensor, valid: Tensor, factor: int) -> tuple[Tensor, Tensor]:
    """Ground truth and validity at ``1/factor``: masked average pooling, values unscaled."""
    if factor == 1:
        return disparity, valid
    weight = F.avg_pool2d(valid.to(disparity.dtype), factor)
    total = F.avg_pool2d(torch.where(valid, disparity, torch.zeros_like(disparity)), factor)
    pooled = total / weight.clamp_min(1e-12)
    return pooled, weight > 0


def multiscale_loss(outputs: Sequence[Tensor], disparity: Tensor, valid: Tensor, weights: Sequence[float],
                    max_disp: float, pooled: dict[int, tuple[Tensor, Tensor]] | None = None) -> Tensor:
    """Weighted sum over scales of smooth L1 on valid pixels (``0 < gt < max_disp``).

    ``outputs[s]`` is the prediction at ``1/2**s``; scales whose weight is 0 are skipped.
    ``pooled`` caches the ground truth and mask of each scale between calls on the same batch.
    """
    if len(weights) != len(outputs):
        raise ValueError(f"{len(weights)} loss weights for {len(outputs)} outputs")
    pooled = {} if pooled is None else pooled
    total = outputs[0].new_zeros(())
    for output, weight in zip(outputs, weights):
        if weight == 0:
            continue
        factor = disparity.shape[-1] // output.shape[-1]
        if factor not in pooled:
            gt, ok = pool_ground_truth(disparity, valid, factor)
            pooled[factor] = gt, ok & (gt > 0) & (gt < max_disp)
        gt, mask = pooled[factor]
        if mask.any():
            total = total + weight * F.smooth_l1_loss(output[mask], gt[mask], reduction="mean")
    return total


def fadnet_loss(rbnetc_outputs: Sequence[Tensor], final_outputs: Sequence[Tensor], disparity: Tensor,
                valid: Tensor, weights: Sequence[float], max_disp: float) -> Tensor:
    """The loss is applied to both networks' seven outputs and summed (the pooled ground truth computed once)."""
    pooled: dict[int, tuple[Tensor, Tensor]] = {}
    return (multiscale_loss(rbnetc_outputs, disparity, valid, weights, max_disp, pooled)
            + multiscale_loss(final_outputs, disparity, valid, weights, max_disp, pooled))
