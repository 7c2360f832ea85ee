"""One training step: a batch's forward in the run's precision, the round's loss, backward and the update.

:class:`TrainingStep` is the part of :class:`~.trainer.Trainer` that a step runs; the trainer's loop calls
:meth:`TrainingStep._train_step` once a batch, between setting the rate and updating the weights' average. A
supernet's trainer (:class:`fadnet_nas.supernet.training.SupernetTrainer`) replaces ``_train_step`` with its
sandwich of subnets and reuses the rest: the autocast context, the loss and the update.
"""

from __future__ import annotations

import contextlib
import math

import torch

from ..errors import TrainingError
from .losses import fadnet_loss, matching_loss


class TrainingStep:
    """Forward, loss, backward and update of a :class:`~.trainer.Trainer` (which sets the attributes used:
    ``config``, ``device``, ``amp``, ``network``, ``forward_model``, ``optimizer``, ``scaler``, ``position`` and
    ``updating``, and the ``_where`` of an error)."""

    def _on_device(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """A batch's left and right views, ground-truth disparity and validity mask, on the run's device."""
        return tuple(batch[key].to(self.device, non_blocking=True) for key in ("left", "right", "disparity", "valid"))

    def _train_step(self, batch: dict, weights: tuple[float, ...]) -> tuple[float, float]:
        """Forward, loss and backward of ``batch``, then the update; returns the loss and the train EPE."""
        left, right, gt, valid = self._on_device(batch)
        self.optimizer.zero_grad(set_to_none=True)
        matching = self.matching_weight
        with self.autocast():
            outputs = self.forward_model(left, right, return_correlation=True) if matching else self.forward_model(left, right)
        initial, final, loss = self.outputs_loss(outputs, gt, valid, weights)
        if not torch.isfinite(loss):
            raise TrainingError(f"non-finite loss ({loss.item()}) {self._where()}")
        self.scaler.scale(loss).backward()
        self.optimizer_step()
        return loss.item(), self._train_epe(final[0].detach(), gt, valid)

    def autocast(self) -> contextlib.AbstractContextManager:
        """The mixed-precision context of a training forward (``amp``; off: a context that changes nothing).

        Without autocast's cache of cast weights: with it, a weight used twice in a forward (the extractor's, on the
        left and the right view) is cast once and the two uses' gradients are summed in the low precision; without
        it, each use has a cast of its own and the sum is in float32. The cache is also one for the whole process,
        emptied whenever any thread leaves its outermost autocast: a subnet running beside another (the supernet's
        parallel sandwich step) would get one cast or two depending on when the other finished, and so gradients
        that differ from run to run.

        Off, it is no autocast at all: a disabled one still sets the process's cache flag, and a compiled forward
        guards on that flag, so the compiled backend compiled its graph again for any call outside this context.
        """
        if not self.amp:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, cache_enabled=False)

    def _train_epe(self, disparity: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor) -> float:
        """The batch's EPE on valid pixels below ``max_disp``, as a masked sum (no boolean indexing, as the loss)."""
        mask = valid & (gt < self.config.spec.max_disp)
        count = int(mask.sum())
        return float(torch.where(mask, (disparity - gt).abs(), 0.0).sum()) / count if count else math.nan

    @property
    def matching_weight(self) -> float:
        """The current round's weight of the matching loss on RB-NetC's correlation (0: not computed)."""
        rounds = self.config.schedule.rounds
        return rounds[min(self.position.round, len(rounds) - 1)].matching

    def outputs_loss(self, outputs: tuple, gt: torch.Tensor, valid: torch.Tensor, weights: tuple[float, ...]
                     ) -> tuple[list[torch.Tensor], list[torch.Tensor], torch.Tensor]:
        """One forward's outputs in float32 and their loss: the multi-scale loss of both networks, plus the
        round's matching loss on the correlation volume (``outputs[2]``) when the round has one."""
        initial = [o.float() for o in outputs[0]]
        final = [o.float() for o in outputs[1]]
        spec = self.config.spec
        loss = fadnet_loss(initial, final, gt, valid, weights, spec.max_disp)
        matching = self.matching_weight
        if matching:
            loss = loss + matching * matching_loss(outputs[2], gt, valid, 2 ** spec.correlation_level, spec.max_disp)
        return initial, final, loss

    def optimizer_step(self) -> None:
        """The update from the accumulated gradients: clipped to ``grad_clip``, loss-scaled on CUDA AMP."""
        self.updating = True  # until the position moves past this step (see request_stop)
        if self.config.grad_clip is not None:
            self.scaler.unscale_(self.optimizer)
            torch.nn.utils.clip_grad_norm_(self.network.parameters(), self.config.grad_clip)
        self.scaler.step(self.optimizer)
        self.scaler.update()

