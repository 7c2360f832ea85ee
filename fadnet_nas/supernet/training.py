"""Training a supernet: the four-round schedule with the sandwich rule at every step.

At every step the largest subnet (the supernet itself), the smallest and ``random_subnets``
others drawn from the covered pairs each run forward and backward on the same batch, their
gradients accumulate, then one optimizer step (Universally Slimmable Networks' sandwich rule;
BigNAS). With ``distill > 0`` every subnet but the largest also fits the largest's detached
full-resolution prediction (in-place distillation), with that weight beside the ground-truth loss.
The largest is, by default (``upper="maximal"``), one of the covered pairs no other covered pair
contains, drawn at each step, or the supernet's full width (``upper="widest"``): when the covered
pairs are a latency budget's staircase (E6/D1 … E1/D6), the full width E6/D6 is no candidate,
and training it costs more than any candidate does. The supernet's own validation (each
epoch, the learning curve) is then of the maximal pair with the largest E x D, sliced and BN
recalibrated as a score is.
With ``warmup > 0`` the first fraction of all steps trains the largest alone (Once-for-All's
progressive shrinking: the full network first, then its slices).

Everything else is the :class:`~fadnet_nas.training.Trainer`: data, schedule, checkpoints, exact
resume, DDP, the NaN guard, progress and metrics. The subnets of a step are a function of (seed,
round, epoch, step), so a resumed run draws the same ones.
"""

from __future__ import annotations

import contextlib
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from ..errors import TrainingError
from ..spec import Spec
from ..training import TrainConfig, Trainer
from ..training.batches import mix_seed
from ..training.losses import fadnet_loss
from .scorer import calibration_batches, recalibrate_bn
from .slicing import Pair, Supernet

UPPERS = ("widest", "maximal")


