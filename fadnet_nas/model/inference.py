"""A trained model for evaluation and prediction (spec + weights, checked together), and prediction
on a pair of images of any size."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from ..data.transforms import normalize_image
from ..spec import Spec
from .checkpoint import check_recorded_spec, load_checkpoint
from .fadnet import FADNet, build_model
from .padding import run_padded


def load_trained(spec: Spec, weights: str, device: torch.device, trust: bool = False) -> FADNet:
    """``build_model(spec)`` with ``weights`` loaded, in eval mode on ``device``.

    A checkpoint that records its spec (ours do) must record this network; released
    checkpoints carry none and are checked by tensor names and shapes only.
    """
    model = build_model(spec)
    check_recorded_spec(load_checkpoint(model, weights, trust), spec, str(weights))
    return model.to(device).eval()


def predict_pair(model: torch.nn.Module, left: np.ndarray, right: np.ndarray, device: torch.device,
                 size: tuple[int, int] | None = None) -> np.ndarray:
    """Disparity ``(H, W)`` in pixels for RGB 0..255 views of any (equal) size.

    ``size`` runs the network at ``(height, width)``: the views are resized to it and the
    disparity is resized back to ``(H, W)`` and scaled by ``W / width``.
    """
    height, width = left.shape[:2]
    if size is not None and size != (height, width):
        left = cv2.resize(left, (size[1], size[0]), interpolation=cv2.INTER_AREA)
        right = cv2.resize(right, (size[1], size[0]), interpolation=cv2.INTER_AREA)
    left_t = normalize_image(left).unsqueeze(0).to(device)
    right_t = normalize_image(right).unsqueeze(0).to(device)
    with torch.inference_mode():
        disparity = run_padded(model, left_t, right_t)[0, 0].float().cpu().numpy()
    if disparity.shape != (height, width):
        scale = width / disparity.shape[1]
        disparity = cv2.resize(disparity, (width, height), interpolation=cv2.INTER_LINEAR) * scale
    return disparity
