"""Training any spec: the multi-scale loss, the four-round schedule, the trainer (resume, DDP).

- :mod:`.losses`   — the FADNet++ multi-scale loss on both networks' seven outputs;
- :mod:`.schedule` — the four rounds (loss weights, length, learning rate) as a YAML-able object;
- :mod:`.trainer`  — the loop: deterministic batches, atomic checkpoints, exact resume, DDP.
"""

from .losses import fadnet_loss, multiscale_loss
from .schedule import BUILTIN, Schedule, dump_schedule, load_schedule, sceneflow_schedule, synthetic_schedule
from .trainer import TrainConfig, Trainer, summary_table

__all__ = [
    "BUILTIN", "Schedule", "TrainConfig", "Trainer", "dump_schedule", "fadnet_loss", "load_schedule",
    "multiscale_loss", "sceneflow_schedule", "summary_table", "synthetic_schedule",
]
