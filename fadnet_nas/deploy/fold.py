"""An inference copy of a model: BatchNorm folded into the convolutions, no training machinery.

:func:`inference_copy` returns a :class:`~fadnet_nas.model.FADNet` that computes the same
eval-mode disparity with fewer operators, for the compiled and exported backends:

- every BatchNorm that follows a convolution is folded into that convolution's weight and bias
  (``torch.nn.utils.fusion.fuse_conv_bn_eval``) and replaced by ``nn.Identity``;
- the stride-1 transposed convolutions become the equivalent ordinary ``nn.Conv2d`` (flipped,
  transposed weight), so no weight is converted per call;
- the provisioned ``conv3_1`` weights are cut to the input channels the spec's correlation range
  uses, so every convolution is a plain ``nn.Conv2d`` with a fixed weight.

The copy is frozen (eval mode, no gradients) and cannot be trained or saved as a checkpoint of the
spec: its parameter names no longer follow the released layout.
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from ..model import FADNet
from ..model.blocks import ProvisionedConv, ResBlock, StrideOneTransposedConv


def _plain_conv(conv: nn.Module, in_channels: int | None = None) -> nn.Conv2d:
    """``conv`` (a Conv2d, a ProvisionedConv or a StrideOneTransposedConv) as a plain Conv2d."""
    if isinstance(conv, ProvisionedConv):
        inner = conv.conv
        weight = inner.weight.detach()[:, :in_channels]
        out = nn.Conv2d(weight.shape[1], inner.out_channels, inner.kernel_size, inner.stride, inner.padding, bias=False)
        out.weight.data = weight.clone()
        return out.eval()
    if isinstance(conv, StrideOneTransposedConv):
        return conv.equivalent_conv()
    return conv


def _fold_resblock(block: ResBlock, in_channels: int | None) -> None:
    block.conv1 = fuse_conv_bn_eval(_plain_conv(block.conv1, in_channels), block.bn1)
    block.conv2 = fuse_conv_bn_eval(block.conv2, block.bn2)
    block.bn1, block.bn2 = nn.Identity(), nn.Identity()
    if block.shortcut is not None:
        block.shortcut = fuse_conv_bn_eval(_plain_conv(block.shortcut[0], in_channels), block.shortcut[1])


@torch.no_grad()
def inference_copy(model: FADNet, dtype: torch.dtype = torch.float32) -> FADNet:
    """A folded eval-mode copy of ``model`` (see the module docstring), in ``dtype``, channels-last.

    >>> import fadnet_nas, torch
    >>> model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t")).eval()
    >>> folded = inference_copy(model)
    >>> sum(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    0
    """
    folded = copy.deepcopy(model).eval()
    spec = folded.spec
    post_correlation = getattr(folded.cunet, folded.cunet.post_correlation)
    for module in folded.modules():
        if isinstance(module, ResBlock):
            used = spec.redir_width + spec.correlation_range if module is post_correlation else None
            _fold_resblock(module, used)
        elif module is post_correlation:  # a plain (Dual-Conv) block after the correlation
            module.conv = _plain_conv(module.conv, spec.redir_width + spec.correlation_range)
    for parent in list(folded.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, StrideOneTransposedConv):
                setattr(parent, name, _plain_conv(child))
    folded.requires_grad_(False)
    folded.to(dtype)
    folded.inference_memory_format = torch.channels_last
    folded.memory_format = None  # force the layout change below
    return folded.set_memory_format(torch.channels_last)
