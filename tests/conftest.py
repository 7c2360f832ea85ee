"""Shared fixtures."""

from __future__ import annotations

import os

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    # one worker per core (``pytest -n 2``): each worker, and every process it starts, runs torch on
    # one thread, so that two workers do not oversubscribe the cores (oneDNN slows down sharply when they do)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")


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
