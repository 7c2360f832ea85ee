"""The three networks of FADNet++: the shared feature extractor, RB-NetC and RB-NetS.

Each is assembled from named submodules in ``__init__`` so that the module tree reads like
the paper's figure and matches the released checkpoint layout (``extract_network``,
``cunet``, ``dispnetres``).

Encoder levels are numbered by their stride: level k works at 1/2**k. Level 1 is a 7x7 conv,
level 2 a single stride-2 block and levels 3 to 6 a stride-2 block ``convk`` followed by a
stride-1 block ``convk_1`` (the paper's Dual-ResBlock). With correlation at level L the
extractor holds everything up to ``convL``; ``convL_1`` (added at level 2) is the block that
reads ``cat(redir, correlation)`` and lives in RB-NetC with the rest of its encoder.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..spec import Spec
from .blocks import LEAKY_SLOPE, conv, deconv, disparity_relu, encoder_block, iconv, predict, upflow
from .correlation import correlation, correlation_standard_ops, standardise_channels

NUM_SCALES = 7  # outputs at 1/1 … 1/64


def full_precision(layer: nn.Module, x: Tensor) -> Tensor:
    """``layer(x)`` in float32 when autocast is on for ``x``'s device, else as it is.

    The disparity path (each scale's prediction head, the upsampler of the coarser prediction, the
    residual sums) carries disparities in full-resolution pixels, up to ``max_disp``: in bfloat16 a
    value of 32 to 64 px is rounded to 0.25 px, and RB-NetS's residual corrections, fractions of a
    pixel, vanish when added to it. These layers have one output channel, so float32 costs little.
    """
    if autocast_on(x):
        with torch.autocast(x.device.type, enabled=False):
            return layer(x.float())
    return layer(x)


def autocast_on(x: Tensor) -> bool:
    """Whether autocast is on for ``x``'s device (never on a device without autocast, such as meta)."""
    kind = x.device.type
    return torch.amp.is_autocast_available(kind) and torch.is_autocast_enabled(kind)


def encoder_layout(first: int = 1, last: int = 6) -> list[tuple[str, int, int]]:
    """(name, level, stride) of the standard encoder blocks with level in [first, last]."""
    layout = []
    for level in range(max(first, 1), last + 1):
        layout.append((f"conv{level}", level, 2))
        if level >= 3:
            layout.append((f"conv{level}_1", level, 1))
    return layout


def _add_encoder(module: nn.Module, spec: Spec, blocks: list[tuple[str, int, int]], in_channels: int) -> None:
    for name, level, stride in blocks:
        out_channels = spec.encoder_width(level)
        if level == 1:
            layer: nn.Module = conv(in_channels, out_channels, 7, 2)
        else:
            layer = encoder_block(spec.block, in_channels, out_channels, stride)
        module.add_module(name, layer)
        in_channels = out_channels


class Decoder(nn.Module):
    """The shared decoder shape: from 1/64 up to 1/1, one disparity (or residual) per scale.

    Submodules follow the released names: ``upconvK.0``, ``upflow{K+1}to{K}``, ``iconvK``
    and ``{pred_name}K``. Subclasses add an encoder and call :meth:`decode`.
    """

    def _add_decoder(self, spec: Spec, image_channels: int, pred_name: str) -> None:
        self._pred_name = pred_name
        self.add_module(f"{pred_name}6", predict(spec.encoder_width(6)))
        in_channels = spec.encoder_width(6)
        for level in range(5, -1, -1):
            out_channels = spec.decoder_width(level)
            skip = spec.encoder_width(level) if level > 0 else image_channels
            self.add_module(f"upconv{level}", deconv(in_channels, out_channels))
            self.add_module(f"upflow{level + 1}to{level}", upflow())
            self.add_module(f"iconv{level}", iconv(out_channels + 1 + skip, out_channels))
            self.add_module(f"{pred_name}{level}", predict(out_channels))
            in_channels = out_channels

    def decode(self, top: Tensor, skips: list[Tensor], base: tuple[Tensor, ...] | None = None) -> list[Tensor]:
        """Disparities at 1/1 … 1/64. ``skips[k]`` is the level-k skip (``skips[0]``: image).

        With ``base`` (RB-NetC's seven outputs), each prediction is a residual added to the
        base at its scale *before* it is upsampled for the next scale.
        """
        preds: list[Tensor] = [top] * NUM_SCALES
        pred = full_precision(getattr(self, f"{self._pred_name}6"), top)
        if base is not None:
            pred = pred + base[6]
        preds[6] = pred
        features = top
        for level in range(5, -1, -1):
            up = getattr(self, f"upconv{level}")(features)
            up_pred = full_precision(getattr(self, f"upflow{level + 1}to{level}"), pred)
            iconv = getattr(self, f"iconv{level}")
            pieces = (up, up_pred.to(up.dtype), skips[level])
            # an inference layer that reads the pieces as one input without making it (deploy.kernels.ThinConv)
            features = iconv(*pieces) if getattr(iconv, "reads_pieces", False) else iconv(torch.cat(pieces, 1))
            pred = full_precision(getattr(self, f"{self._pred_name}{level}"), features)
            if base is not None:
                pred = pred + base[level]
            preds[level] = pred
        return preds


