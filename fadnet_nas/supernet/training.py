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
import math
import threading
from concurrent.futures import ThreadPoolExecutor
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
    #: no batch helper processes unless asked for: the sandwich step makes its next batch in a thread that waits
    #: for the other subnet group (:meth:`Trainer.prefetch_batch`), and a helper would take a core from that group
    helps_batches = False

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
        #: the threads of :meth:`_parallel_step` beside the calling one (made at its first step), and how many
        self._pool: ThreadPoolExecutor | None = None
        self._pool_size = 0
        #: elements of each pair's parameters and buffers, which :meth:`thread_groups` balances
        self._sizes: dict[Pair, int] = {}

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

    def thread_groups(self, subnets: list[Pair], threads: int | None = None) -> list[tuple[list[Pair], int]] | None:
        """How a step's subnets run at once: (subnets, intra-op threads) per Python thread, or None to run them one
        after another (on all threads each).

        Groups where the run allows it (``config.parallel_subnets``, a CPU, no DDP, no distillation, at least two
        intra-op threads and two subnets): ``min(threads, subnets)`` groups, filled largest first (by tensor elements)
        into the lightest group, each with ``threads // groups`` threads (the first groups one more where they do not
        divide). On a CPU two single-threaded subnets at once get more from two cores than one subnet on both:
        oneDNN's kernels for these narrow layers use a second thread poorly (benchmarks/README.md).
        """
        cfg = self.config
        threads = torch.get_num_threads() if threads is None else threads
        if (not cfg.parallel_subnets or self.device.type != "cpu" or cfg.world_size > 1 or self.sandwich.distill > 0
                or threads < 2 or len(subnets) < 2):
            return None
        count = min(threads, len(subnets))
        for pair in subnets:
            if pair not in self._sizes:
                self._sizes[pair] = sum(math.prod(cut.shape) for cut in self.network._plan(pair).values())
        size = self._sizes
        groups: list[list[Pair]] = [[] for _ in range(count)]
        load = [0] * count
        for pair in sorted(subnets, key=lambda q: (-size[q], q)):
            lightest = min(range(count), key=lambda i: (load[i], i))
            groups[lightest].append(pair)
            load[lightest] += size[pair]
        return [(sorted(group, key=subnets.index), threads // count + (i < threads % count))
                for i, group in enumerate(groups)]

    def _train_step(self, batch: dict, weights: tuple[float, ...]) -> tuple[float, float]:
        left, right, gt, valid = self._on_device(batch)
        max_disp = self.config.spec.max_disp
        p = self.position
        subnets = self.subnets_at(p.round, p.epoch, p.step, p.global_step)
        self.optimizer.zero_grad(set_to_none=True)
        groups = self.thread_groups(subnets)
        if groups is not None:
            return self._parallel_step(subnets, groups, (left, right, gt, valid), weights)
        total, largest_epe, teacher = 0.0, float("nan"), None
        for i, pair in enumerate(subnets):
            last = i == len(subnets) - 1
            # DDP: gradients are averaged across ranks once, after the last subnet's backward
            defer_sync = self.config.world_size > 1 and not last
            with self.forward_model.no_sync() if defer_sync else contextlib.nullcontext():
                final, loss = self._subnet_loss(pair, (left, right, gt, valid), weights, teacher=teacher)
                self.scaler.scale(loss).backward()
            total += loss.item()
            if i == 0:
                largest_epe = self._train_epe(final[0].detach(), gt, valid)
                if self.sandwich.distill > 0:
                    target = final[0].detach()
                    teacher = (target, (target > 0) & (target < max_disp))
        self.optimizer_step()
        return total / len(subnets), largest_epe

    def _parallel_step(self, subnets: list[Pair], groups: list[tuple[list[Pair], int]], tensors: tuple[torch.Tensor, ...],
                       weights: tuple[float, ...]) -> tuple[float, float]:
        """The sandwich step with ``groups`` (:meth:`thread_groups`) running at once, one Python thread each.

        Each subnet but the supernet's full width runs on :meth:`Supernet.subnet_leaves` of its own, so the threads
        write no tensor in common (the full width, in one thread, accumulates into ``.grad`` itself); the other
        subnets' gradients are added into the supernet's in the order of ``subnets``, as the sequential step adds
        them, each as soon as it and those before it are done, by a thread whose group has finished (while another
        group still runs); such a thread then makes the next step's batch. A subnet's result depends on its thread
        count, not on which thread or group it ran in.
        """
        network = self.network
        for pair in subnets:  # templates and cuts are made here, not in the threads
            network._plan(pair)
        results: dict[Pair, tuple[dict | None, float, float]] = {}
        errors: list[BaseException] = []
        running = [len(groups)]
        changed = threading.Condition()  # over results, errors, running and added; notified when one changes
        adding = threading.Lock()  # held by the one thread adding gradients into .grad
        added = [0]  # subnets[:added] are in .grad

        def next_ready() -> Pair | None:  # under ``changed``
            if errors or added[0] == len(subnets) or subnets[added[0]] not in results:
                return None
            return subnets[added[0]]

        def add_ready() -> None:
            """Add the gradients of the finished subnets next in order (a thread already adding is left to it)."""
            while True:
                if not adding.acquire(blocking=False):
                    return  # the thread adding looks again after letting go, so it sees what was finished meanwhile
                try:
                    while True:
                        with changed:
                            pair = next_ready()
                        if pair is None:
                            break
                        leaves = results[pair][0]
                        if leaves is not None:
                            network.add_leaf_gradients(*pair, leaves)
                        with changed:
                            added[0] += 1
                finally:
                    adding.release()
                with changed:
                    if next_ready() is None:
                        return

        def idle() -> None:
            """While another group runs: add what is ready, make the next step's batch, then add each as it comes."""
            add_ready()
            self.prefetch_batch()
            while True:
                add_ready()
                with changed:
                    if errors or not running[0] or added[0] == len(subnets):
                        return
                    if next_ready() is None:
                        changed.wait()

        def run(group: list[Pair], threads: int) -> None:
            before = torch.get_num_threads()  # per thread: OpenMP's thread count is the calling thread's own
            torch.set_num_threads(threads)
            try:
                for pair in group:
                    result = self._subnet_pass(pair, tensors, weights, first=pair == subnets[0])
                    with changed:
                        results[pair] = result
                        changed.notify_all()
                with changed:
                    running[0] -= 1
                    others = running[0] > 0 and not errors
                    changed.notify_all()
                if others:
                    idle()
            except BaseException as error:  # re-raised by the step, after every thread has stopped
                with changed:
                    errors.append(error)
                    changed.notify_all()
            finally:
                torch.set_num_threads(before)

        if self._pool is None or self._pool_size < len(groups) - 1:
            if self._pool is not None:
                self._pool.shutdown()
            self._pool_size = len(groups) - 1
            self._pool = ThreadPoolExecutor(max_workers=self._pool_size, thread_name_prefix="sandwich")
        futures = [self._pool.submit(run, group, threads) for group, threads in groups[1:]]
        try:
            run(*groups[0])
        finally:
            for future in futures:
                future.result()
        if errors:
            raise errors[0]
        add_ready()  # every thread has stopped: what is left, in order
        if added[0] != len(subnets):
            raise RuntimeError(f"the gradients of {len(subnets) - added[0]} of the step's subnets were not added")
        self.optimizer_step()
        return sum(results[pair][1] for pair in subnets) / len(subnets), results[subnets[0]][2]

    def _subnet_pass(self, pair: Pair, tensors: tuple[torch.Tensor, ...], weights: tuple[float, ...], first: bool
                     ) -> tuple[dict | None, float, float]:
        """One subnet's forward, loss and backward in the calling thread: (its leaves, or None for the full width,
        whose gradients go into ``.grad`` directly; the loss; the train EPE where ``first``, else NaN)."""
        network = self.network
        leaves = None if pair == network.largest else network.subnet_leaves(*pair)
        final, loss = self._subnet_loss(pair, tensors, weights, leaves=leaves)
        self.scaler.scale(loss).backward()
        epe = self._train_epe(final[0].detach(), tensors[2], tensors[3]) if first else float("nan")
        return leaves, loss.item(), epe

    def _subnet_loss(self, pair: Pair, tensors: tuple[torch.Tensor, ...], weights: tuple[float, ...],
                     leaves: dict | None = None, teacher: tuple[torch.Tensor, torch.Tensor] | None = None
                     ) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Subnet ``pair``'s forward (on ``leaves`` where given) and loss, with the distillation term against
        ``teacher`` (the largest's detached prediction and its mask) where the sandwich distils: (its final outputs,
        the loss); a non-finite loss fails the step with the subnet named."""
        left, right, gt, valid = tensors
        with self.autocast():  # per thread, and without the process-wide cache that makes threads' results differ
            outputs = self.forward_model(left, right, ratios=pair, return_correlation=bool(self.matching_weight),
                                         leaves=leaves)
        initial, final, loss = self.outputs_loss(outputs, gt, valid, weights)
        if teacher is not None and self.sandwich.distill > 0:
            target, ok = teacher
            loss = loss + self.sandwich.distill * fadnet_loss(initial, final, target, ok, weights, self.config.spec.max_disp)
        if not torch.isfinite(loss):
            raise TrainingError(f"non-finite loss ({loss.item()}) of subnet E={pair[0]} D={pair[1]} {self._where()}")
        return final, loss
