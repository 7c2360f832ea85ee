"""Disparity maps as pictures: turbo colour map, PNG written atomically."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..files import atomic_open


def colorize_disparity(disparity: np.ndarray, valid: np.ndarray | None = None, max_disp: float | None = None) -> np.ndarray:
    """BGR uint8 rendering: turbo colours scaled to ``max_disp`` (default: the largest valid
    value), black where not ``valid``."""
    valid = np.isfinite(disparity) if valid is None else valid
    top = max_disp if max_disp is not None else (float(disparity[valid].max()) if valid.any() else 1.0)
    scaled = np.clip(np.nan_to_num(disparity) / max(top, 1e-6) * 255.0, 0, 255).astype(np.uint8)
    colours = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)
    colours[~valid] = 0
    return colours


def write_png(path: str | Path, image: np.ndarray) -> None:
    """Encode ``image`` (BGR or grey, uint8/uint16) as PNG and write it atomically."""
    path = Path(path)
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError(f"{path}: PNG encoding failed")
    with atomic_open(path, "wb") as handle:
        handle.write(encoded.tobytes())
