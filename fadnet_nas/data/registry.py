"""Data sets by name, and the ``--data NAME:PATH[,NAME:PATH…]`` option that picks them.

The registry is data: :data:`DATASETS` maps each name to one :class:`DatasetEntry` (how to build
it, its headline metric, the split scored by default), so adding a data set is one entry, and the
CLIs never branch on names. Several sources form one concatenated data
set — the joint fine-tuning mix (e.g. ``kitti2015:/d/k15,kitti2012:/d/k12``).

``synthetic`` needs no path; ``synthetic:N`` sets its sample count (default 1000 for "train",
100 for "val").
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torch.utils.data import ConcatDataset, Dataset

from ..errors import DataError
from .base import Transform
from .eth3d import ETH3DDataset
from .kitti import Kitti2012Dataset, Kitti2015Dataset
from .middlebury import Middlebury2014Dataset, MiddleburyDataset
from .sample import Split, check_split
from .sceneflow import SceneFlowDataset
from .synthetic import SyntheticConfig, SyntheticStereo, synthetic_stages
from .transforms import EvalTransform

DATA_HELP = (
    "data set(s) as NAME:PATH[,NAME:PATH...], several = one concatenated mix; names: "
    "sceneflow (cleanpass), sceneflow-finalpass, kitti2015, kitti2012, middlebury (MiddEval3), middlebury2014, eth3d, "
    "synthetic (no path; synthetic:N sets the sample count)"
)


@dataclass(frozen=True)
class DataSource:
    """One ``NAME:PATH`` item of ``--data``; ``count`` is only used by ``synthetic``."""

    name: str
    path: Path | None = None
    count: int | None = None


@dataclass(frozen=True)
class DatasetEntry:
    """Everything about one registered data set: how to build it and how it is scored.

    ``headline`` is the figure its benchmark reports, as (metric, pixels): EPE on ``all`` pixels
    (SceneFlow, synthetic), D1-all on ``all`` (KITTI), bad-2.0 on ``noc`` (Middlebury), bad-1.0 on
    ``noc`` (ETH3D). ``cap_max_disp`` drops ground truth at or above the network's ``max_disp``
    when scoring, as the FADNet++ code does on SceneFlow. ``eval_split`` is what ``evaluate``
    scores by default: ``val``, or ``all`` for data sets without a published train/val split.
    """

    build: Callable[[DataSource, Split, Transform | None, SyntheticConfig, int], Dataset]
    needs_path: bool = True
    description: str = ""
    headline: tuple[str, str] = ("epe", "all")
    cap_max_disp: bool = False
    eval_split: Split = "val"
    preset: str | None = None  # generated on the fly from this synthetic preset: no path, an optional count


def _from_folder(cls: type, **options: Any) -> Callable[[DataSource, Split, Transform | None, SyntheticConfig, int], Dataset]:
    def build(source: DataSource, split: Split, transform: Transform | None, _config: SyntheticConfig, _seed: int) -> Dataset:
        return cls(source.path, split, transform=transform, **options)

    return build


def _synthetic(preset: str) -> Callable[[DataSource, Split, Transform | None, SyntheticConfig, int], Dataset]:
    def build(source: DataSource, split: Split, transform: Transform | None, config: SyntheticConfig, seed: int) -> Dataset:
        # the given config sets the size; the preset sets what the scenes hold, round by round
        stages = synthetic_stages(preset, config.height, config.width)
        return SyntheticStereo(source.count, split, seed=seed, transform=transform, stages=stages)

    return build


#: The largest ``synthetic:N`` (scenes are generated on the fly, but indices must stay sane).
MAX_SYNTHETIC_SAMPLES = 10_000_000

_SCENEFLOW = dict(headline=("epe", "all"), cap_max_disp=True)
_KITTI = dict(headline=("d1_all", "all"))
_MIDDLEBURY = dict(headline=("bad_2", "noc"), eval_split="all")

DATASETS: Mapping[str, DatasetEntry] = {
    "sceneflow": DatasetEntry(_from_folder(SceneFlowDataset), description="SceneFlow cleanpass; val = FlyingThings3D TEST",
                              **_SCENEFLOW),
    "sceneflow-finalpass": DatasetEntry(_from_folder(SceneFlowDataset, pass_name="finalpass"),
                                        description="SceneFlow finalpass; val = FlyingThings3D TEST", **_SCENEFLOW),
    "kitti2015": DatasetEntry(_from_folder(Kitti2015Dataset), description="KITTI 2015 training; val = every 5th frame",
                              **_KITTI),
    "kitti2012": DatasetEntry(_from_folder(Kitti2012Dataset), description="KITTI 2012 training; val = every 5th frame",
                              **_KITTI),
    "middlebury": DatasetEntry(_from_folder(MiddleburyDataset),
                               description="MiddEval3 training (H unless PATH is trainingF/Q)", **_MIDDLEBURY),
    "middlebury2014": DatasetEntry(_from_folder(Middlebury2014Dataset), description="Middlebury 2014 <scene>-perfect",
                                   **_MIDDLEBURY),
    "eth3d": DatasetEntry(_from_folder(ETH3DDataset), description="ETH3D two-view training",
                          headline=("bad_1", "noc"), eval_split="all"),
    "synthetic": DatasetEntry(_synthetic("default"), needs_path=False, preset="default",
                              description="procedural stereo pairs, easy to hard over the four rounds (the default)",
                              **_SCENEFLOW),
    "synthetic-flyingthings": DatasetEntry(_synthetic("flyingthings"), needs_path=False, preset="flyingthings",
                                           description="procedural FlyingThings3D-like pairs (the default before 0.3)",
                                           **_SCENEFLOW),
    "synthetic-sanity": DatasetEntry(_synthetic("sanity"), needs_path=False, preset="sanity",
                                     description="the easiest procedural pairs (1-2 fronto-parallel objects, max disp W/8): "
                                                 "learnt within a few hundred CPU steps", **_SCENEFLOW),
}


def list_datasets() -> list[str]:
    """Names of the registered data sets."""
    return list(DATASETS)


def dataset_entry(name: str) -> DatasetEntry:
    """The registry entry of ``name``; an unknown name is a :class:`DataError`."""
    if name not in DATASETS:
        close = difflib.get_close_matches(name, DATASETS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise DataError(f"unknown data set {name!r} (known: {', '.join(DATASETS)}){hint}")
    return DATASETS[name]


def _parse_item(item: str, text: str, what: str) -> DataSource:
    name, sep, rest = item.partition(":")
    name, rest = name.strip().lower(), rest.strip()
    if name not in DATASETS:
        close = difflib.get_close_matches(name, DATASETS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise DataError(f"{what} {text!r}: unknown data set {name!r} (known: {', '.join(DATASETS)}){hint}", field=what)
    if not DATASETS[name].needs_path:
        if not rest:
            return DataSource(name)
        if not rest.isdigit() or not 1 <= int(rest) <= MAX_SYNTHETIC_SAMPLES:
            raise DataError(f"{what} {text!r}: {name} takes no path, only an optional sample count {name}:N "
                            f"with 1 <= N <= {MAX_SYNTHETIC_SAMPLES}", field=what)
        return DataSource(name, count=int(rest))
    if not sep or not rest:
        raise DataError(f"{what} {text!r}: {name} needs a folder, as {name}:PATH", field=what)
    return DataSource(name, Path(rest).expanduser())


def parse_data_spec(text: str, what: str = "data") -> list[DataSource]:
    """Parse ``NAME:PATH[,NAME:PATH…]``; unknown names and missing paths are :class:`DataError` about ``what``.

    Only the first ``:`` of an item separates the name, so paths may contain colons.

    >>> parse_data_spec("kitti2015:/data/kitti,synthetic:64")
    [DataSource(name='kitti2015', path=PosixPath('/data/kitti'), count=None), DataSource(name='synthetic', path=None, count=64)]
    """
    items = [item.strip() for item in text.split(",")]
    if not text.strip() or any(not item for item in items):
        raise DataError(f"{what} {text!r}: expected NAME:PATH[,NAME:PATH...] with no empty items", field=what)
    return [_parse_item(item, text, what) for item in items]


def build_dataset(
    data: str | Sequence[DataSource],
    split: Split = "train",
    transform: Transform | None = None,
    synthetic: SyntheticConfig | None = None,
    seed: int = 0,
    what: str = "data",
) -> Dataset:
    """The data set(s) named by ``data`` for ``split``, concatenated when there are several.

    ``synthetic`` and ``seed`` configure ``synthetic`` sources only. Layout problems raise a
    one-line :class:`DataError` here, before any training starts; ``what`` is what the errors name ``data``.

    >>> train = build_dataset("synthetic:16", "train", synthetic=SyntheticConfig(64, 128))
    >>> len(train)
    16
    """
    check_split(split)
    sources = parse_data_spec(data, what) if isinstance(data, str) else list(data)
    if not sources:
        raise DataError("no data set given", field=what)
    for source in sources:
        if source.name not in DATASETS:
            raise DataError(f"unknown data set {source.name!r} (known: {', '.join(DATASETS)})", field=what)
        if DATASETS[source.name].needs_path and source.path is None:
            raise DataError(f"{source.name} needs a folder, as {source.name}:PATH", field=what)
    config = synthetic if synthetic is not None else SyntheticConfig()
    parts = []
    for source in sources:
        try:
            parts.append(DATASETS[source.name].build(source, split, transform, config, seed))
        except DataError as error:  # a reader's complaint about its folder: said as about this setting
            if error.field is not None:
                raise
            raise DataError(str(error), field=what) from None
    return parts[0] if len(parts) == 1 else ConcatDataset(parts)


def train_and_val(data: str, crop: tuple[int, int], train_samples: int, val_samples: int, seed: int = 0):  # noqa: ANN201
    """(train, val) data sets of ``data`` for a run in memory (the search's proxy, a supernet).

    Generated sets are sized by ``crop`` and hold ``train_samples`` / ``val_samples`` pairs; others are
    read as they are (val: their val split).
    """
    synthetic = SyntheticConfig(*crop)
    generated = ":" not in data and dataset_entry(data).preset is not None
    train = build_dataset(f"{data}:{train_samples}" if generated else data, "train", synthetic=synthetic, seed=seed)
    val = build_dataset(f"{data}:{val_samples}" if generated else data, "val", EvalTransform(), synthetic=synthetic, seed=seed)
    return train, val
