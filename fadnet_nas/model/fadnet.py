"""FADNet++ assembled from a spec: extractor → correlation → RB-NetC → warp → RB-NetS."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ..spec import Spec
from .networks import FeatureExtractor, RBNetC, RBNetS, warp_right_to_left


class FADNet(nn.Module):
    """The two-stage FADNet++ network described by ``spec``.

    ``model(left, right)`` takes two normalised ``(B, C, H, W)`` views with H and W multiples
    of 64 (see :class:`fadnet_nas.InputPadder` for other sizes). In eval mode it returns the
    final ``(B, 1, H, W)`` disparity in pixels; with ``return_initial=True`` the pair
    ``(rbnetc_disparity, final_disparity)``. In train mode it returns
    ``(rbnetc_outputs, final_outputs)``, each seven maps from full resolution to 1/64, all in
    full-resolution pixels.
    """

    def __init__(self, spec: Spec) -> None:
        super().__init__()
        self.spec = spec
        self.extract_network = FeatureExtractor(spec)
        self.cunet = RBNetC(spec)
        self.dispnetres = RBNetS(spec)
        self.set_memory_format(torch.channels_last)

    def set_memory_format(self, memory_format: torch.memory_format) -> "FADNet":
        """Run in ``channels_last`` (the default) or ``contiguous_format``.

        oneDNN (CPU) and cuDNN with AMP run NHWC convolutions fastest: channels_last takes
        about 25 % off FADNet-M's CPU latency. Parameters keep their names and shapes, so
        checkpoints are unaffected (loading copies into whatever layout the model has).
        """
        self.memory_format = memory_format
        return self.to(memory_format=memory_format)

    def forward(self, left: Tensor, right: Tensor, return_initial: bool = False):  # noqa: ANN201
        level = self.cunet.level
        left = left.contiguous(memory_format=self.memory_format)
        right = right.contiguous(memory_format=self.memory_format)
        features_left = self.extract_network(left)
        features_right = self.extract_network(right)
        right_top = features_right[self.extract_network.skip_names[level]]
        initial = self.cunet(left, features_left, self.extract_network.skip_names, right_top)
        disparity = initial[0]
        warped = warp_right_to_left(right, disparity)
        error = torch.sqrt(torch.sum((left - warped) ** 2, dim=1, keepdim=True) + 1e-8)
        refined = self.dispnetres(torch.cat((left, right, warped, disparity, error), 1), initial)
        if self.training:
            return tuple(initial), tuple(refined)
        if return_initial:
            return initial[0], refined[0]
        return refined[0]


def build_model(spec: Spec) -> FADNet:
    """Build the network a spec describes (randomly initialised, train mode).

    >>> import fadnet_nas
    >>> model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    >>> round(sum(p.numel() for p in model.parameters()) / 1e6, 2)
    1.65
    """
    return FADNet(spec)
