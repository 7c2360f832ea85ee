"""Middlebury stereo: the MiddEval3 training scenes and the 2014 full-resolution scenes.

::

    MiddEval3:  <root>/trainingF|trainingH|trainingQ/<scene>/im0.png, im1.png, calib.txt,
                                                     disp0GT.pfm, mask0nocc.png
    2014:       <root>/<scene>-perfect/im0.png, im1.png, disp0.pfm, calib.txt

Disparities are PFMs with ``inf`` where there is no ground truth (``valid`` is False there).
``mask0nocc.png`` holds 255 = non-occluded, 128 = occluded, 0 = unknown; ``nonocc`` is
``mask == 255`` and, when a scene has no mask (the 2014 scenes), ``None``. For MiddEval3,
``root`` may be the ``trainingX`` folder itself, which then selects the resolution.

Split rule: scenes sorted by name, every 5th starting with the first is "val"
(:func:`~fadnet_nas.data.sample.every_nth_split`); most evaluations use "all".
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import DataError
from .base import FileStereoDataset, SampleFiles, Transform, require_dir, require_files
from .calib import StereoCalibration, read_calibration
from .decode import read_pfm_disparity
from .sample import Split, check_split, every_nth_split

RESOLUTIONS = ("F", "H", "Q")


def scene_folders(root: Path, marker: str = "im0.png", suffix: str = "") -> list[Path]:
    """Sub-folders of ``root`` ending in ``suffix`` that hold ``marker``, sorted by name."""
    with os.scandir(root) as entries:
        folders = [Path(e.path) for e in entries if e.is_dir() and e.name.endswith(suffix)]
    return sorted(f for f in folders if (f / marker).is_file())


def scene_files(scene: Path, name: str, disparity: str, gt_folder: Path | None = None) -> SampleFiles:
    """``im0.png``/``im1.png`` in ``scene``; ground truth and optional ``mask0nocc.png`` in ``gt_folder``."""
    gt_folder = gt_folder or scene
    mask = gt_folder / "mask0nocc.png"
    return SampleFiles(
        name=name, left=scene / "im0.png", right=scene / "im1.png", disparity=gt_folder / disparity,
        nonocc=mask if mask.is_file() else None,
    )


def scan_middeval3(root: Path, split: Split, resolution: str = "H") -> list[SampleFiles]:
    """The ``split`` scenes of a MiddEval3 ``root``; see the module docstring."""
    check_split(split)
    if resolution not in RESOLUTIONS:
        raise ValueError(f"resolution must be one of {', '.join(RESOLUTIONS)}; got {resolution!r}")
    require_dir(root, "the MiddEval3 root with trainingF, trainingH or trainingQ")
    if root.name in {f"training{r}" for r in RESOLUTIONS}:
        resolution, training = root.name[-1], root
    else:
        training = require_dir(root / f"training{resolution}", f"the MiddEval3 training scenes at resolution {resolution}")
    scenes = scene_folders(training)
    if not scenes:
        raise DataError(f"{training}: no Middlebury scenes (<scene>/im0.png) found")
    chosen = every_nth_split(scenes, split)
    return require_files(scene_files(s, f"middlebury/{resolution}/{s.name}", "disp0GT.pfm") for s in chosen)


def scan_middlebury2014(root: Path, split: Split) -> list[SampleFiles]:
    """The ``split`` scenes among the ``<scene>-perfect`` folders of ``root``."""
    check_split(split)
    require_dir(root, "the Middlebury 2014 root with <scene>-perfect folders")
    scenes = scene_folders(root, suffix="-perfect")
    if not scenes:
        raise DataError(f"{root}: no Middlebury 2014 scenes (<scene>-perfect/im0.png) found")
    chosen = every_nth_split(scenes, split)
    return require_files(scene_files(s, f"middlebury2014/{s.name[: -len('-perfect')]}", "disp0.pfm") for s in chosen)


class PfmSceneDataset(FileStereoDataset):
    """Scene-per-folder data sets with PFM ground truth and a ``calib.txt`` beside ``im0.png``."""

    def read_ground_truth(self, path: Path) -> tuple[np.ndarray, np.ndarray]:
        return read_pfm_disparity(path)

    def calibration(self, index: int) -> StereoCalibration:
        """The parsed ``calib.txt`` of scene ``index`` (a :class:`DataError` if it is missing)."""
        return read_calibration(self.files[index].left.parent / "calib.txt")


class MiddleburyDataset(PfmSceneDataset):
    """MiddEval3 training scenes at resolution "F", "H" (default) or "Q".

    >>> scenes = MiddleburyDataset("/data/MiddEval3", "all", resolution="H")  # doctest: +SKIP
    >>> scenes.calibration(0).ndisp  # doctest: +SKIP
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: Split = "all",
        resolution: Literal["F", "H", "Q"] = "H",
        transform: Transform | None = None,
    ) -> None:
        super().__init__(scan_middeval3(Path(root), split, resolution), transform)


class Middlebury2014Dataset(PfmSceneDataset):
    """The 2014 full-size ``<scene>-perfect`` scenes (``disp0.pfm``, no occlusion mask)."""

    def __init__(self, root: str | os.PathLike[str], split: Split = "all", transform: Transform | None = None) -> None:
        super().__init__(scan_middlebury2014(Path(root), split), transform)
