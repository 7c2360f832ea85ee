from __future__ import annotations

import pytest
import torch

import fadnet_nas


def _with_statistics(model: torch.nn.Module, seed: int = 0) -> torch.nn.Module:
    """Give every BatchNorm non-trivial statistics and affine parameters, so that folding them is tested."""
    generator = torch.Generator().manual_seed(seed)
    for module in model.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            n = module.num_features
            module.running_mean.copy_(torch.randn(n, generator=generator) * 0.1)
            module.running_var.copy_(torch.rand(n, generator=generator) + 0.5)
            module.weight.data.copy_(torch.rand(n, generator=generator) + 0.5)
            module.bias.data.copy_(torch.randn(n, generator=generator) * 0.1)
    return model.eval()


@pytest.fixture
def tiny_t():
    torch.manual_seed(0)
    return _with_statistics(fadnet_nas.build_model(fadnet_nas.variant("fadnet-t")))


@pytest.fixture
def pair():
    generator = torch.Generator().manual_seed(1)
    return lambda h, w: (torch.randn(1, 3, h, w, generator=generator), torch.randn(1, 3, h, w, generator=generator))
