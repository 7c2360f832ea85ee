"""Reading and writing PFM (Portable Float Map) files, the format of SceneFlow, Middlebury and
ETH3D ground-truth disparities.

A PFM file is a three-line ASCII header followed by raw float32 samples::

    PF            'PF' = 3 channels (RGB), 'Pf' = 1 channel
    960 540       width height
    -1.0          scale: its sign is the byte order (negative = little-endian), |scale| is unused here

The rows are stored bottom-up, so :func:`read_pfm` flips them to the usual top-down order and
:func:`write_pfm` flips them back. Infinite values (Middlebury's "no ground truth") pass
through unchanged.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..files import atomic_open

_WHITESPACE = b" \t\r\n"


def _header_token(data: bytes, pos: int, path: Path) -> tuple[bytes, int]:
    """The next whitespace-delimited header token and the index just past it."""
    while pos < len(data) and data[pos] in _WHITESPACE:
        pos += 1
    end = pos
    while end < len(data) and data[end] not in _WHITESPACE:
        end += 1
    if end == pos:
        raise DataError(f"{path}: truncated PFM header")
    return data[pos:end], end


def read_pfm(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a PFM file into a top-down float32 array: ``(H, W)`` for 'Pf', ``(H, W, 3)`` for 'PF'.

    Raises :class:`DataError` naming ``path`` when the file is missing, has a malformed header
    or holds fewer samples than the header announces.

    >>> disparity = read_pfm("disparity/TRAIN/A/0000/left/0006.pfm")  # doctest: +SKIP
    >>> disparity.shape, disparity.dtype  # doctest: +SKIP
    ((540, 960), dtype('float32'))
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataError(f"{path}: cannot read PFM file ({exc.strerror or exc})") from None
    magic, pos = _header_token(data, 0, path)
    if magic not in (b"PF", b"Pf"):
        raise DataError(f"{path}: not a PFM file (header starts with {magic[:8]!r}, expected 'PF' or 'Pf')")
    channels = 3 if magic == b"PF" else 1
    fields = []
    for _ in range(3):
        token, pos = _header_token(data, pos, path)
        fields.append(token)
    try:
        width, height, scale = int(fields[0]), int(fields[1]), float(fields[2])
    except ValueError:
        raise DataError(f"{path}: malformed PFM header {b' '.join(fields)[:40]!r}") from None
    if width <= 0 or height <= 0 or scale == 0 or not np.isfinite(scale):
        raise DataError(f"{path}: malformed PFM header (size {width}x{height}, scale {scale})")
    # Exactly one whitespace byte ends the header: the first sample may itself start with a
    # byte that looks like whitespace, so skipping "all whitespace" would eat data.
    if pos >= len(data):
        raise DataError(f"{path}: truncated PFM file (no data after the header)")
    pos += 1
    expected = width * height * channels * 4
    if data[pos - 1:pos] == b"\r" and data[pos:pos + 1] == b"\n" and len(data) - pos > expected:
        pos += 1  # a header written with Windows line ends
    if len(data) - pos < expected:
        raise DataError(
            f"{path}: truncated PFM file ({len(data) - pos} data bytes, the header announces {expected} "
            f"for {width}x{height}x{channels})"
        )
    dtype = np.dtype("<f4" if scale < 0 else ">f4")
    samples = np.frombuffer(data, dtype=dtype, count=width * height * channels, offset=pos)
    shape = (height, width, 3) if channels == 3 else (height, width)
    return np.ascontiguousarray(np.flipud(samples.reshape(shape)), dtype=np.float32)


def write_pfm(
    path: str | os.PathLike[str], array: np.ndarray, scale: float = 1.0, *, little_endian: bool = True
) -> None:
    """Write ``array`` (``(H, W)``, ``(H, W, 1)`` or ``(H, W, 3)``) as a float32 PFM file, atomically.

    ``scale`` is the magnitude written in the header (it must be positive); its sign is chosen
    from ``little_endian``, as the format requires. Readers of SceneFlow data ignore it.

    >>> write_pfm("disp0GT.pfm", np.zeros((4, 6), np.float32))  # doctest: +SKIP
    """
    image = np.asarray(array)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3) or 0 in image.shape:
        raise ValueError(f"write_pfm expects an (H, W) or (H, W, 3) array, got shape {image.shape}")
    if not scale > 0:
        raise ValueError(f"write_pfm: scale must be positive (the sign encodes byte order), got {scale}")
    magic = b"PF" if image.ndim == 3 else b"Pf"
    height, width = image.shape[:2]
    signed_scale = -float(scale) if little_endian else float(scale)
    header = magic + b"\n" + f"{width} {height}\n{signed_scale!r}\n".encode("ascii")
    samples = np.flipud(image).astype("<f4" if little_endian else ">f4")
    with atomic_open(path, "wb") as handle:
        handle.write(header)
        handle.write(np.ascontiguousarray(samples).tobytes())
