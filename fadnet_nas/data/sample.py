"""The one sample structure every data set returns, and the split vocabulary they share.

Conventions, identical for every reader and for the synthetic data:

* ``left`` and ``right`` are float32 ``(H, W, 3)`` RGB arrays with values in 0..255.
* ``disparity`` is the float32 ``(H, W)`` disparity of the LEFT view in pixels: left pixel
  ``(x, y)`` matches right pixel ``(x - d, y)``. Pixels without ground truth hold ``0``, never
  NaN or inf, so that a loss multiplied by a mask cannot turn into NaN; the boolean ``valid``
  mask is what says which pixels have ground truth.
* ``nonocc`` is a boolean ``(H, W)`` mask of left pixels that are also visible in the right
  view, already restricted to ``valid``; ``None`` when the data set provides no such mask
  (SceneFlow, Middlebury 2014).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, TypeVar

import numpy as np

Split = Literal["train", "val", "all"]
SPLITS: tuple[str, ...] = ("train", "val", "all")

#: Readers without a published train/val split put every VAL_EVERY-th item (in sorted name
#: order, starting with the first) into "val" and the rest into "train".
VAL_EVERY = 5

T = TypeVar("T")


@dataclass
class StereoSample:
    """One rectified stereo pair with its ground truth; see the module docstring for units."""

    left: np.ndarray
    right: np.ndarray
    disparity: np.ndarray
    valid: np.ndarray
    nonocc: np.ndarray | None
    name: str

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` of the pair."""
        return int(self.left.shape[0]), int(self.left.shape[1])


def check_split(split: str) -> Split:
    """Return ``split`` if it is one of :data:`SPLITS`, else raise ``ValueError``."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {', '.join(SPLITS)}; got {split!r}")
    return split  # type: ignore[return-value]


def every_nth_split(items: Sequence[T], split: Split, every: int = VAL_EVERY) -> list[T]:
    """The fixed sorted-order rule: item ``i`` is in "val" when ``i % every == 0``.

    ``items`` must already be sorted by name so that the split does not depend on the order
    in which the file system lists them.

    >>> every_nth_split(list("abcdefg"), "val")
    ['a', 'f']
    """
    check_split(split)
    if split == "all":
        return list(items)
    want_val = split == "val"
    return [item for i, item in enumerate(items) if (i % every == 0) == want_val]
