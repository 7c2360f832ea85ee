"""One registry entry per data set carries how it is built and how it is scored."""

from __future__ import annotations

import pytest

from fadnet_nas.data import DATASETS, dataset_entry, list_datasets
from fadnet_nas.errors import DataError
from fadnet_nas.evaluation.metrics import StereoMetrics


@pytest.mark.parametrize("name", list_datasets())
def test_every_entry_names_a_real_headline_and_split(name):
    entry = dataset_entry(name)
    metric, pixels = entry.headline
    assert metric in StereoMetrics.__dataclass_fields__ and pixels in ("all", "noc")
    assert entry.eval_split in ("val", "all") and entry.description


def test_the_benchmarks_headlines():
    assert DATASETS["kitti2015"].headline == ("d1_all", "all") and DATASETS["eth3d"].headline == ("bad_1", "noc")
    assert DATASETS["middlebury"].eval_split == "all" and DATASETS["sceneflow"].cap_max_disp


def test_an_unknown_name_suggests_the_closest():
    with pytest.raises(DataError, match="did you mean 'kitti2015'"):
        dataset_entry("kitti2051")
