"""The training loop: any spec through the four-round FADNet++ schedule, with exact stop-and-resume.

:class:`Trainer` runs rounds of epochs of steps (forward, loss, update, the moving average's update),
learning-curve points between steps and a validation after every epoch, and saves after every epoch
and on a stop (Ctrl-C: :meth:`Trainer.request_stop`). Its settings are a :class:`~.config.TrainConfig`;
what a step does is :mod:`.step`'s, what it scores between steps :mod:`.validation`'s, and what it
writes has its own modules: ``last.pth``, ``final.pth`` and ``summary.json`` (:mod:`.run_checkpoint`),
the metrics files and the printed lines (:mod:`.metrics_log`).

Determinism is by position (:mod:`.batches`), so a run resumed from any checkpoint sees exactly the
batches the uninterrupted run would have seen; RNG states are saved as well (:mod:`.state`), for
anything that draws from the global generators. A run starts from the seed's random weights or, with
``TrainConfig.init``, from a checkpoint of the same network (recorded, so a resume needs only
``last.pth``). Without an ``out_dir`` it trains in memory and writes nothing (the search's proxy).

Distributed: one process per device (``torchrun``); rank and world size are passed in by the CLI.
Gradients are averaged by DistributedDataParallel, each rank trains on its own shard of every global
batch, and only rank 0 writes files.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import Dataset
from tqdm import tqdm

from ..errors import FadnetError, TrainingError, UsageError
from ..files import remove_stale_temps
from ..model import build_model
from .average import WeightAverage
from .batches import Lookahead, epoch_loader, epoch_samples
from .config import TRAIN_BACKENDS, TrainConfig, make_optimizer, training_layout
from .helpers import BatchHelpers, default_helper_count
from .metrics_log import MetricsLog, RoundSummary, round_summary
from .run_checkpoint import RUN_FILES, Position, last_good, read_last, restore_last, run_summary, save_last, weights_finite, write_final
from .schedule import Round
from .state import load_init, rank_checksums
from .step import TrainingStep
from .validation import RunValidation

#: Raised whenever a change to the training code changes what a run learns from the same settings, so
#: that stored supernets (keyed by settings) and a study's cached proxy scores from older code are not
#: reused as if they were this code's.
TRAINING_REVISION = 4


@dataclass
class _Round:
    """The round being run: its schedule entry and length, and the losses and EPEs of this session's steps of it."""

    schedule: Round
    epochs: int
    steps: int
    started: float
    losses: list[float] = field(default_factory=list)
    epes: list[float] = field(default_factory=list)


