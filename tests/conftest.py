"""Shared fixtures."""

from __future__ import annotations

import pytest


@pytest.fixture
def tiny_spec():
    import fadnet_nas

    return fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)


@pytest.fixture(autouse=True)
def _restore_grad_mode():
    """Commands run in-process (``info``, ``profile`` ...) switch autograd off for their process: give it back."""
    import torch

    enabled = torch.is_grad_enabled()
    yield
    torch.set_grad_enabled(enabled)
