"""Building blocks of FADNet++, named as in the released checkpoints.

The submodule names (``conv1``, ``bn1``, ``shortcut.0``, ``upconv5.0`` …) are the released
layout's, so that a released ``state_dict`` maps onto these modules key for key.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

LEAKY_SLOPE = 0.1


def conv(in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1) -> nn.Sequential:
    """Conv2d (with bias) then LeakyReLU(0.1); ``.0`` is the conv, as released."""
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, kernel_size, stride, (kernel_size - 1) // 2, bias=True),
        nn.LeakyReLU(LEAKY_SLOPE, inplace=True),
    )


def deconv(in_channels: int, out_channels: int) -> nn.Sequential:
    """ConvTranspose2d 4x4 stride 2 (no bias) then LeakyReLU(0.1): doubles the resolution."""
    return nn.Sequential(
        nn.ConvTranspose2d(in_channels, out_channels, 4, 2, 1, bias=False),
        nn.LeakyReLU(LEAKY_SLOPE, inplace=True),
    )


class StrideOneTransposedConv(nn.ConvTranspose2d):
    """A stride-1 transposed conv computed as the equivalent ordinary convolution.

    With stride 1, ``conv_transpose2d(x, w, padding=p)`` equals ``conv2d(x, w', padding=k-1-p)``
    where ``w'`` is ``w`` with in/out channels swapped and the kernel flipped. PyTorch's CPU
    transposed-conv path is several times slower than its convolution path for these layers
    (they dominated FADNet-T's runtime), so we keep the released parameter layout and run
    the convolution. Outside autograd the converted weight is cached until the weight changes.
    """

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int = 3, padding: int = 1, bias: bool = True) -> None:
        super().__init__(in_channels, out_channels, kernel_size, 1, padding, bias=bias)
        self._cache: tuple | None = None
        #: False for modules whose weight is a new tensor every call (a supernet's slices)
        self.cache_weights = True

    def _conv_weight(self) -> torch.Tensor:
        weight = self.weight
        if (torch.is_grad_enabled() and weight.requires_grad) or not self.cache_weights:
            return weight.flip(2, 3).transpose(0, 1)
        key = (weight._version, weight.data_ptr(), weight.device, weight.dtype)
        if self._cache is None or self._cache[0] != key:
            self._cache = (key, weight.detach().flip(2, 3).transpose(0, 1).contiguous())
        return self._cache[1]

    def forward(self, x: torch.Tensor, output_size: list[int] | None = None) -> torch.Tensor:
        pad = self.kernel_size[0] - 1 - self.padding[0]
        return F.conv2d(x, self._conv_weight(), self.bias, 1, pad)

    def equivalent_conv(self) -> nn.Conv2d:
        """A standalone eval-mode ``nn.Conv2d`` computing what this layer computes (copied weights)."""
        k = self.kernel_size[0]
        conv = nn.Conv2d(self.in_channels, self.out_channels, k, 1, k - 1 - self.padding[0], bias=self.bias is not None)
        conv.weight.data = self.weight.detach().flip(2, 3).transpose(0, 1).clone()
        if self.bias is not None:
            conv.bias.data = self.bias.detach().clone()
        return conv.eval()


def iconv(in_channels: int, out_channels: int) -> nn.Module:
    """The decoder's fusion layer: a stride-1 3x3 transposed conv with bias, no activation."""
    return StrideOneTransposedConv(in_channels, out_channels, 3, 1, bias=True)


def upflow() -> nn.Module:
    """Upsamples a one-channel disparity map by 2 with a learnt 4x4 transposed conv."""
    return nn.ConvTranspose2d(1, 1, 4, 2, 1, bias=False)


def predict(in_channels: int) -> nn.Module:
    """A 3x3 conv from features to one disparity (or residual) channel, no bias."""
    return nn.Conv2d(in_channels, 1, 3, 1, 1, bias=False)


class ProvisionedConv(nn.Module):
    """A bias-free conv whose weight is provisioned for more input channels than it gets.

    The released models size the conv after the correlation for a 400-pixel disparity range
    and use only the first ``x.shape[1]`` input channels of the weight, so the correlation
    range can change without new weights.
    """

    def __init__(self, provisioned_in: int, out_channels: int, kernel_size: int, stride: int = 1) -> None:
        super().__init__()
        self.conv = nn.Conv2d(provisioned_in, out_channels, kernel_size, stride, (kernel_size - 1) // 2, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        weight = self.conv.weight[:, : x.shape[1]]
        return F.conv2d(x, weight, None, self.conv.stride, self.conv.padding)


class StridedPointwiseConv(nn.Conv2d):
    """A 1x1 convolution with a stride, as ``nn.Conv2d`` (same parameters, names and attributes).

    In training mode on channels_last inputs it subsamples first and runs the stride-1 1x1
    convolution on what is left, which computes the same: oneDNN's channels_last backward of a
    strided 1x1 convolution with fewer than 8 input channels crashes (segfault) under PyTorch 2.13
    CPU (FADNet's narrow shortcuts, 2 and 4 channels), and its stride-1 backward does not.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training and self.stride != (1, 1) and x.is_contiguous(memory_format=torch.channels_last) and x.shape[1] > 1:
            sub = x[:, :, :: self.stride[0], :: self.stride[1]].contiguous(memory_format=torch.channels_last)
            return F.conv2d(sub, self.weight, self.bias)
        return super().forward(x)


class ResBlock(nn.Module):
    """conv3x3(s)-BN-ReLU-conv3x3-BN plus a shortcut (1x1 conv + BN when the shape changes), ReLU.

    With ``provisioned_in`` the first conv and the shortcut conv are :class:`ProvisionedConv`
    layers (no bias), as in the released ``conv3_1`` of RB-NetC.
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1, provisioned_in: int | None = None) -> None:
        super().__init__()
        if provisioned_in is not None:
            self.conv1: nn.Module = ProvisionedConv(provisioned_in, out_channels, 3, stride)
        else:
            self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=True)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, 1, 1, bias=True)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.shortcut: nn.Module | None = None
        if provisioned_in is not None:
            self.shortcut = nn.Sequential(ProvisionedConv(provisioned_in, out_channels, 1, stride), nn.BatchNorm2d(out_channels))
        elif stride != 1 or in_channels != out_channels:
            self.shortcut = nn.Sequential(StridedPointwiseConv(in_channels, out_channels, 1, stride, bias=True),
                                          nn.BatchNorm2d(out_channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = F.relu(self.bn1(self.conv1(x)), inplace=True)
        out = self.bn2(self.conv2(out))
        identity = x if self.shortcut is None else self.shortcut(x)
        return F.relu(out + identity, inplace=True)


class PlainBlock(nn.Module):
    """The Dual-Conv (DispNetC/CRL baseline) counterpart of :class:`ResBlock`: one conv + LeakyReLU."""

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1, provisioned_in: int | None = None) -> None:
        super().__init__()
        if provisioned_in is not None:
            self.conv: nn.Module = ProvisionedConv(provisioned_in, out_channels, 3, stride)
        else:
            self.conv = nn.Conv2d(in_channels, out_channels, 3, stride, 1, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.leaky_relu(self.conv(x), LEAKY_SLOPE, inplace=True)


def encoder_block(kind: str, in_channels: int, out_channels: int, stride: int = 1, provisioned_in: int | None = None) -> nn.Module:
    """A residual or plain encoder block, as the spec's ``block`` says."""
    cls = ResBlock if kind == "residual" else PlainBlock
    return cls(in_channels, out_channels, stride, provisioned_in)


class _RaisableReLU(torch.autograd.Function):
    """ReLU forward; backward also passes, where the input is <= 0, the part of the gradient that raises it."""

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:  # noqa: ANN001 - autograd context
        ctx.save_for_backward(x)
        return x.clamp_min(0)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:  # noqa: ANN001
        (x,) = ctx.saved_tensors
        return torch.where(x > 0, grad, grad.clamp_max(0))


def disparity_relu(x: torch.Tensor, training: bool) -> torch.Tensor:
    """The ReLU on the networks' output disparities, whose output cannot die in training.

    The forward is exactly ``relu`` (released outputs, exports and compiled graphs are unchanged).
    With a plain ReLU, an output map pushed below zero at every pixel gets no gradient and stays
    there: in round 4, where only the full-resolution output is in the loss, a run that gets there
    stays at the EPE of predicting 0 for good. Here a pixel at or below zero still receives a
    gradient that would raise it (a loss that wants a larger disparity there), never one that lowers it.
    Outside training mode (or without autograd) it is ``F.relu``, so traces and exports see a plain ReLU.
    """
    if training and torch.is_grad_enabled() and x.requires_grad:
        return _RaisableReLU.apply(x)
    return F.relu(x)
