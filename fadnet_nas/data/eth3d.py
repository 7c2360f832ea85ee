"""ETH3D low-res two-view training scenes in their standard on-disk layout.

::

    <root>/two_view_training/<scene>/im0.png, im1.png, calib.txt
    <root>/two_view_training_gt/<scene>/disp0GT.pfm, mask0nocc.png

The images and the ground truth are two downloads that unpack side by side. Disparities are
PFMs with ``inf`` where there is no ground truth; ``nonocc`` is ``mask0nocc.png == 255``.
ETH3D images are greyscale; they come out as 3 identical RGB channels.

Split rule: scenes sorted by name, every 5th starting with the first is "val"; evaluations
usually take "all".
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import DataError
from .base import SampleFiles, Transform, require_dir, require_files
from .middlebury import PfmSceneDataset, scene_files, scene_folders
from .sample import Split, check_split, every_nth_split


def scan_eth3d(root: Path, split: Split) -> list[SampleFiles]:
    """The ``split`` scenes of an ETH3D two-view ``root``; see the module docstring."""
    check_split(split)
    require_dir(root, "the ETH3D root with two_view_training and two_view_training_gt")
    images = require_dir(root / "two_view_training", "the ETH3D two-view images")
    truth = require_dir(root / "two_view_training_gt", "the ETH3D two-view ground truth")
    scenes = scene_folders(images)
    if not scenes:
        raise DataError(f"{images}: no ETH3D scenes (<scene>/im0.png) found")
    chosen = every_nth_split(scenes, split)
    return require_files(scene_files(s, f"eth3d/{s.name}", "disp0GT.pfm", truth / s.name) for s in chosen)


class ETH3DDataset(PfmSceneDataset):
    """ETH3D two-view training scenes with ground truth.

    >>> scenes = ETH3DDataset("/data/eth3d", "all")  # doctest: +SKIP
    """

    def __init__(self, root: str | os.PathLike[str], split: Split = "all", transform: Transform | None = None) -> None:
        super().__init__(scan_eth3d(Path(root), split), transform)
