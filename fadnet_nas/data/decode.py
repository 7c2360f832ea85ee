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

#: the sample types of a photograph or a scan: 8 and 16 bits (a TIFF may hold int32 or float data)
IMAGE_DTYPES = (np.uint8, np.uint16)
#: grey, BGR and BGRA
IMAGE_CHANNELS = (1, 3, 4)


def _kind_of_file(path: Path) -> str:
    """What the first bytes say the file holds (for messages about files whose name says otherwise)."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError:
        return "an unreadable file"
    for magic, kind in ((b"\x89PNG", "PNG"), (b"II*\x00", "TIFF"), (b"MM\x00*", "TIFF"), (b"\xff\xd8", "JPEG"),
                        (b"RIFF", "WebP"), (b"BM", "BMP"), (b"P", "PFM/PPM")):
        if head.startswith(magic):
            return f"{kind} data"
    return "not an image" if head else "an empty file"


def _imread(path: Path, what: str = "image") -> np.ndarray:
    """The file's pixels as stored (``IMREAD_UNCHANGED``), or a one-line :class:`CorruptSampleError` naming it.

    OpenCV logs its own multi-line messages for files it cannot decode (a 5-channel TIFF, a truncated PNG);
    they are silenced here, since the error below says it in one line.
    """
    if not Path(path).is_file():
        raise CorruptSampleError(f"{path}: no such {what} file", str(path))
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    try:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        image = None
    finally:
        cv2.utils.logging.setLogLevel(level)
    if image is None:
        kind = _kind_of_file(path)
        why = (f"{kind} that OpenCV cannot decode: truncated, or an unsupported channel count or sample type"
               if kind.endswith(" data") else kind)
        raise CorruptSampleError(f"{path}: cannot read {what} ({why})", str(path))
    return image


def _check_image(image: np.ndarray, path: Path, what: str, dtypes: tuple = IMAGE_DTYPES,
                 channels: tuple[int, ...] = IMAGE_CHANNELS) -> np.ndarray:
    count = 1 if image.ndim == 2 else image.shape[2]
    if image.dtype not in dtypes or count not in channels or image.ndim not in (2, 3):
        bits = " or ".join(f"{np.dtype(d).itemsize * 8}-bit" for d in dtypes)
        raise CorruptSampleError(
            f"{path}: holds {_kind_of_file(path)} of {count} channel(s) of {image.dtype}; a {what} must be "
            f"{bits} with {', '.join(map(str, channels))} channel(s)", str(path))
    return image


def read_rgb(path: Path) -> np.ndarray:
    """An 8- or 16-bit colour or grey image as float32 ``(H, W, 3)`` RGB in 0..255."""
    image = _check_image(_imread(path), path, "colour or grey image")
    if image.dtype == np.uint16:
        image = (image / 257.0).astype(np.float32)  # 65535 -> 255
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
    elif image.shape[2] == 1:
        image = cv2.cvtColor(image[:, :, 0], cv2.COLOR_GRAY2RGB)
    elif image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    else:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image.astype(np.float32, copy=False)


def read_gray_u8(path: Path) -> np.ndarray:
    """A single-channel 8-bit mask image (Middlebury/ETH3D ``mask0nocc.png``) as uint8 (a colour one made grey)."""
    mask = _check_image(_imread(path, "mask image"), path, "mask image", dtypes=(np.uint8,))
    if mask.ndim == 3:
        mask = mask[:, :, 0] if mask.shape[2] == 1 else cv2.cvtColor(
            mask, cv2.COLOR_BGRA2GRAY if mask.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    return mask


def read_kitti_disparity(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """KITTI ground truth: uint16 PNG holding ``disparity * 256``, 0 = no ground truth.

    Returns ``(disparity float32, valid bool)``.
    """
    raw = _imread(path, "KITTI disparity PNG")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise CorruptSampleError(
            f"{path}: KITTI disparity must be a single-channel 16-bit PNG, got {_kind_of_file(path)} of {raw.dtype} "
            f"with shape {raw.shape}", str(path))
    valid = raw > 0
    return raw.astype(np.float32) / 256.0, valid


def read_pfm_disparity(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A PFM disparity map; non-finite values (Middlebury/ETH3D inf, NaN) are "no ground truth".

    A negative disparity is not one of a left view (the point would lie behind the cameras): such a file is
    corrupt (or flow, not disparity), a :class:`CorruptSampleError` naming it.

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
    negative = valid & (disparity < 0)
    if negative.any():
        raise CorruptSampleError(f"{path}: {int(negative.sum())} pixel(s) of negative disparity (down to "
                                 f"{float(disparity[negative].min()):g}); a disparity map holds values >= 0", str(path))
    return np.where(valid, disparity, 0.0).astype(np.float32), valid


def check_same_size(reference: np.ndarray, reference_path: Path, other: np.ndarray, other_path: Path) -> None:
    """Raise :class:`CorruptSampleError` naming both files when their heights/widths differ."""
    if reference.shape[:2] != other.shape[:2]:
        ref_h, ref_w = reference.shape[:2]
        oth_h, oth_w = other.shape[:2]
        raise CorruptSampleError(
            f"size mismatch: {reference_path} is {ref_w}x{ref_h} but {other_path} is {oth_w}x{oth_h}", str(other_path)
        )
