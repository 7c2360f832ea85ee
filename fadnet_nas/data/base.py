"""What every file-backed data set shares: a list of per-sample file paths found at
construction, decoded lazily per item, optionally passed through a transform.

Layout problems (missing folder, no images, a left image without its right view or ground
truth) are found when the data set is built and raised as one-line :class:`DataError`s; only
decoding happens per item, where failures are :class:`CorruptSampleError`s.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from torch.utils.data import Dataset

from ..errors import DataError
from .decode import check_same_size, read_gray_u8, read_rgb
from .sample import StereoSample

#: A transform maps a raw sample to whatever the loader should yield (usually a tensor dict).
Transform = Callable[[StereoSample], Any]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".ppm", ".webp")


@dataclass(frozen=True)
class SampleFiles:
    """The files of one sample. ``nonocc`` is ``None`` when the data set has no occlusion mask."""

    name: str
    left: Path
    right: Path
    disparity: Path
    nonocc: Path | None = None


def require_dir(path: Path, what: str) -> Path:
    """``path`` if it is a folder, else a :class:`DataError` saying what was expected there."""
    if not path.is_dir():
        state = "is not a folder" if path.exists() else "no such folder"
        raise DataError(f"{path}: {state} (expected {what})")
    return path


def require_files(files: Iterable[SampleFiles]) -> list[SampleFiles]:
    """Check that every right view, ground truth and mask named in ``files`` exists."""
    checked = list(files)
    for sample in checked:
        for role, path in (("right view", sample.right), ("ground truth", sample.disparity), ("occlusion mask", sample.nonocc)):
            if path is not None and not path.is_file():
                raise DataError(f"{path}: missing {role} for left image {sample.left}")
    return checked


def list_images(folder: Path) -> list[Path]:
    """Image files directly in ``folder``, sorted by name."""
    with os.scandir(folder) as entries:
        return sorted(Path(e.path) for e in entries if e.is_file() and e.name.lower().endswith(IMAGE_SUFFIXES))


class FileStereoDataset(Dataset):
    """Base class of the file-backed readers: ``files`` plus a per-data-set ground-truth decoder.

    Indexing returns a :class:`StereoSample`, or ``transform(sample)`` when a transform is set.
    Subclasses implement :meth:`read_ground_truth`.
    """

    def __init__(self, files: Sequence[SampleFiles], transform: Transform | None = None) -> None:
        self.files = list(files)
        self.transform = transform

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, index: int) -> Any:
        sample = self.load(index)
        return sample if self.transform is None else self.transform(sample)

    def load(self, index: int) -> StereoSample:
        """Decode sample ``index`` without applying the transform."""
        files = self.files[index]
        left = read_rgb(files.left)
        right = read_rgb(files.right)
        check_same_size(left, files.left, right, files.right)
        disparity, valid = self.read_ground_truth(files.disparity)
        check_same_size(left, files.left, disparity, files.disparity)
        nonocc = None
        if files.nonocc is not None:
            nonocc = self.read_nonocc(files.nonocc)
            check_same_size(left, files.left, nonocc, files.nonocc)
            nonocc &= valid
        return StereoSample(left=left, right=right, disparity=disparity, valid=valid, nonocc=nonocc, name=files.name)

    def read_ground_truth(self, path: Path) -> tuple[np.ndarray, np.ndarray]:
        """``(disparity float32 with 0 where invalid, valid bool)`` decoded from ``path``."""
        raise NotImplementedError

    def read_nonocc(self, path: Path) -> np.ndarray:
        """Boolean non-occlusion mask; the default reads Middlebury/ETH3D masks (255 = visible)."""
        return read_gray_u8(path) == 255