@dataclass(frozen=True)
class Sandwich:
    """Which subnets train at each step, and how."""

    #: random subnets besides the largest and the smallest
    random_subnets: int = 1
    #: weight of the in-place distillation term (0: ground truth only)
    distill: float = 0.0
    #: fraction of all steps, from the start, in which the largest subnet trains alone
    warmup: float = 0.0
    #: the largest of a step: "widest" (the supernet's full width) or "maximal" (a covered pair none contains;
    #: the full width where it is covered)
    upper: str = "maximal"

    def __post_init__(self) -> None:
        if self.random_subnets < 0 or self.distill < 0 or not 0 <= self.warmup < 1:
            raise TrainingError(f"a sandwich needs random_subnets >= 0, distill >= 0 and 0 <= warmup < 1 (got {self})")
        if self.upper not in UPPERS:
            raise TrainingError(f"a sandwich's upper must be one of {', '.join(UPPERS)}, not {self.upper!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class SupernetTrainer(Trainer):
    """A :class:`Trainer` whose network is a :class:`Supernet` trained with the sandwich rule.

    ``config.spec`` must be the supernet's widest spec (``Supernet(base, pairs).spec``).
    """

    #: trains eagerly whatever the backend: each step runs the forward at several subnets' ratios, and each
    #: covered pair would be a compile
    compiles = False

    def __init__(self, config: TrainConfig, train_data: Dataset, val_data: Dataset | None, base: Spec,
                 pairs: list[Pair], sandwich: Sandwich, input_scaling: float = 0.0, calibration: int = 4) -> None:
        self.base, self.pairs, self.sandwich = base, sorted({tuple(p) for p in pairs}), sandwich
        self.input_scaling = float(input_scaling)
        #: training batches that recalibrate BN before the validation of a subnet (upper="maximal")
        self.calibration_count = calibration
        self._calibration: list | None = None
        super().__init__(config, train_data, val_data)
        if self.network.spec.content_hash != config.spec.content_hash:
            raise TrainingError(f"the supernet of {len(self.pairs)} pairs is {self.network.spec.name}, not the "
                                f"configured spec {config.spec.name}")
        # slices add into .grad themselves, past AccumulateGrad's hooks: not under DDP, which all-reduces there
        self.network.direct_slice_gradients = config.world_size == 1

    def _build_network(self) -> Supernet:
        return Supernet(self.base, self.pairs, self.input_scaling)

    def _extra_state(self) -> dict[str, Any]:
        return {"supernet": {"base": self.base.to_dict(), "pairs": [list(p) for p in self.pairs],
                             "sandwich": self.sandwich.to_dict(), "input_scaling": self.input_scaling}}

    def _check_extra_state(self, state: dict[str, Any]) -> None:
        if state.get("supernet") != self._extra_state()["supernet"]:
            raise TrainingError(f"{self.checkpoint_path}: is not a checkpoint of this supernet (another base, "
                                "covered pairs, sandwich or input scaling); train it in another folder")

    @property
    def validation_pair(self) -> Pair:
        """The subnet the supernet's own validation scores: the full width, or the maximal pair of largest E x D."""
        if self.sandwich.upper == "widest" or self.network.largest in self.pairs:
            return self.network.largest
        return max(self.network.maximal, key=lambda p: (p[0] * p[1], p))

    def subnets_at(self, round_index: int, epoch: int, step: int, global_step: int | None = None) -> list[Pair]:
        """The subnets of one step: largest, smallest, then the random ones (no repeats); in the warm-up the largest alone."""
        largest, smallest = self.network.largest, self.network.smallest
        rng = np.random.default_rng(mix_seed(self.config.seed, round_index, epoch, step, 0x5A4D))
        if self.sandwich.upper == "maximal":
            maximal = self.network.maximal
            largest = maximal[int(rng.integers(len(maximal)))]
        if self.sandwich.warmup and global_step is not None and global_step < round(self.sandwich.warmup * self.total_steps):
            return [largest]
        chosen = [largest] + ([smallest] if smallest != largest else [])
        others = [p for p in self.pairs if p not in chosen]
        count = min(self.sandwich.random_subnets, len(others))
        if count:
            chosen += [others[i] for i in sorted(rng.choice(len(others), size=count, replace=False))]
        return chosen

    def validation_network(self) -> torch.nn.Module:
        """The :attr:`validation_pair` of the final network: the supernet itself at its full width, else that subnet
        extracted, its BN statistics recalibrated on training batches."""
        pair = self.validation_pair
        if pair == self.network.largest:
            return super().validation_network()
        model = self.final_network.extract(*pair)
        if self._calibration is None:
            cfg = self.config
            self._calibration = calibration_batches(self.train_data, cfg.crop_size, self.calibration_count, cfg.batch_size, cfg.seed)
        return recalibrate_bn(model, self._calibration, self.device).eval()

    def _train_step(self, batch: dict, weights: tuple[float, ...]) -> tuple[float, float]:
        left, right, gt, valid = self._on_device(batch)
        max_disp = self.config.spec.max_disp
        p = self.position
        subnets = self.subnets_at(p.round, p.epoch, p.step, p.global_step)
        matching = self.matching_weight
        self.optimizer.zero_grad(set_to_none=True)
        total, largest_epe, teacher = 0.0, float("nan"), None
        for i, pair in enumerate(subnets):
            last = i == len(subnets) - 1
            # DDP: gradients are averaged across ranks once, after the last subnet's backward
            defer_sync = self.config.world_size > 1 and not last
            with self.forward_model.no_sync() if defer_sync else contextlib.nullcontext():
                with torch.autocast(self.device.type, enabled=self.amp):
                    outputs = self.forward_model(left, right, ratios=pair, return_correlation=bool(matching))
                initial, final, loss = self.outputs_loss(outputs, gt, valid, weights)
                if teacher is not None and self.sandwich.distill > 0:
                    target, ok = teacher
                    loss = loss + self.sandwich.distill * fadnet_loss(initial, final, target, ok, weights, max_disp)
                if not torch.isfinite(loss):
                    raise TrainingError(f"non-finite loss ({loss.item()}) of subnet E={pair[0]} D={pair[1]} {self._where()}")
                self.scaler.scale(loss).backward()
            total += loss.item()
            if i == 0:
                largest_epe = self._train_epe(final[0].detach(), gt, valid)
                if self.sandwich.distill > 0:
                    target = final[0].detach()
                    teacher = (target, (target > 0) & (target < max_disp))
        self.optimizer_step()
        return total / len(subnets), largest_epe
