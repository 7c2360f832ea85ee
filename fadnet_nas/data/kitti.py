"""KITTI 2015 and KITTI 2012 stereo training sets in their standard on-disk layout.

::

    KITTI 2015: <root>/training/image_2|image_3|disp_occ_0|disp_noc_0/000000_10.png
    KITTI 2012: <root>/training/colored_0|colored_1|disp_occ|disp_noc/000000_10.png

Only the ``_10`` frames have ground truth. Disparities are uint16 PNGs holding
``disparity * 256`` with 0 = no ground truth; ``nonocc`` is ``disp_noc > 0``. ``root`` may also
be the ``training`` folder itself. Without ``disp_noc*`` the mask is ``None``.

Split rule: frames sorted by name; every 5th frame starting with the first (000000, 000005, …)
is "val", the rest "train" — unless ``val_list`` names a text file of frame ids (one per line,
``000005`` or ``000005_10.png``; ``#`` starts a comment), which then defines "val" exactly.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError
from .base import FileStereoDataset, SampleFiles, Transform, list_images, require_dir
from .decode import read_kitti_disparity
from .sample import Split, check_split, every_nth_split


@dataclass(frozen=True)
class KittiLayout:
    """Folder names of one KITTI edition below ``training/``."""

    edition: str
    left: str
    right: str
    disp_occ: str
    disp_noc: str


KITTI2015 = KittiLayout("KITTI 2015", "image_2", "image_3", "disp_occ_0", "disp_noc_0")
KITTI2012 = KittiLayout("KITTI 2012", "colored_0", "colored_1", "disp_occ", "disp_noc")


def _frame_id(name: str) -> str:
    return name.split(".")[0].split("_")[0]


def read_frame_list(path: Path) -> set[str]:
    """Frame ids listed in a split file; see the module docstring for the format."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read frame list ({exc})") from None
    ids = {_frame_id(Path(line.split("#")[0].strip()).name) for line in lines if line.split("#")[0].strip()}
    if not ids:
        raise DataError(f"{path}: frame list is empty")
    return ids


def scan_kitti(root: Path, layout: KittiLayout, split: Split, val_list: Path | None = None) -> list[SampleFiles]:
    """The ``split`` samples of a KITTI ``root`` in ``layout``; see the module docstring."""
    check_split(split)
    require_dir(root, f"the {layout.edition} root with training/{layout.left}")
    training = root / "training" if (root / "training").is_dir() or not (root / layout.left).is_dir() else root
    left_dir = require_dir(training / layout.left, f"the {layout.edition} left images")
    right_dir = require_dir(training / layout.right, f"the {layout.edition} right images")
    occ_dir = require_dir(training / layout.disp_occ, f"the {layout.edition} ground-truth disparities")
    noc_dir = training / layout.disp_noc
    has_noc = noc_dir.is_dir()
    lefts = [p for p in list_images(left_dir) if p.stem.endswith("_10")]
    if not lefts:
        raise DataError(f"{left_dir}: no {layout.edition} frames (*_10.png) found")
    if val_list is None:
        chosen = every_nth_split(lefts, split)
    else:
        wanted = read_frame_list(val_list)
        known = {_frame_id(p.name) for p in lefts}
        unknown = sorted(wanted - known)
        if unknown:
            raise DataError(f"{val_list}: frame {unknown[0]} is not in {left_dir}")
        chosen = [p for p in lefts if split == "all" or ((_frame_id(p.name) in wanted) == (split == "val"))]
    rights, occs = set(os.listdir(right_dir)), set(os.listdir(occ_dir))
    nocs = set(os.listdir(noc_dir)) if has_noc else set()
    files = []
    for left in chosen:
        if left.name not in rights:
            raise DataError(f"{right_dir / left.name}: missing right view for left image {left}")
        if left.name not in occs:
            raise DataError(f"{occ_dir / left.name}: missing ground truth for left image {left}")
        if has_noc and left.name not in nocs:
            raise DataError(f"{noc_dir / left.name}: missing non-occluded ground truth for left image {left}")
        files.append(
            SampleFiles(
                name=left.stem, left=left, right=right_dir / left.name, disparity=occ_dir / left.name,
                nonocc=noc_dir / left.name if has_noc else None,
            )
        )
    return files


class KittiDataset(FileStereoDataset):
    """A KITTI stereo training set; use :class:`Kitti2015Dataset` or :class:`Kitti2012Dataset`."""

    layout: KittiLayout = KITTI2015

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: Split = "train",
        val_list: str | os.PathLike[str] | None = None,
        transform: Transform | None = None,
    ) -> None:
        files = scan_kitti(Path(root), self.layout, split, Path(val_list) if val_list is not None else None)
        super().__init__(files, transform)

    def read_ground_truth(self, path: Path) -> tuple[np.ndarray, np.ndarray]:
        return read_kitti_disparity(path)

    def read_nonocc(self, path: Path) -> np.ndarray:
        return read_kitti_disparity(path)[1]


class Kitti2015Dataset(KittiDataset):
    """KITTI 2015 (``image_2``/``image_3``/``disp_occ_0``/``disp_noc_0``).

    >>> val = Kitti2015Dataset("/data/kitti2015", "val")  # doctest: +SKIP
    """

    layout = KITTI2015


class Kitti2012Dataset(KittiDataset):
    """KITTI 2012 (``colored_0``/``colored_1``/``disp_occ``/``disp_noc``)."""

    layout = KITTI2012
