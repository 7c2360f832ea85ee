"""Stereo data: readers for the standard data sets, the embedded synthetic data, transforms.

Every data set yields a :class:`StereoSample` (RGB 0..255 float32 views, left-view disparity
with a ``valid`` mask, an optional ``nonocc`` mask, a name), or what its ``transform`` makes
of it — usually the tensor dict of :class:`TrainTransform` / :class:`EvalTransform`.

>>> from fadnet_nas.data import build_dataset, TrainTransform, SyntheticConfig
>>> train = build_dataset("synthetic:8", "train", TrainTransform((64, 128)), SyntheticConfig(96, 192))
>>> sorted(train[0])
['disparity', 'left', 'name', 'nonocc', 'right', 'valid']
"""

from ..errors import CorruptSampleError
from .base import FileStereoDataset, SampleFiles, Transform
from .calib import StereoCalibration, read_calibration
from .eth3d import ETH3DDataset
from .kitti import Kitti2012Dataset, Kitti2015Dataset
from .middlebury import Middlebury2014Dataset, MiddleburyDataset
from .pfm import read_pfm, write_pfm
from .registry import (
                       DATA_HELP,
                       DATASETS,
                       DatasetEntry,
                       DataSource,
                       build_dataset,
                       dataset_entry,
                       list_datasets,
                       parse_data_spec,
                       train_and_val,
)
from .sample import SPLITS, Split, StereoSample
from .sceneflow import SceneFlowDataset
from .synthetic import SyntheticConfig, SyntheticStereo, generate_sample
from .transforms import IMAGENET_MEAN, IMAGENET_STD, ColorJitter, EvalTransform, TrainTransform, to_tensors

__all__ = [
    "DATASETS", "DATA_HELP", "IMAGENET_MEAN", "IMAGENET_STD", "SPLITS", "ColorJitter", "CorruptSampleError",
    "DataSource", "DatasetEntry", "ETH3DDataset", "EvalTransform", "FileStereoDataset", "Kitti2012Dataset", "Kitti2015Dataset",
    "Middlebury2014Dataset", "MiddleburyDataset", "SampleFiles", "SceneFlowDataset", "Split", "StereoCalibration",
    "StereoSample", "SyntheticConfig", "SyntheticStereo", "TrainTransform", "Transform", "build_dataset", "dataset_entry",
    "generate_sample", "list_datasets", "parse_data_spec", "train_and_val", "read_calibration", "read_pfm", "to_tensors", "write_pfm",
]
