"""Point-wise (1-D, horizontal) correlation as a registered torch operator.

``corr[:, i, :, x] = mean_c(left[:, c, :, x] * right[:, c, :, x - i])`` for ``x >= i`` and 0
elsewhere. Displacements as large as the feature width or larger (narrow inputs) repeat the
zero-displacement map: that is what the released FADNet++ code computes, and released weights
are only reproduced with it. It is an operator of its own (``torch.ops.fadnet_nas.correlation``) rather than a
Python loop so that FLOP counters see one node and can count it: fvcore through a handle on the
traced op, ``FlopCounterMode`` through a registered formula (see :mod:`fadnet_nas.cost.macs`).
"""

from __future__ import annotations

import torch
from torch import Tensor


@torch.library.custom_op("fadnet_nas::correlation", mutates_args=())
def correlation(left: Tensor, right: Tensor, displacements: int) -> Tensor:
    """Mean-over-channels correlation of ``left`` with ``right`` shifted by 0…displacements-1."""
    batch, channels, height, width = left.shape
    out = left.new_zeros(batch, displacements, height, width)
    for i in range(min(displacements, width)):
        # sum then scale: one reduction pass, same value as mean
        torch.sum(left[:, :, :, i:] * right[:, :, :, : width - i], dim=1, out=out[:, i, :, i:])
    if displacements > width:
        out[:, width:] = out[:, :1]
    return out.mul_(1.0 / channels)


@correlation.register_fake
def _correlation_fake(left: Tensor, right: Tensor, displacements: int) -> Tensor:
    batch, _, height, width = left.shape
    return left.new_empty(batch, displacements, height, width)


def _setup_context(ctx, inputs, output) -> None:  # noqa: ANN001 - signature fixed by torch
    left, right, _ = inputs
    ctx.save_for_backward(left, right)


def _backward(ctx, grad: Tensor):  # noqa: ANN001, ANN202 - signature fixed by torch
    left, right = ctx.saved_tensors
    width, channels = left.shape[3], left.shape[1]
    grad = grad / channels
    grad_left = torch.zeros_like(left) if ctx.needs_input_grad[0] else None
    grad_right = torch.zeros_like(right) if ctx.needs_input_grad[1] else None
    if grad.shape[1] > width:  # the repeated zero-displacement maps of narrow inputs
        grad = torch.cat((grad[:, :1] + grad[:, width:].sum(1, keepdim=True), grad[:, 1:width]), 1)
    for i in range(grad.shape[1]):
        g = grad[:, i : i + 1, :, i:]
        if grad_left is not None:
            grad_left[:, :, :, i:] += g * right[:, :, :, : width - i]
        if grad_right is not None:
            grad_right[:, :, :, : width - i] += g * left[:, :, :, i:]
    return grad_left, grad_right, None


correlation.register_autograd(_backward, setup_context=_setup_context)


def standardise_channels(features: Tensor, eps: float = 1e-3) -> Tensor:
    """Each pixel's features made zero-mean over channels and divided by their RMS (plus ``eps``).

    The correlation of standardised features (``correlation.normalize: channels`` in a spec) is a
    Pearson correlation over channels. The released correlation multiplies features that a ReLU has
    made non-negative, so its value at a displacement grows with how strongly the right view's
    features respond there, whatever their pattern: at initialisation its argmax is farther from
    the truth than a constant guess, and the features need hundreds of steps to learn to match.
    Standardised, only the pattern across channels counts. ``eps`` keeps a flat pixel (all channels
    equal) at zero instead of amplifying its rounding noise.
    """
    centred = features - features.mean(1, keepdim=True)
    return centred / (centred.pow(2).mean(1, keepdim=True).sqrt() + eps)


def correlation_macs(left_shape: tuple[int, ...], displacements: int) -> int:
    """Multiply-accumulates of one correlation: one per channel, row and valid (x, i) pair."""
    batch, channels, height, width = left_shape
    valid = sum(width - i for i in range(min(displacements, width)))
    return batch * channels * height * valid


def correlation_standard_ops(left: Tensor, right: Tensor, displacements: int) -> Tensor:
    """:func:`correlation` written with standard tensor operators only (pad, slice, mul, mean, cat).

    Slower than the operator in eager mode, but every exporter understands it: ONNX export
    (``python -m fadnet_nas.deploy``) uses it so that the graph needs no custom operator. The
    feature width must be fixed when this is traced (the narrow-input rule depends on it).
    """
    width = left.shape[3]
    padded = torch.nn.functional.pad(right, (displacements - 1, 0))
    maps = []
    for i in range(displacements):
        if i < width:
            shifted = padded[:, :, :, displacements - 1 - i : displacements - 1 - i + width]
            maps.append((left * shifted).mean(1, keepdim=True))
        else:  # displacements beyond the width repeat the zero-displacement map
            maps.append(maps[0])
    return torch.cat(maps, 1)
