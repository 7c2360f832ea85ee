"""FADNet++ assembled from a spec: extractor → correlation → RB-NetC → warp → RB-NetS."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ..spec import Spec
from .networks import FeatureExtractor, RBNetC, RBNetS, warp_right_to_left


def in_layout(x: Tensor, memory_format: torch.memory_format) -> Tensor:
    """``x`` laid out as ``memory_format``, so that ``torch.cat`` keeps that layout.

    A one-channel NCHW tensor already passes ``is_contiguous(memory_format=torch.channels_last)``
    but its channel stride makes ``torch.cat`` choose NCHW for the result; for it, a view with
    the channels-last strides of the same memory is enough (no copy).
    """
    if memory_format == torch.channels_last and x.dim() == 4 and x.shape[1] == 1 and x.is_contiguous():
        return x.as_strided(x.shape, (x.stride(0), 1, x.stride(2), 1))
    return x.contiguous(memory_format=memory_format)


class FADNet(nn.Module):
    """The two-stage FADNet++ network described by ``spec``.

    ``model(left, right)`` takes two normalised ``(B, C, H, W)`` views with H and W multiples
    of 64 (see :class:`fadnet_nas.InputPadder` for other sizes). In eval mode it returns the
    final ``(B, 1, H, W)`` disparity in pixels; with ``return_initial=True`` the pair
    ``(rbnetc_disparity, final_disparity)``. In train mode it returns
    ``(rbnetc_outputs, final_outputs)``, each seven maps from full resolution to 1/64, all in
    full-resolution pixels; with ``return_correlation=True`` also RB-NetC's correlation volume
    ``(B, displacements, H / stride, W / stride)`` (for :func:`fadnet_nas.training.matching_loss`).
    """

    def __init__(self, spec: Spec) -> None:
        super().__init__()
        self.spec = spec
        self.extract_network = FeatureExtractor(spec)
        self.cunet = RBNetC(spec)
        self.dispnetres = RBNetS(spec)
        self.reset_parameters()
        #: computes ``(warped right view, photometric error)`` in place of the code in :meth:`forward` (None: that code)
        self.warp_error: nn.Module | None = None
        #: Layouts used in eval and in train mode (see :meth:`train`).
        self.inference_memory_format = torch.channels_last
        self.training_memory_format = torch.contiguous_format
        self.memory_format = torch.contiguous_format

    def reset_parameters(self) -> None:
        """The released initialisation (Kaiming-normal conv weights, zero biases, unit BN), except two kinds
        of layer that start as what they are for.

        PyTorch's default (Kaiming-uniform with a=sqrt(5)) starts the deep decoder with much
        smaller activations, and training from scratch is markedly slower with it. The exceptions:

        - the disparity upsamplers (``upflow{K+1}to{K}``, 1-to-1 4x4 transposed convs) start as
          bilinear upsampling, as FCN initialises its upsampling layers; a random 4x4 kernel makes the
          coarse prediction that each finer scale reads a checkerboard of random gain and sign;
        - RB-NetS's residual heads (``pred_res*``) start at zero, so the refinement network starts
          as the identity on RB-NetC's disparities (the zero-initialised last layer of a residual
          branch, as in Goyal et al. 2017): with random heads the two networks' outputs start far
          apart, RB-NetS learns to cancel RB-NetC's error, and RB-NetC's fine outputs stayed worse than
          the constant guess for the first few hundred steps (``benchmarks/bench_learning_curves.py``).

        Neither changes the architecture or a loaded checkpoint. A model built on the meta device
        (shapes only: a supernet's templates) has nothing to initialise.
        """
        if any(p.is_meta for p in self.parameters()):
            return
        for module in self.modules():
            if isinstance(module, (nn.Conv2d, nn.ConvTranspose2d)):
                nn.init.kaiming_normal_(module.weight)
                if module.bias is not None:
                    nn.init.zeros_(module.bias)
            elif isinstance(module, nn.BatchNorm2d):
                nn.init.ones_(module.weight)
                nn.init.zeros_(module.bias)
        bilinear = torch.tensor([0.25, 0.75, 0.75, 0.25])
        with torch.no_grad():
            for net in (self.cunet, self.dispnetres):
                for level in range(6):
                    getattr(net, f"upflow{level + 1}to{level}").weight.copy_(torch.outer(bilinear, bilinear).view(1, 1, 4, 4))
            for level in range(7):
                nn.init.zeros_(getattr(self.dispnetres, f"pred_res{level}").weight)

    def train(self, mode: bool = True) -> FADNet:
        """Switch mode, and layout: ``inference_memory_format`` in eval mode, ``training_memory_format`` in train mode.

        oneDNN (CPU) runs NHWC convolutions fastest: channels_last takes about 25 % off
        FADNet-M's CPU inference latency, and about 15 % off a FADNet-T training step. A new model
        trains NCHW (what a caller's DDP or optimizer expects of a plain module); the trainer sets
        both layouts to one it chooses for the whole run, so that DDP's gradient buckets never see
        a layout change. Parameters keep their names and shapes in either layout, so checkpoints are
        unaffected.
        """
        super().train(mode)
        return self.set_memory_format(self.training_memory_format if mode else self.inference_memory_format)

    def set_memory_format(self, memory_format: torch.memory_format) -> FADNet:
        """Lay parameters and inputs out as ``memory_format`` (no-op if already so)."""
        if memory_format != getattr(self, "memory_format", None):
            self.to(memory_format=memory_format)
            self.memory_format = memory_format
        return self

    def forward(self, left: Tensor, right: Tensor, return_initial: bool = False,  # noqa: ANN201
                return_correlation: bool = False):
        level = self.cunet.level
        if self.warp_error is None:  # the fused kernels (deploy.kernels) read any layout, NCHW inputs fastest
            left = left.contiguous(memory_format=self.memory_format)
            right = right.contiguous(memory_format=self.memory_format)
        features_left = self.extract_network(left)
        features_right = self.extract_network(right)
        right_top = features_right[self.extract_network.skip_names[level]]
        initial = self.cunet(left, features_left, self.extract_network.skip_names, right_top)
        correlation = self.cunet.last_correlation if return_correlation else None
        self.cunet.last_correlation = None  # held for this call only
        disparity = initial[0]
        # grid_sample returns NCHW whatever its input's layout: give it the model's, so that the
        # concatenation below is one layout (an NCHW RB-NetS input made its full-resolution
        # layers 6x slower on CPU)
        # at least fp32 whatever the model's precision: CPU grid_sample gives NaN in bfloat16
        if self.warp_error is not None:  # a fused inference kernel (deploy.kernels.WarpError): the same two maps
            warped, error = self.warp_error(left, right, disparity)
        else:
            wide = torch.promote_types(right.dtype, torch.float32)
            warped = warp_right_to_left(right.to(wide), disparity.to(wide)).to(right.dtype)
            warped = warped.contiguous(memory_format=self.memory_format)
            error = torch.sqrt(torch.sum((left - warped) ** 2, dim=1, keepdim=True) + 1e-8)
        fmt = self.memory_format
        pieces = (left, right, warped, in_layout(disparity, fmt), in_layout(error, fmt))
        # an inference layer that reads the pieces as one input without making it (deploy.kernels.ThinConv)
        refined = self.dispnetres(pieces if getattr(self.dispnetres.conv1, "reads_pieces", False) else torch.cat(pieces, 1), initial,
                                  image=left)
        if self.training:
            if return_correlation:
                return tuple(initial), tuple(refined), correlation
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
