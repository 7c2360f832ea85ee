"""Shared fixtures."""

from __future__ import annotations

import pytest


@pytest.fixture
def tiny_spec():
    import fadnet_nas

    return fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)