class FeatureExtractor(nn.Module):
    """The siamese encoder shared by both views, up to the correlation level."""

    def __init__(self, spec: Spec) -> None:
        super().__init__()
        level = spec.correlation_level
        blocks = [b for b in encoder_layout(1, level) if not (b[1] == level and b[2] == 1)]
        self.block_names = [name for name, _, _ in blocks]
        self.skip_names = {lvl: name for name, lvl, _ in blocks}  # last block of each level
        _add_encoder(self, spec, blocks, spec.input_channels)

    def forward(self, image: Tensor) -> dict[str, Tensor]:
        features = {}
        x = image
        for name in self.block_names:
            x = getattr(self, name)(x)
            features[name] = x
        return features


class RBNetC(Decoder):
    """The first network: correlation, then an encoder-decoder to seven disparity scales."""

    def __init__(self, spec: Spec) -> None:
        super().__init__()
        self.displacements = spec.correlation_range
        #: standardise each pixel's features over channels before correlating (``correlation.normalize: channels``)
        self.normalize = spec.correlation.normalize == "channels"
        #: compute the correlation with standard operators (for exporters; see correlation_standard_ops)
        self.standard_ops = False
        #: the correlation volume of the last call, before its activation (FADNet.forward hands it on, then clears it)
        self.last_correlation: Tensor | None = None
        level = self.level = spec.correlation_level
        self.conv_redir = encoder_block(spec.block, spec.encoder_width(level), spec.redir_width, 1)
        self.post_correlation = f"conv{level}_1"
        self.add_module(
            self.post_correlation,
            encoder_block(
                spec.block,
                spec.redir_width + spec.correlation_range,
                spec.encoder_width(level),
                1,
                provisioned_in=spec.redir_width + spec.provisioned_range,
            ),
        )
        self.block_names = [name for name, _, _ in encoder_layout(level + 1, 6)]
        _add_encoder(self, spec, encoder_layout(level + 1, 6), spec.encoder_width(level))
        self._add_decoder(spec, spec.input_channels, "pred_flow")

    def forward(self, left: Tensor, left_features: dict[str, Tensor], skip_names: dict[int, str],
                right_top: Tensor) -> list[Tensor]:
        left_top = left_features[skip_names[self.level]]
        correlate = correlation_standard_ops if self.standard_ops else correlation
        if autocast_on(left_top):
            # a mean of products whose differences between displacements are what matching reads: float32
            left_top, right_top = left_top.float(), right_top.float()
        if self.normalize:
            volume = correlate(standardise_channels(left_top), standardise_channels(right_top), self.displacements)
        else:
            volume = correlate(left_top, right_top, self.displacements)
        self.last_correlation = volume if self.training else None
        corr = F.leaky_relu(volume, LEAKY_SLOPE)
        x = getattr(self, self.post_correlation)(torch.cat((self.conv_redir(left_top), corr), 1))
        skips: list[Tensor] = [left] + [left_features[skip_names[k]] for k in range(1, self.level)] + [x]
        for name in self.block_names:
            x = getattr(self, name)(x)
            if name.endswith("_1") and len(skips) <= 5:
                skips.append(x)
        preds = self.decode(x, skips)
        preds[0] = disparity_relu(preds[0], self.training)
        return preds


class RBNetS(Decoder):
    """The refinement network: learns a residual on RB-NetC's disparity at every scale."""

    def __init__(self, spec: Spec) -> None:
        super().__init__()
        self.image_channels = spec.input_channels
        self.block_names = [name for name, _, _ in encoder_layout(1, 6)]
        # left, right, warped right, RB-NetC disparity, photometric error
        _add_encoder(self, spec, encoder_layout(1, 6), 3 * spec.input_channels + 2)
        self._add_decoder(spec, spec.input_channels, "pred_res")

    def forward(self, inputs: Tensor | tuple[Tensor, ...], base: list[Tensor], image: Tensor | None = None) -> list[Tensor]:
        """``inputs``: cat(left, right, warped right, disparity, error), or those five for a ``conv1`` that reads pieces;
        ``image``: the left view itself, the full-resolution skip, where ``inputs`` is the concatenation (else its
        first channels are: the same values, but a slice whose backward writes a zero gradient of all its channels,
        then adds it to conv1's, only for the left view's part to be dropped)."""
        if image is None:
            image = inputs[0] if isinstance(inputs, tuple) else inputs[:, : self.image_channels]
        skips = [image]
        x = inputs
        for name in self.block_names:
            x = getattr(self, name)(*x) if isinstance(x, tuple) else getattr(self, name)(x)
            if name in ("conv1", "conv2") or (name.endswith("_1") and len(skips) <= 5):
                skips.append(x)
        return [disparity_relu(p, self.training) for p in self.decode(x, skips, tuple(base))]


def warp_right_to_left(right: Tensor, disparity: Tensor) -> Tensor:
    """Sample the right view at ``x - d`` (bilinear, zero padding), as the released code does.

    The grid is normalised with ``2x/(W-1) - 1`` while ``grid_sample`` uses
    ``align_corners=False``; that half-pixel mismatch is the released behaviour, kept so that
    released weights give their published numbers.
    """
    batch, _, height, width = right.shape
    xs = torch.arange(width, device=right.device, dtype=right.dtype).view(1, 1, width)
    ys = torch.arange(height, device=right.device, dtype=right.dtype).view(1, height, 1)
    grid_x = (xs - disparity[:, 0]) * (2.0 / max(width - 1, 1)) - 1.0
    grid_y = (ys * (2.0 / max(height - 1, 1)) - 1.0).expand(batch, height, width)
    grid = torch.stack((grid_x, grid_y), dim=3)
    return F.grid_sample(right, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
