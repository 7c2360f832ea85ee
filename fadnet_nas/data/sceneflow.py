"""SceneFlow (FlyingThings3D, Driving, Monkaa) in its standard on-disk layout.

::

    <root>/FlyingThings3D/frames_cleanpass/TRAIN|TEST/A|B|C/0000/left|right/0006.png
    <root>/FlyingThings3D/disparity/TRAIN|TEST/A|B|C/0000/left/0006.pfm
    <root>/Driving/frames_cleanpass/15mm_focallength/scene_forwards/fast/left|right/0001.png
    <root>/Driving/disparity/15mm_focallength/scene_forwards/fast/left/0001.pfm
    <root>/Monkaa/frames_cleanpass/a_rain_of_stones_x2/left|right/0000.png
    <root>/Monkaa/disparity/a_rain_of_stones_x2/left/0000.pfm

``frames_finalpass`` replaces ``frames_cleanpass`` for ``pass_name="finalpass"``.

Split rule (the one FADNet, PSMNet and most SceneFlow papers use): "val" is FlyingThings3D
``TEST``; "train" is FlyingThings3D ``TRAIN`` plus all of Driving and Monkaa; "all" is both.
Subsets missing from ``root`` are skipped, but at least one must be there. SceneFlow has no
occlusion mask, so ``nonocc`` is ``None``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import DataError
from .base import FileStereoDataset, SampleFiles, Transform, list_images, require_dir
from .decode import read_pfm_disparity
from .sample import Split, check_split

SUBSETS: tuple[str, ...] = ("FlyingThings3D", "Driving", "Monkaa")
PASSES: tuple[str, ...] = ("cleanpass", "finalpass")
#: The only subset with a published held-out part; its first folder level is TRAIN or TEST.
_SPLIT_SUBSET = "FlyingThings3D"
_SPLIT_FOLDERS = {"train": ("TRAIN",), "val": ("TEST",), "all": ("TRAIN", "TEST")}


def _left_folders(frames: Path) -> list[Path]:
    """Every folder called ``left`` below ``frames``, sorted, without following links twice."""
    found = []
    for folder, subfolders, _files in os.walk(frames):
        if "left" in subfolders:
            found.append(Path(folder) / "left")
        subfolders[:] = sorted(d for d in subfolders if d not in ("left", "right"))
    return sorted(found)


def _scan_subset(subset_root: Path, pass_name: str, split: Split) -> list[SampleFiles]:
    frames = require_dir(subset_root / f"frames_{pass_name}", f"the {subset_root.name} images of the {pass_name} pass")
    disparity_root = require_dir(subset_root / "disparity", f"the {subset_root.name} disparity PFMs")
    if subset_root.name == _SPLIT_SUBSET:
        tops = [frames / top for top in _SPLIT_FOLDERS[split]]
        for top in tops:
            require_dir(top, f"the FlyingThings3D {top.name} part")
    elif split == "val":
        return []
    else:
        tops = [frames]
    files = []
    for top in tops:
        for left_dir in _left_folders(top):
            relative = left_dir.relative_to(frames)
            right_dir = left_dir.parent / "right"
            disp_dir = disparity_root / relative
            lefts = list_images(left_dir)
            if not lefts:
                continue
            rights = set(os.listdir(right_dir)) if right_dir.is_dir() else set()
            disps = set(os.listdir(disp_dir)) if disp_dir.is_dir() else set()
            for left in lefts:
                if left.name not in rights:
                    raise DataError(f"{right_dir / left.name}: missing right view for left image {left}")
                disp_name = left.stem + ".pfm"
                if disp_name not in disps:
                    raise DataError(f"{disp_dir / disp_name}: missing ground truth for left image {left}")
                name = f"{subset_root.name}/{pass_name}/{relative.parent.as_posix()}/{left.stem}"
                files.append(SampleFiles(name=name, left=left, right=right_dir / left.name, disparity=disp_dir / disp_name))
    return files


def scan_sceneflow(
    root: Path, split: Split, pass_name: str = "cleanpass", subsets: Sequence[str] = SUBSETS
) -> list[SampleFiles]:
    """The samples of ``split`` under a SceneFlow ``root``; see the module docstring."""
    check_split(split)
    if pass_name not in PASSES:
        raise ValueError(f"pass_name must be one of {', '.join(PASSES)}; got {pass_name!r}")
    require_dir(root, "the SceneFlow root with FlyingThings3D, Driving and/or Monkaa")
    present = [root / s for s in subsets if (root / s).is_dir()]
    if not present:
        raise DataError(f"{root}: none of the SceneFlow subsets {', '.join(subsets)} found in this folder")
    files = [f for subset_root in present for f in _scan_subset(subset_root, pass_name, split)]
    if not files:
        raise DataError(f"{root}: no SceneFlow {split} images found in {', '.join(p.name for p in present)} ({pass_name})")
    return files


class SceneFlowDataset(FileStereoDataset):
    """SceneFlow stereo pairs with PFM disparities; ``pass_name`` is "cleanpass" or "finalpass".

    >>> train = SceneFlowDataset("/data/sceneflow", "train")  # doctest: +SKIP
    >>> sample = train[0]  # StereoSample: left, right, disparity, valid, nonocc=None, name
    """

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: Split = "train",
        pass_name: Literal["cleanpass", "finalpass"] = "cleanpass",
        subsets: Sequence[str] = SUBSETS,
        transform: Transform | None = None,
    ) -> None:
        super().__init__(scan_sceneflow(Path(root), split, pass_name, subsets), transform)

    def read_ground_truth(self, path: Path) -> tuple[np.ndarray, np.ndarray]:
        return read_pfm_disparity(path)
