"""The output ReLU: released forward, and a gradient that can revive an output pushed below zero."""

from __future__ import annotations

import torch
import torch.nn.functional as F

import fadnet_nas
from fadnet_nas.model.blocks import disparity_relu
from fadnet_nas.training import fadnet_loss

ROUND4 = (1.0, 0, 0, 0, 0, 0, 0)


def test_forward_is_relu_and_backward_only_raises_a_dead_pixel() -> None:
    x = torch.tensor([-2.0, -0.5, 0.0, 0.5, 3.0], requires_grad=True)
    y = disparity_relu(x, training=True)
    assert torch.equal(y, F.relu(x.detach()))
    # a loss that wants every output larger (gradient -1) reaches the pixels at or below zero too
    (-y.sum()).backward()
    assert x.grad.tolist() == [-1.0, -1.0, -1.0, -1.0, -1.0]
    # one that wants them smaller reaches only the positive ones: zero is the floor
    x.grad = None
    disparity_relu(x, training=True).sum().backward()
    assert x.grad.tolist() == [0.0, 0.0, 0.0, 1.0, 1.0]
    # outside training it is the plain op (what traces and exports see)
    assert disparity_relu(x, training=False).grad_fn.name().startswith("Relu")


def test_a_model_whose_outputs_are_all_zero_still_learns_in_round_4() -> None:
    torch.manual_seed(0)
    model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t")).train()
    # push both full-resolution predictions far below zero: every output pixel is 0 after the ReLU
    hooks = [getattr(model, net).get_submodule(name).register_forward_hook(lambda m, i, out: out - 1e4)
             for net, name in (("cunet", "pred_flow0"), ("dispnetres", "pred_res0"))]
    left, right = torch.rand(1, 3, 64, 128), torch.rand(1, 3, 64, 128)
    gt = torch.full((1, 1, 64, 128), 10.0)
    initial, final = model(left, right)
    assert final[0].abs().max() == 0 and initial[0].abs().max() == 0
    loss = fadnet_loss(initial, final, gt, torch.ones_like(gt, dtype=torch.bool), ROUND4, 192)
    loss.backward()
    for hook in hooks:
        hook.remove()
    for name in ("cunet.pred_flow0.weight", "dispnetres.pred_res0.weight"):
        grad = model.get_parameter(name).grad
        assert grad is not None and torch.isfinite(grad).all() and grad.abs().sum() > 0, name