class Trainer(TrainingStep, RunValidation):
    """Runs the schedule on ``train_data`` and validates on ``val_data`` after every epoch.

    :attr:`network` is the network trained; :attr:`average` the moving average of its weights (where
    the schedule keeps one); :attr:`final_network` the one of the two that validation, the learning
    curve and ``final.pth`` use.

    >>> # Trainer(config, build_dataset("synthetic", "train"), build_dataset("synthetic", "val",
    >>> #         EvalTransform())).run()
    """

    #: whether the compiled backend compiles :attr:`forward_model` (a subclass whose step calls it with other
    #: arguments each time, as a supernet's subnets, trains eagerly)
    compiles = True
    #: whether ``config.batch_helpers=None`` gives the run batch helper processes (see :func:`default_helper_count`)
    helps_batches = True

    def __init__(self, config: TrainConfig, train_data: Dataset, val_data: Dataset | None) -> None:
        self.config = config
        self.device = torch.device(config.device)
        self.train_data, self.val_data = train_data, val_data
        helpers = config.batch_helpers
        if helpers is not None and (isinstance(helpers, bool) or not isinstance(helpers, int) or helpers < 0):
            raise UsageError(f"{helpers!r} is not a count of processes (0 or more)", field="batch helpers")
        if helpers and config.workers:
            raise UsageError(f"{helpers} helpers need workers=0 (DataLoader workers make the batches ahead instead)",
                             field="batch helpers")
        if helpers is None:
            helpers = default_helper_count(config.batch_size, config.workers) if self.helps_batches else 0
        #: how many batch helper processes the run's epochs use (ended with :meth:`run`)
        self.batch_helpers = helpers
        # forked now, before the network, its optimizer and average exist: a child forked later keeps the old pages of
        # every tensor the training then writes (copy-on-write); training FADNet-M, a helper forked after them held
        # 254 MB of its own, one forked here 62 MB
        self._helpers: BatchHelpers | None = BatchHelpers(helpers) if helpers else None
        # the initial weights are a function of the seed alone, whatever ran before in the process
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.seed)
            network = self._build_network()
        #: the checkpoint the run started from, ``{"path", "sha256"}``; None: the seed's random weights
        self.init: dict[str, str] | None = None
        if config.init is not None:
            self.init = load_init(network, config.init, config.spec, config.trust_checkpoint)
        #: the network being trained (never wrapped: DDP and ``torch.compile`` wrap :attr:`forward_model`)
        self.network = network.to(self.device)
        # one layout for the whole run, so DDP's gradient buckets never see a layout change
        layout = training_layout(self.network, self.device, config.channels_last)
        self.network.inference_memory_format = self.network.training_memory_format = layout
        self.network.set_memory_format(layout)  # before the optimizer and the average take their tensors
        forward: torch.nn.Module = self.network
        if config.world_size > 1:
            ids = [self.device.index] if self.device.type == "cuda" else None
            forward = torch.nn.parallel.DistributedDataParallel(forward, device_ids=ids)
        if config.train_backend not in TRAIN_BACKENDS:
            raise TrainingError(f"train backend {config.train_backend!r} is not one of {', '.join(TRAIN_BACKENDS)}")
        #: what the training step calls forward (and backward) through: :attr:`network`, in DDP under DDP (which
        #: averages the gradients), through ``torch.compile`` with the compiled backend where the trainer compiles
        self.forward_model = torch.compile(forward) if config.train_backend == "compiled" and self.compiles else forward
        schedule = config.schedule
        self.optimizer = make_optimizer(self.network, schedule, self.device)
        self.amp = (self.device.type == "cuda") if config.amp is None else config.amp
        #: the moving average of the weights and BN statistics (``schedule.ema``), or None; see :attr:`final_network`
        self.average = (WeightAverage(self.network, schedule.ema, schedule.ema_warmup)
                        if schedule.ema is not None else None)
        # CUDA autocasts to fp16, which needs loss scaling; the CPU autocasts to bf16, which does not
        self.scaler = torch.amp.GradScaler(self.device.type, enabled=self.amp and self.device.type == "cuda")
        self.position = Position()
        self.main = config.rank == 0
        self.out = Path(config.out_dir) if config.out_dir is not None else None
        #: whether this process writes the run folder (rank 0 of a run that has one)
        self.writes = self.main and self.out is not None
        #: epoch rows, learning-curve points and round summaries (written into the run folder by the writing rank)
        self.metrics = MetricsLog(self.out if self.writes else None, f"{config.spec.name} on {config.data_name}",
                                  len(schedule.rounds))
        self._constant = None  # RunValidation's, made when first asked for
        self._curve_data = None
        self.skipped: list[str] = []
        #: set by :meth:`request_stop` (a SIGINT handler): checkpoint and stop after the current step
        self.stop_requested = False
        #: true from the optimizer update until the position has moved past that step
        self.updating = False
        #: the current epoch's batches while its steps run (see :meth:`prefetch_batch`)
        self._batches: Lookahead | None = None

    @property
    def final_network(self) -> torch.nn.Module:
        """The weights validation, the learning curve and ``final.pth`` use: :attr:`average`'s, if any, else
        :attr:`network`."""
        return self.average.module if self.average is not None else self.network

    @property
    def evaluated(self) -> torch.nn.Module:
        """Deprecated: :attr:`final_network`."""
        warnings.warn("Trainer.evaluated is deprecated; use Trainer.final_network", DeprecationWarning, stacklevel=2)
        return self.final_network

    def _build_network(self) -> torch.nn.Module:
        """The network this run trains (a subclass trains a supernet)."""
        return build_model(self.config.spec)

    def _extra_state(self) -> dict[str, Any]:
        """More entries for ``last.pth`` and ``final.pth`` (a subclass's own settings, checked on resume)."""
        return {}

    def _check_extra_state(self, state: dict[str, Any]) -> None:
        """Raise :class:`TrainingError` if ``state`` (a ``last.pth``) was written by another kind of run."""

    # stopping and checkpoints (the format: run_checkpoint) -----------------------------------
    @property
    def checkpoint_path(self) -> Path | None:
        return self.out / "last.pth" if self.out is not None else None

    def request_stop(self) -> bool:
        """Ask the run to stop; returns whether the caller should stop it at once (raise KeyboardInterrupt).

        The first request stops the run after the current step. A second one stops it at once,
        except during an optimizer update: the update and the position move together, so a
        checkpoint never holds updated weights with the step before them (which a resumed run would
        apply twice); the run then stops right after that update.
        """
        at_once = self.stop_requested and not self.updating
        self.stop_requested = True
        return at_once

    def _where(self) -> str:
        p = self.position
        return f"at round {p.round + 1}, epoch {p.epoch + 1}, step {p.step + 1}; stopped, {last_good(self.checkpoint_path)}"

    def _keep_training(self, error: FadnetError) -> FadnetError:
        """``error`` (validation data failed between steps: a learning-curve point or an epoch's validation),
        with the training so far saved first and said so.

        Saved between steps as on Ctrl-C, the checkpoint's position is the step after the last update: a
        resumed run goes on from there (after an epoch's steps: it validates that epoch again).
        """
        try:
            self.save()
            kept = (f"the training so far is saved in {self.checkpoint_path} (resuming the run goes on from there)"
                    if self.checkpoint_path is not None and self.checkpoint_path.is_file()
                    else last_good(self.checkpoint_path))
        except FadnetError:  # weights that are not finite are never saved
            kept = last_good(self.checkpoint_path)
        error.args = (f"{error}; stopped, {kept}",)
        return error

    def save(self) -> None:
        """Write ``last.pth`` (and the metrics files); weights that are not finite are never saved."""
        if not self.writes:
            return
        save_last(self.checkpoint_path, network=self.network, optimizer=self.optimizer, scaler=self.scaler,
                  average=self.average, position=self.position, spec=self.config.spec, schedule=self.config.schedule,
                  metrics=self.metrics, skipped=self.skipped, extra=self._extra_state(), init=self.init)
        self.metrics.write(lambda: self.constant)

    def resume(self, trust: bool = False) -> None:
        """Continue from ``last.pth``; the spec and schedule must be those of the run.

        The run keeps the init file its checkpoint records; with ``config.init`` set, that must be
        the same file (by SHA-256). ``trust`` (or ``config.trust_checkpoint``) loads a checkpoint
        that holds arbitrary Python objects (see :func:`fadnet_nas.model.checkpoint.read_checkpoint`);
        ours never need it.
        """
        cfg = self.config
        state = read_last(self.checkpoint_path, trust or cfg.trust_checkpoint, cfg.spec, cfg.schedule,
                          self._check_extra_state, self.init, cfg.init is not None)
        self.position, self.skipped, self.init = restore_last(
            state, network=self.network, optimizer=self.optimizer, scaler=self.scaler, average=self.average,
            metrics=self.metrics)

    def weights_finite(self) -> bool:
        """Whether every parameter and buffer is finite (one device synchronisation)."""
        return weights_finite(self.network, *((self.average.module,) if self.average is not None else ()))

    # the loop ------------------------------------------------------------------------------
    def run(self, on_epoch_end: Callable[[Trainer], None] | None = None) -> list[RoundSummary]:
        """Train from the current position to the end of the schedule (with autograd on, whatever the caller set)."""
        with torch.enable_grad():
            return self._run(on_epoch_end)

    def _run(self, on_epoch_end: Callable[[Trainer], None] | None) -> list[RoundSummary]:
        if self.writes:
            self.out.mkdir(parents=True, exist_ok=True)
            remove_stale_temps(self.out, RUN_FILES)
        try:
            while self.position.round < len(self.config.schedule.rounds):
                self._run_round(on_epoch_end)
        except KeyboardInterrupt:
            if not self.updating:  # never save weights whose step the position does not count yet
                self.save()
            raise
        finally:
            if self._helpers is not None:
                self._helpers.close()
                self._helpers = None
        return self.metrics.summaries

    def _run_round(self, on_epoch_end: Callable[[Trainer], None] | None) -> None:
        """The current round's epochs from the current position, each validated, logged and saved."""
        p = self.position
        if self.config.schedule.reset_each_round and p.round > 0 and p.epoch == 0 and p.step == 0:
            # a resumed run stopped at this boundary reaches here with the state it saved: the same reset
            self.optimizer.state.clear()
        schedule_round = self.config.schedule.rounds[p.round]
        current = _Round(schedule_round, *schedule_round.length(self.steps_per_epoch), started=time.time())
        every = self.curve_interval()
        for _ in range(p.epoch, current.epochs):
            self._run_epoch(current, every)
            self._end_epoch(current)
            self.save()
            if on_epoch_end is not None:
                on_epoch_end(self)

    def _run_epoch(self, current: _Round, every: int) -> None:
        """The steps of the current epoch from the current one, with a curve point every ``every`` steps."""
        p = self.position
        self.network.train()
        bar = tqdm(total=current.steps, initial=p.step, disable=not (self.main and self.config.progress), leave=False,
                   desc=f"round {p.round + 1}/{len(self.config.schedule.rounds)} epoch {p.epoch + 1}/{current.epochs}",
                   dynamic_ncols=True)
        self._batches = Lookahead(self._loader(p.round, p.epoch, current.steps, p.step))
        try:
            for batch in self._batches:
                self._step(batch, current, bar)
                self._after_step(bar, every)
        finally:
            self._batches = None
        bar.close()

    def prefetch_batch(self) -> None:
        """Make the epoch's next batch now, in the calling thread (the loop then takes it instead of making it).

        For a step that leaves a thread idle (the sandwich's subnet groups finish at different times): the batches
        are functions of their position, so making one sooner, or in another thread, gives the same batch. Does
        nothing outside an epoch, with a worker process making the batches, or when the next one is made already.
        """
        if self._batches is not None and self.config.workers == 0:
            self._batches.prefetch()

    def _step(self, batch: dict, current: _Round, bar: tqdm) -> None:
        """One step on ``batch``: its corrupt samples reported, the rate set, the update and the average's."""
        p = self.position
        for message in batch["corrupt"]:
            self.skipped.append(message)
            tqdm.write(f"warning: skipped corrupt sample ({len(self.skipped)} so far): {message}")
        lr = current.schedule.lr_at(p.epoch, p.step)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        if "left" in batch:  # else every sample of the batch was corrupt: the step is skipped, the position moves on
            loss, epe = self._train_step(batch, current.schedule.weights)
            if self.average is not None:
                self.average.update_parameters(self.network)
            current.losses.append(loss)
            current.epes.append(epe)
            self.metrics.curve_window.append(epe)
            bar.set_postfix(loss=f"{loss:.3f}", epe=f"{epe:.2f}", lr=f"{lr:.1e}")

    def _after_step(self, bar: tqdm, every: int) -> None:
        """The position moved past the step; a curve point when one is due; a requested stop acted on."""
        p = self.position
        p.step += 1
        p.global_step += 1
        self.updating = False
        bar.update(1)
        if every and self.main and p.global_step % every == 0:
            try:
                self._curve_point()
            except FadnetError as error:
                raise self._keep_training(error) from None
        if self.stop_requested:  # Ctrl-C is acted on between steps, never inside one
            bar.close()
            raise KeyboardInterrupt

    def _end_epoch(self, current: _Round) -> None:
        """The epoch's validation, row, line and TensorBoard scalars; the position moved to the next epoch or round."""
        try:
            val = self.validate()
        except FadnetError as error:
            raise self._keep_training(error) from None
        p = self.position
        constant = self.constant if val else None
        row = self.metrics.add_epoch(p.round + 1, p.epoch + 1, p.global_step, current.losses, current.epes, val,
                                     constant, current.schedule.lr_at(p.epoch, max(p.step - 1, 0)))
        if self.main and self.config.report:  # every rank keeps the row; rank 0 prints it (and logs it, with a folder)
            tqdm.write(MetricsLog.epoch_line(row, constant))
        if self.writes:
            self.metrics.to_tensorboard(row)
        p.epoch += 1
        p.step = 0
        if p.epoch >= current.epochs:
            self.metrics.summaries.append(round_summary(p.round + 1, current.losses, current.epes, val, current.started))
            p.round += 1
            p.epoch = 0

    # batches ------------------------------------------------------------------------------
    def _loader(self, round_index: int, epoch: int, steps: int, first_step: int) -> Iterable[dict]:
        """This rank's batches of steps ``first_step`` to ``steps`` of (round, epoch)."""
        if not self.batch_helpers:
            return epoch_loader(self.train_data, self.config, round_index, epoch, steps, first_step,
                                pin_memory=self.device.type == "cuda")
        if self._helpers is None:  # a second run() of this trainer
            self._helpers = BatchHelpers(self.batch_helpers)
        samples = epoch_samples(self.train_data, self.config, round_index, epoch, steps, first_step)
        return self._helpers.batches(samples, self.config.batch_size)

    @property
    def steps_per_epoch(self) -> int:
        """Steps of an epoch-based round's epoch (the data set over the global batch)."""
        return max(1, len(self.train_data) // (self.config.batch_size * self.config.world_size))

    @property
    def total_steps(self) -> int:
        """Steps of the whole schedule."""
        return sum(math.prod(r.length(self.steps_per_epoch)) for r in self.config.schedule.rounds)

    def finish(self) -> dict[str, Any]:
        """Write ``final.pth`` and ``summary.json``; checks that every rank holds the same weights."""
        if not self.weights_finite():
            raise TrainingError("non-finite weights at the end of training; final.pth not written")
        checksums = rank_checksums(self.network, self.config.world_size)
        summary = run_summary(spec=self.config.spec, metrics=self.metrics, position=self.position, skipped=self.skipped,
                              checksums=checksums, final_path=self.out / "final.pth" if self.out is not None else None,
                              constant=self.constant, init=self.init, averaged=self.average is not None)
        if self.writes:
            write_final(self.out, self.final_network, self.config.spec, summary, self._extra_state())
        return summary
