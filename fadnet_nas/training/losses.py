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


def _pooled_pyramid(disparity: Tensor, valid: Tensor, factors: set[int], max_disp: float
                    ) -> dict[int, tuple[Tensor, Tensor]]:
    """Ground truth and loss mask (``0 < gt < max_disp``) of each power-of-two ``factor`` in one pass.

    Each level pools the one before it by 2 as (sum of valid values, count of valid pixels), which is
    the masked average over the full-resolution block, as :func:`pool_ground_truth` computes, with
    a seventh of the memory traffic.
    """
    out: dict[int, tuple[Tensor, Tensor]] = {}
    if 1 in factors:
        out[1] = disparity, valid & (disparity > 0) & (disparity < max_disp)
    count = valid.to(disparity.dtype)
    total = torch.where(valid, disparity, torch.zeros_like(disparity))
    factor = 1
    while factor < max(factors):
        factor *= 2
        # sums over 2x2 blocks (avg_pool2d times 4 is exact in binary floating point)
        total = F.avg_pool2d(total, 2) * 4.0
        count = F.avg_pool2d(count, 2) * 4.0
        if factor in factors:
            gt = total / count.clamp_min(1e-12)
            out[factor] = gt, (count > 0) & (gt > 0) & (gt < max_disp)
    return out


def multiscale_loss(outputs: Sequence[Tensor], disparity: Tensor, valid: Tensor, weights: Sequence[float],
                    max_disp: float, pooled: dict[int, tuple[Tensor, Tensor]] | None = None) -> Tensor:
    """Weighted sum over scales of smooth L1 on valid pixels (``0 < gt < max_disp``).

    ``outputs[s]`` is the prediction at ``1/2**s``; scales whose weight is 0 are skipped.
    ``pooled`` caches the ground truth and mask of each scale between calls on the same batch.
    Each scale's term is the mean over its masked pixels, computed as a masked sum over the count
    (no boolean indexing: that gathers into new tensors and synchronises on their size).
    """
    if len(weights) != len(outputs):
        raise ValueError(f"{len(weights)} loss weights for {len(outputs)} outputs")
    pooled = {} if pooled is None else pooled
    factors = {disparity.shape[-1] // output.shape[-1] for output, weight in zip(outputs, weights) if weight != 0}
    missing = factors - set(pooled)
    if missing:
        pooled.update(_pooled_pyramid(disparity, valid, missing | set(pooled), max_disp))
    total = outputs[0].new_zeros(())
    for output, weight in zip(outputs, weights):
        if weight == 0:
            continue
        gt, mask = pooled[disparity.shape[-1] // output.shape[-1]]
        per_pixel = F.smooth_l1_loss(output, gt.to(output.dtype), reduction="none")
        count = mask.sum()
        term = torch.where(mask, per_pixel, torch.zeros_like(per_pixel)).sum() / count.clamp_min(1)
        total = total + weight * term  # a scale with no valid pixel adds 0
    return total


def fadnet_loss(rbnetc_outputs: Sequence[Tensor], final_outputs: Sequence[Tensor], disparity: Tensor,
                valid: Tensor, weights: Sequence[float], max_disp: float) -> Tensor:
    """The loss is applied to both networks' seven outputs and summed (the pooled ground truth computed once)."""
    pooled: dict[int, tuple[Tensor, Tensor]] = {}
    return (multiscale_loss(rbnetc_outputs, disparity, valid, weights, max_disp, pooled)
            + multiscale_loss(final_outputs, disparity, valid, weights, max_disp, pooled))


def matching_loss(correlation: Tensor, disparity: Tensor, valid: Tensor, stride: int, max_disp: float,
                  temperature: float = 2.0) -> Tensor:
    """How well RB-NetC's correlation volume alone picks the true displacement: a cross-entropy over displacements.

    At each pixel of the ``1/stride`` features, the volume's values over the displacements
    ``0 … D-1`` (``D`` = the volume's channels, at most the feature width) are standardised (zero
    mean, unit deviation over the displacements) and read, times ``temperature``, as the logits of
    a softmax; the target puts the true displacement ``gt / stride`` (the ground truth pooled to
    ``1/stride``) on its two neighbouring displacements, linearly. Pixels count where the ground
    truth is valid, ``0 < gt < max_disp``, the displacement is inside the volume, and its right
    pixel inside the frame.

    The disparity loss reaches the features only through the whole encoder-decoder that reads
    the volume, so at the start of training, when that decoder ignores it, the features that should
    match get almost no signal to match; this term gives them one directly. The standardisation
    makes it blind to the volume's scale and offset, which the decoder is free to use as it likes.
    """
    batch, channels, height, width = correlation.shape
    count = min(channels, width)
    if count < 2:
        return correlation.new_zeros(())
    volume = correlation[:, :count].float()
    gt, ok = pool_ground_truth(disparity, valid, stride)
    gt = gt[..., :height, :width]
    target = gt / stride
    columns = torch.arange(width, device=gt.device, dtype=gt.dtype).view(1, 1, 1, width)
    mask = ok[..., :height, :width] & (gt > 0) & (gt < max_disp) & (target <= count - 1) & (target <= columns)
    z = (volume - volume.mean(1, keepdim=True)) / (volume.std(1, keepdim=True) + 1e-6)
    log_p = F.log_softmax(z * temperature, dim=1)
    low = target.clamp(0, count - 1 - 1e-4).floor()
    high_weight = (target.clamp(0, count - 1 - 1e-4) - low)
    low_index = low.long()
    nll = -((1 - high_weight) * log_p.gather(1, low_index) + high_weight * log_p.gather(1, low_index + 1))
    return torch.where(mask, nll, torch.zeros_like(nll)).sum() / mask.sum().clamp_min(1)
