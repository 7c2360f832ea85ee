"""A training run's settings (:class:`TrainConfig`) and what they imply: the layout it trains in, its optimizer."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from torch.optim.adam import adam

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


class Adam(torch.optim.Adam):
    """``torch.optim.Adam`` whose fused CPU update reads channels_last tensors where they lie.

    torch's fused CPU kernel takes contiguous tensors: it copies each channels_last parameter, its gradient and
    its moments into contiguous ones and the results back, every step. For the main job's supernet (17.5 M
    parameters) the update took 28.9 ms with those copies and 19.2 ms without; FADNet-T's small tensors gain
    nothing (``benchmarks/README.md``, "The step's last small costs"). Here a parameter that is dense in another
    order (channels_last), with its gradient and moments laid out alike, reaches the kernel as a one-dimensional
    view of its memory: the same update of every element, to the bit, and the same state (``state_dict``) as
    ``torch.optim.Adam``'s. Anything else (not fused, not on the CPU, a closure, a gradient scaler's
    ``grad_scale``/``found_inf``) is ``torch.optim.Adam.step`` itself.
    """

    @torch.no_grad()
    def step(self, closure=None):  # noqa: ANN001, ANN201 - torch.optim.Adam.step's signature
        if (closure is not None or getattr(self, "grad_scale", None) is not None or getattr(self, "found_inf", None) is not None
                or not all(group["fused"] and not group["differentiable"] and not group["capturable"] for group in self.param_groups)
                or any(p.device.type != "cpu" for group in self.param_groups for p in group["params"])
                or not all("decoupled_weight_decay" in group for group in self.param_groups)):  # an older torch's Adam
            return super().step(closure)
        for group in self.param_groups:
            lists: tuple[list[torch.Tensor], ...] = ([], [], [], [], [], [])
            has_complex = self._init_group(group, *lists)
            params, grads, exp_avgs, exp_avg_sqs, max_exp_avg_sqs, state_steps = _dense_views(lists, group["amsgrad"])
            beta1, beta2 = group["betas"]
            adam(params, grads, exp_avgs, exp_avg_sqs, max_exp_avg_sqs, state_steps, amsgrad=group["amsgrad"],
                 has_complex=has_complex, beta1=beta1, beta2=beta2, lr=group["lr"],
                 weight_decay=group["weight_decay"], eps=group["eps"], maximize=group["maximize"], foreach=group["foreach"],
                 capturable=False, differentiable=False, fused=True, grad_scale=None, found_inf=None,
                 decoupled_weight_decay=group["decoupled_weight_decay"])
        return None


def _dense_views(lists: tuple[list[torch.Tensor], ...], amsgrad: bool) -> tuple[list[torch.Tensor], ...]:
    """``Adam._init_group``'s lists (parameters, gradients, moments, AMSGrad's maxima, steps) with every parameter that
    is channels_last and not contiguous, and whose gradient and moments have its strides, replaced (with them) by
    one-dimensional views of the same memory."""
    params, grads, exp_avgs, exp_avg_sqs, max_exp_avg_sqs, state_steps = (list(x) for x in lists)
    for i, p in enumerate(params):
        if p.dim() != 4 or p.is_contiguous() or not p.is_contiguous(memory_format=torch.channels_last):
            continue
        group = [grads, exp_avgs, exp_avg_sqs] + ([max_exp_avg_sqs] if amsgrad else [])
        if any(tensors[i].stride() != p.stride() or tensors[i].shape != p.shape for tensors in group):
            continue
        for tensors in [params, *group]:
            t = tensors[i]
            tensors[i] = t.as_strided((t.numel(),), (1,), t.storage_offset())
    return params, grads, exp_avgs, exp_avg_sqs, max_exp_avg_sqs, state_steps


def make_optimizer(model: torch.nn.Module, schedule: Schedule, device: torch.device) -> torch.optim.Adam:
    """Adam (AMSGrad as the schedule says) over ``model``'s parameters, at the first round's rate.

    The fused implementation (one kernel for every parameter's whole update) where torch has it for
    the device, CPU and CUDA: on FADNet-T's 264 tensors it takes a third of the time of the foreach
    one (``benchmarks/bench_train_step.py``); elsewhere foreach. On the CPU it is :class:`Adam`, which
    spares the fused kernel its copies of channels_last tensors.
    """
    fast = {"fused": True} if device.type in ("cpu", "cuda") else {"foreach": True}
    return Adam(model.parameters(), lr=schedule.rounds[0].lr, betas=schedule.betas, amsgrad=schedule.amsgrad,
                weight_decay=schedule.weight_decay, **fast)
