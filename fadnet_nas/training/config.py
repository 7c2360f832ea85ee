"""A training run's settings (:class:`TrainConfig`) and what they imply: the layout it trains in, its optimizer."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from ..spec import Spec
from .schedule import Schedule


@dataclass
class TrainConfig:
    """Everything a run needs besides the data sets."""

    spec: Spec
    schedule: Schedule
    out_dir: Path | None  # None: train in memory, write nothing (the search's accuracy proxy)
    batch_size: int = 4
    crop_size: tuple[int, int] = (384, 768)
    device: str = "cpu"
    seed: int = 0
    workers: int = 0
    amp: bool | None = None  # None: on for CUDA
    val_samples: int | None = 50
    independent_jitter: bool = False
    rank: int = 0
    world_size: int = 1
    progress: bool = True
    data_name: str = "synthetic"
    report: bool = True  # print one line per epoch
    #: steps between learning-curve points (validation EPE on ``curve_samples`` pairs, at most ``val_samples``, and the train EPE
    #: since the last point); None: about ``curve_points`` points over a run that writes a folder, none in memory; 0: none
    curve_every: int | None = None
    #: about how many curve points a run gets when ``curve_every`` is None
    curve_points: int = 40
    curve_samples: int = 16
    jitter: bool = True  # colour jitter of the training crops
    #: start from the weights of this checkpoint (ours, a final.pth/last.pth, or a released one) instead of the
    #: seed's random ones; a checkpoint that records a spec must record this network
    init: Path | None = None
    #: UNSAFE: let ``init`` and :meth:`Trainer.resume` read checkpoints that hold arbitrary Python objects
    trust_checkpoint: bool = False
    #: clip the gradients' total norm to this before each optimizer step (None: no clipping). AMSGrad keeps the
    #: largest second moment it has seen, so one exploding step would slow those weights for the rest of the run
    grad_clip: float | None = None
    #: "eager", or "compiled": the forward and backward through ``torch.compile`` (AOTAutograd + Inductor), which
    #: fuses the elementwise work around the convolutions; it compiles on the first steps (minutes on two CPU cores,
    #: so the embedded CPU default stays eager). A supernet trains eagerly: each covered pair would be a compile.
    train_backend: str = "eager"
    #: train in channels_last (True) or NCHW (False); None: channels_last on the CPU (see :func:`training_layout`)
    channels_last: bool | None = None
    #: a supernet's sandwich step on the CPU runs its subnets at once, in Python threads that share the intra-op
    #: threads (:meth:`~fadnet_nas.supernet.training.SupernetTrainer.thread_groups`); False: one after another
    parallel_subnets: bool = True
    #: with ``workers=0``, helper processes that make each batch's samples together with the training process when
    #: the step needs it (:mod:`~fadnet_nas.training.helpers`; the same batches to the bit); None: one fewer than the
    #: step's intra-op threads (a supernet: none, its idle sandwich thread makes the next batch); 0: none
    batch_helpers: int | None = None


TRAIN_BACKENDS = ("eager", "compiled")


def training_layout(model: torch.nn.Module, device: torch.device, channels_last: bool | None = None) -> torch.memory_format:
    """The layout a run trains ``model`` in: with ``channels_last`` None, channels_last on the CPU, where
    oneDNN's NHWC convolutions (forward and backward) are the faster ones, and NCHW elsewhere (a supernet
    too: its subnets run in its layout); a model that keeps NCHW in both modes always trains NCHW."""
    if getattr(model, "inference_memory_format", None) == torch.contiguous_format:
        return torch.contiguous_format
    if channels_last is None:
        channels_last = device.type == "cpu"
    return torch.channels_last if channels_last else torch.contiguous_format


def make_optimizer(model: torch.nn.Module, schedule: Schedule, device: torch.device) -> torch.optim.Adam:
    """Adam (AMSGrad as the schedule says) over ``model``'s parameters, at the first round's rate.

    The fused implementation (one kernel for every parameter's whole update) where torch has it for
    the device, CPU and CUDA: on FADNet-T's 264 tensors it takes a third of the time of the foreach
    one (``benchmarks/bench_train_step.py``); elsewhere foreach.
    """
    fast = {"fused": True} if device.type in ("cpu", "cuda") else {"foreach": True}
    return torch.optim.Adam(model.parameters(), lr=schedule.rounds[0].lr, betas=schedule.betas, amsgrad=schedule.amsgrad,
                            weight_decay=schedule.weight_decay, **fast)
