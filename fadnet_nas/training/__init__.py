"""Training any spec: the multi-scale loss, the four-round schedule, the trainer (resume, DDP).

- :mod:`.losses`         — the FADNet++ multi-scale loss on both networks' seven outputs;
- :mod:`.schedule`       — the four rounds (loss weights, length, learning rate) as a YAML-able object;
- :mod:`.batches`        — the samples and augmentation of every step, as functions of its position;
- :mod:`.helpers`        — helper processes that make each batch together with the training process;
- :mod:`.state`          — what a run records of its init file, random state and weights (checksum);
- :mod:`.config`         — a run's settings (:class:`TrainConfig`), the layout and optimizer they imply;
- :mod:`.trainer`        — the loop: rounds, epochs, steps, stop and exact resume, DDP, NaN guard, moving average;
- :mod:`.run_checkpoint` — ``last.pth`` (its format), ``final.pth`` and ``summary.json``;
- :mod:`.metrics_log`    — epoch rows, curve points, their files (``metrics.csv``, ``curve.csv``, the picture),
  TensorBoard, the printed lines;
- :mod:`.front`          — training every variant a study exported (its ``variants.json``), resumably.
"""

from .config import TRAIN_BACKENDS, TrainConfig
from .front import Front, FrontVariant, VariantRun, front_table, load_front, plan_front, train_front
from .losses import fadnet_loss, matching_loss, multiscale_loss
from .metrics_log import summary_table
from .schedule import BUILTIN, Schedule, dump_schedule, load_schedule, sceneflow_schedule, synthetic_schedule, synthetic_supernet_schedule
from .trainer import TRAINING_REVISION, Trainer

__all__ = [
    "BUILTIN", "TRAINING_REVISION", "TRAIN_BACKENDS", "Front", "FrontVariant", "Schedule", "TrainConfig", "Trainer",
    "VariantRun", "dump_schedule", "fadnet_loss", "front_table", "matching_loss", "load_front", "load_schedule",
    "multiscale_loss", "plan_front", "sceneflow_schedule", "summary_table", "synthetic_schedule", "synthetic_supernet_schedule",
    "train_front",
]
