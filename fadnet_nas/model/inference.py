"""Loading a trained model for evaluation and prediction: spec + weights, checked together."""

from __future__ import annotations

import torch

from ..errors import CheckpointError
from ..spec import Spec, spec_from_dict
from .checkpoint import load_checkpoint
from .fadnet import FADNet, build_model


def load_trained(spec: Spec, weights: str, device: torch.device) -> FADNet:
    """``build_model(spec)`` with ``weights`` loaded, in eval mode on ``device``.

    A checkpoint that records its spec (ours do) must record this network; released
    checkpoints carry none and are checked by tensor names and shapes only.
    """
    model = build_model(spec)
    checkpoint = load_checkpoint(model, weights)
    recorded = checkpoint.get("spec")
    if isinstance(recorded, dict):
        trained = spec_from_dict(recorded, source=f"{weights}: spec")
        if trained.content_hash != spec.content_hash:
            raise CheckpointError(f"{weights}: holds weights of spec {trained.name!r} ({trained.content_hash}), "
                                  f"not of {spec.name!r} ({spec.content_hash})")
    return model.to(device).eval()
