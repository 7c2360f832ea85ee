"""Pad stereo pairs to the network's size rule (:mod:`fadnet_nas.spec.size`), run, crop back.

Every inference entry point (predict, evaluate, info's latency on odd sizes) goes through
:class:`InputPadder`, so inputs of any size reach the network as multiples of 64.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ..spec.size import SIZE_MULTIPLE, padded_size


class InputPadder:
    """Replicate-pads images on the bottom and right to a multiple of ``multiple``.

    Padding only on the right keeps every pixel's x coordinate, so disparities need no
    correction; the padded columns are cropped away again by :meth:`unpad`.

    >>> padder = InputPadder((1, 3, 540, 960))
    >>> padder.padded_shape
    (576, 960)
    """

    def __init__(self, shape: torch.Size | tuple[int, ...], multiple: int = SIZE_MULTIPLE) -> None:
        self.height, self.width = int(shape[-2]), int(shape[-1])
        padded_h, padded_w = padded_size(self.height, self.width, multiple)
        self.pad_h, self.pad_w = padded_h - self.height, padded_w - self.width

    @property
    def padded_shape(self) -> tuple[int, int]:
        return self.height + self.pad_h, self.width + self.pad_w

    def pad(self, *images: torch.Tensor) -> list[torch.Tensor]:
        if not (self.pad_h or self.pad_w):
            return list(images)
        return [F.pad(x, (0, self.pad_w, 0, self.pad_h), mode="replicate") for x in images]

    def unpad(self, x: torch.Tensor) -> torch.Tensor:
        return x[..., : self.height, : self.width]


def run_padded(model: torch.nn.Module, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    """Eval-mode disparity for a pair of any size: pad to 64, run, crop back."""
    padder = InputPadder(left.shape)
    left_p, right_p = padder.pad(left, right)
    return padder.unpad(model(left_p, right_p))
