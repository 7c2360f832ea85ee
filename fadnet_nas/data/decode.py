"""Decoding the files of one sample: RGB images, 16-bit KITTI disparities, PFM disparities,
occlusion masks.

Everything here runs while a data set is iterated, so every failure is a
:class:`CorruptSampleError` naming the file: a training loop can catch it and skip the sample.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import CorruptSampleError, DataError
from .pfm import read_pfm


def _imread(path: Path, flags: int) -> np.ndarray | None:
    # OpenCV prints its own multi-line warning for a missing file; say it in one line instead
    if not Path(path).is_file():
        raise CorruptSampleError(f"{path}: no such image file", str(path))
    return cv2.imread(str(path), flags)


def read_rgb(path: Path) -> np.ndarray:
    """An 8- or 16-bit colour or grey image as float32 ``(H, W, 3)`` RGB in 0..255."""
    image = _imread(path, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise CorruptSampleError(f"{path}: cannot read image (missing, truncated or not an image)", str(path))
    if image.dtype == np.uint16:
        image = (image / 257.0).astype(np.float32)  # 65535 -> 255
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
    elif image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    else:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image.astype(np.float32, copy=False)


def read_gray_u8(path: Path) -> np.ndarray:
    """A single-channel 8-bit mask image (Middlebury/ETH3D ``mask0nocc.png``) as uint8."""
    mask = _imread(path, cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise CorruptSampleError(f"{path}: cannot read mask image (missing, truncated or not an image)", str(path))
    return mask


def read_kitti_disparity(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """KITTI ground truth: uint16 PNG holding ``disparity * 256``, 0 = no ground truth.

    Returns ``(disparity float32, valid bool)``.
    """
    raw = _imread(path, cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise CorruptSampleError(f"{path}: cannot read KITTI disparity PNG (missing, truncated or not an image)", str(path))
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise CorruptSampleError(
            f"{path}: KITTI disparity must be a single-channel 16-bit PNG, got {raw.dtype} with shape {raw.shape}", str(path)
        )
    valid = raw > 0
    return raw.astype(np.float32) / 256.0, valid


def read_pfm_disparity(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A PFM disparity map; non-finite values (Middlebury/ETH3D inf) are "no ground truth".

    Returns ``(disparity float32 with 0 where invalid, valid bool)``.
    """
    try:
        disparity = read_pfm(path)
    except DataError as exc:
        raise CorruptSampleError(str(exc), str(path)) from None
    if disparity.ndim == 3:
        # SceneFlow's PFMs are single-channel; a 3-channel one keeps disparity in channel 0.
        disparity = np.ascontiguousarray(disparity[:, :, 0])
    valid = np.isfinite(disparity)
    return np.where(valid, disparity, 0.0).astype(np.float32), valid


def check_same_size(reference: np.ndarray, reference_path: Path, other: np.ndarray, other_path: Path) -> None:
    """Raise :class:`CorruptSampleError` naming both files when their heights/widths differ."""
    if reference.shape[:2] != other.shape[:2]:
        ref_h, ref_w = reference.shape[:2]
        oth_h, oth_w = other.shape[:2]
        raise CorruptSampleError(
            f"size mismatch: {reference_path} is {ref_w}x{ref_h} but {other_path} is {oth_w}x{oth_h}", str(other_path)
        )
