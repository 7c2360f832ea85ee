"""An independent, functional FADNet++ forward pass, written from the architecture document.

This module is the test oracle for the spec-built model: it reads weights by their released
checkpoint names and computes the forward with plain ``torch.nn.functional`` calls, laid out
like the released FADNet++ code (``conv1_l``/``conv2_l``/``conv3a_l``, ``build_corr``,
CUNet, DispNetRes). It deliberately imports nothing from ``fadnet_nas``: agreeing with an
oracle that shares the package's code would prove nothing.

Every width is read off the weights, so one function serves any encoder/decoder ratio.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F
from torch import Tensor

BN_EPS = 1e-5
BN_MOMENTUM = 0.1
LEAKY_SLOPE = 0.1


class _Net:
    """Weights of one network (``prefix``) read from a state_dict, plus the BN mode."""

    def __init__(self, state_dict: Mapping[str, Tensor], prefix: str, training: bool) -> None:
        self.sd = state_dict
        self.prefix = prefix
        self.training = training

    def w(self, name: str) -> Tensor:
        return self.sd[f"{self.prefix}.{name}"]

    def has(self, name: str) -> bool:
        return f"{self.prefix}.{name}" in self.sd

    # building blocks ---------------------------------------------------------------------
    def batch_norm(self, x: Tensor, name: str) -> Tensor:
        # Copies of the running stats: in training mode F.batch_norm updates them in place,
        # and the oracle must not change the weights it was given.
        mean = self.w(f"{name}.running_mean").clone()
        var = self.w(f"{name}.running_var").clone()
        return F.batch_norm(x, mean, var, self.w(f"{name}.weight"), self.w(f"{name}.bias"),
                            training=self.training, momentum=BN_MOMENTUM, eps=BN_EPS)

    def conv(self, x: Tensor, name: str, stride: int) -> Tensor:
        """``conv(in, out, k, s)``: Conv2d with bias, padding (k-1)//2, LeakyReLU(0.1)."""
        weight = self.w(f"{name}.0.weight")
        k = weight.shape[-1]
        y = F.conv2d(x, weight, self.w(f"{name}.0.bias"), stride=stride, padding=(k - 1) // 2)
        return F.leaky_relu(y, LEAKY_SLOPE)

    def resblock(self, x: Tensor, name: str, stride: int) -> Tensor:
        """Conv3x3(s)-BN-ReLU-Conv3x3-BN, plus identity or Conv1x1(s)-BN shortcut, then ReLU."""
        out = F.conv2d(x, self.w(f"{name}.conv1.weight"), self.w(f"{name}.conv1.bias"),
                       stride=stride, padding=1)
        out = F.relu(self.batch_norm(out, f"{name}.bn1"))
        out = F.conv2d(out, self.w(f"{name}.conv2.weight"), self.w(f"{name}.conv2.bias"), padding=1)
        out = self.batch_norm(out, f"{name}.bn2")
        if self.has(f"{name}.shortcut.0.weight"):
            residual = F.conv2d(x, self.w(f"{name}.shortcut.0.weight"),
                                self.w(f"{name}.shortcut.0.bias"), stride=stride)
            residual = self.batch_norm(residual, f"{name}.shortcut.1")
        else:
            if stride != 1 or x.shape[1] != out.shape[1]:
                raise KeyError(f"{self.prefix}.{name}: a projection shortcut is needed but missing")
            residual = x
        return F.relu(out + residual)

    def provisioned_resblock(self, x: Tensor, name: str) -> Tensor:
        """RB-NetC's conv3_1: first conv and shortcut conv without bias, and provisioned for
        more input channels than are used; only the first ``x.shape[1]`` are read."""
        c = x.shape[1]
        w1 = self.w(f"{name}.conv1.conv.weight")
        ws = self.w(f"{name}.shortcut.0.conv.weight")
        if w1.shape[1] < c or ws.shape[1] < c:
            raise ValueError(f"{self.prefix}.{name}: provisioned for {w1.shape[1]} channels, got {c}")
        out = F.conv2d(x, w1[:, :c], None, stride=1, padding=1)
        out = F.relu(self.batch_norm(out, f"{name}.bn1"))
        out = F.conv2d(out, self.w(f"{name}.conv2.weight"), self.w(f"{name}.conv2.bias"), padding=1)
        out = self.batch_norm(out, f"{name}.bn2")
        residual = self.batch_norm(F.conv2d(x, ws[:, :c], None), f"{name}.shortcut.1")
        return F.relu(out + residual)

    def deconv(self, x: Tensor, name: str) -> Tensor:
        """ConvTranspose2d 4x4 s2 p1, no bias, then LeakyReLU(0.1)."""
        y = F.conv_transpose2d(x, self.w(f"{name}.0.weight"), None, stride=2, padding=1)
        return F.leaky_relu(y, LEAKY_SLOPE)

    def iconv(self, x: Tensor, name: str) -> Tensor:
        """ConvTranspose2d 3x3 s1 p1 with bias, no activation."""
        return F.conv_transpose2d(x, self.w(f"{name}.weight"), self.w(f"{name}.bias"),
                                  stride=1, padding=1)

    def upflow(self, x: Tensor, name: str) -> Tensor:
        return F.conv_transpose2d(x, self.w(f"{name}.weight"), None, stride=2, padding=1)

    def predict(self, x: Tensor, name: str) -> Tensor:
        return F.conv2d(x, self.w(f"{name}.weight"), None, padding=1)

    # the shared encoder tail and decoder ---------------------------------------------------
    def encoder_tail(self, conv3b: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        conv4a = self.resblock(conv3b, "conv4", 2)
        conv4b = self.resblock(conv4a, "conv4_1", 1)
        conv5a = self.resblock(conv4b, "conv5", 2)
        conv5b = self.resblock(conv5a, "conv5_1", 1)
        conv6a = self.resblock(conv5b, "conv6", 2)
        conv6b = self.resblock(conv6a, "conv6_1", 1)
        return conv4b, conv5b, conv6b

    def decoder(self, conv6b: Tensor, skips: dict[int, Tensor], pred: str,
                base: tuple[Tensor, ...] | None) -> list[Tensor]:
        """From 1/64 up to 1/1. ``skips[s]`` is concatenated at scale ``s`` (5 … 0).

        With ``base`` (RB-NetS), the prediction at scale ``s`` is a residual added to
        ``base[s]`` before that scale's upflow. Returns ``[pr0, …, pr6]``, no final ReLU.
        """
        preds: dict[int, Tensor] = {}
        pr = self.predict(conv6b, f"{pred}6")
        if base is not None:
            pr = pr + base[6]
        preds[6] = pr
        feature = conv6b
        for s in (5, 4, 3, 2, 1, 0):
            upconv = self.deconv(feature, f"upconv{s}")
            upflow = self.upflow(preds[s + 1], f"upflow{s + 1}to{s}")
            iconv = self.iconv(torch.cat((upconv, upflow, skips[s]), 1), f"iconv{s}")
            pr = self.predict(iconv, f"{pred}{s}")
            if base is not None:
                pr = pr + base[s]
            preds[s] = pr
            feature = iconv
        return [preds[s] for s in range(7)]


def build_corr(img_left: Tensor, img_right: Tensor, max_disp: int) -> Tensor:
    """The released point-wise correlation, quirk included: displacements ``>= W`` (and 0)
    get the zero-displacement map over the whole width."""
    B, C, H, W = img_left.shape
    volume = img_left.new_zeros([B, max_disp, H, W])
    for i in range(max_disp):
        if 0 < i < W:
            volume[:, i, :, i:] = (img_left[:, :, :, i:] * img_right[:, :, :, : W - i]).mean(dim=1)
        else:
            volume[:, i, :, :] = (img_left * img_right).mean(dim=1)
    return volume.contiguous()


def warp_right_to_left(x: Tensor, disp: Tensor) -> Tensor:
    """Sample ``x`` at ``(x + disp, y)``; the caller passes ``-d0``."""
    B, _, H, W = x.shape
    xx = torch.arange(W, dtype=x.dtype, device=x.device).view(1, 1, 1, W).expand(B, 1, H, W)
    yy = torch.arange(H, dtype=x.dtype, device=x.device).view(1, 1, H, 1).expand(B, 1, H, W)
    xx = xx + disp
    xx = 2.0 * xx / max(W - 1, 1) - 1.0
    yy = 2.0 * yy / max(H - 1, 1) - 1.0
    grid = torch.cat((xx, yy), 1).permute(0, 2, 3, 1)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


def channel_length(x: Tensor) -> Tensor:
    return torch.sqrt(torch.sum(x * x, dim=1, keepdim=True) + 1e-8)


def _strip_module(state_dict: Mapping[str, Tensor]) -> dict[str, Tensor]:
    return {k[len("module."):] if k.startswith("module.") else k: v for k, v in state_dict.items()}


def reference_forward(state_dict: Mapping[str, Tensor], left: Tensor, right: Tensor,
                      training: bool, max_disp: int = 192
                      ) -> tuple[tuple[Tensor, ...], tuple[Tensor, ...]]:
    """FADNet++ forward from released-layout weights.

    Returns ``(rbnetc_outputs, final_outputs)``, each seven maps, full resolution first.
    ``training`` selects BatchNorm batch statistics (the dict's running stats are not
    changed); otherwise the running statistics are used.
    """
    sd = _strip_module(state_dict)
    extract = _Net(sd, "extract_network", training)
    cunet = _Net(sd, "cunet", training)
    dispnetres = _Net(sd, "dispnetres", training)
    in_ch = left.shape[1]

    # ExtractNet: the left and right images pass separately (separate batch statistics).
    conv1_l = extract.conv(left, "conv1", 2)
    conv2_l = extract.resblock(conv1_l, "conv2", 2)
    conv3a_l = extract.resblock(conv2_l, "conv3", 2)
    conv1_r = extract.conv(right, "conv1", 2)
    conv2_r = extract.resblock(conv1_r, "conv2", 2)
    conv3a_r = extract.resblock(conv2_r, "conv3", 2)

    out_corr = build_corr(conv3a_l, conv3a_r, max_disp=max_disp // 8 + 16)
    out_corr = F.leaky_relu(out_corr, LEAKY_SLOPE)

    # CUNet (RB-NetC)
    redir = cunet.resblock(conv3a_l, "conv_redir", 1)
    conv3b = cunet.provisioned_resblock(torch.cat((redir, out_corr), 1), "conv3_1")
    conv4b, conv5b, conv6b = cunet.encoder_tail(conv3b)
    skips = {5: conv5b, 4: conv4b, 3: conv3b, 2: conv2_l, 1: conv1_l, 0: left[:, :in_ch]}
    c = cunet.decoder(conv6b, skips, "pred_flow", base=None)
    c[0] = F.relu(c[0])
    rbnetc = tuple(c)

    # warp, error, RB-NetS input
    d0 = rbnetc[0]
    warped = warp_right_to_left(right, -d0)
    norm_diff = channel_length(left - warped)
    net2_in = torch.cat((left, right, warped, d0, norm_diff), 1)

    # DispNetRes (RB-NetS)
    r1 = dispnetres.conv(net2_in, "conv1", 2)
    r2 = dispnetres.resblock(r1, "conv2", 2)
    r3a = dispnetres.resblock(r2, "conv3", 2)
    r3b = dispnetres.resblock(r3a, "conv3_1", 1)
    r4b, r5b, r6b = dispnetres.encoder_tail(r3b)
    skips = {5: r5b, 4: r4b, 3: r3b, 2: r2, 1: r1, 0: net2_in[:, :in_ch]}
    final = tuple(F.relu(p) for p in dispnetres.decoder(r6b, skips, "pred_res", base=rbnetc))
    return rbnetc, final
