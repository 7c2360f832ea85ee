"""Stereo samples as pictures: left, right and colourised disparity PNG files."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..evaluation.visualize import colorize_disparity, write_png
from .sample import StereoSample


def write_preview(sample: StereoSample, out: Path, stem: str) -> list[Path]:
    """Write the left, right and colourised disparity PNGs of ``sample``; return their paths."""
    paths = [out / f"{stem}_{part}.png" for part in ("left", "right", "disparity")]
    for image, path in zip((sample.left, sample.right), paths):
        rgb = np.clip(image, 0, 255).round().astype(np.uint8)
        write_png(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    write_png(paths[2], colorize_disparity(sample.disparity, sample.valid))
    return paths
