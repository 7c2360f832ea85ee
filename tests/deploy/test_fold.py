"""The folded inference copy computes what the model computes, with no BatchNorm and plain convolutions."""

from __future__ import annotations

import pytest
import torch

import fadnet_nas
from fadnet_nas.deploy import inference_copy
from fadnet_nas.model.blocks import ProvisionedConv, StrideOneTransposedConv

from .conftest import _with_statistics


def _relative(a: torch.Tensor, b: torch.Tensor) -> float:
    return ((a - b).abs().max() / b.abs().max()).item()


@pytest.mark.parametrize("block", ["residual", "plain"])
def test_folded_copy_reproduces_the_model(block, pair):
    spec = fadnet_nas.variant("fadnet-t").replace(block=block)
    model = _with_statistics(fadnet_nas.build_model(spec))
    folded = inference_copy(model)
    assert not any(isinstance(m, (torch.nn.BatchNorm2d, StrideOneTransposedConv, ProvisionedConv)) for m in folded.modules())
    assert all(not p.requires_grad for p in folded.parameters())
    left, right = pair(128, 256)
    with torch.no_grad():
        assert _relative(folded(left, right), model(left, right)) < 1e-5


def test_folding_leaves_the_model_untouched(tiny_t, pair):
    before = {k: v.clone() for k, v in tiny_t.state_dict().items()}
    inference_copy(tiny_t)
    after = tiny_t.state_dict()
    assert before.keys() == after.keys() and all(torch.equal(before[k], after[k]) for k in before)


def test_bfloat16_copy_is_finite_and_close(tiny_t, pair):
    left, right = pair(128, 256)
    with torch.no_grad():
        reference = tiny_t(left, right)
        out = inference_copy(tiny_t, torch.bfloat16)(left.bfloat16(), right.bfloat16()).float()
    assert torch.isfinite(out).all()
    assert (out - reference).abs().mean() < 0.05 * reference.abs().mean()
