"""The batches of a training run, as functions of their position.

The samples of every step and the random numbers of their augmentation are functions of
(seed, round, epoch, step, slot), not of a generator's state, so a run resumed from any
checkpoint (or split over DDP ranks) draws exactly the batches the uninterrupted run would.
A sample that cannot be read is passed on as ``{"corrupt": message}``; the trainer skips and
counts it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import threading
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from ..data import ColorJitter, StereoSample, TrainTransform
from ..errors import CorruptSampleError
from .config import TrainConfig


def mix_seed(*values: int) -> int:
    """A stable 63-bit seed from integers (Python's hash of ints is not mixed enough)."""
    digest = hashlib.blake2b(np.asarray(values, dtype=np.int64).tobytes(), digest_size=8).digest()
    return int.from_bytes(digest, "little") & (2**63 - 1)


def step_indices(n: int, global_batch: int, steps: int, seed: int, round_index: int, epoch: int) -> np.ndarray:
    """Sample indices of every step of an epoch, ``(steps, global_batch)``: shuffled passes."""
    rng = np.random.default_rng(mix_seed(seed, round_index, epoch))
    needed = steps * global_batch
    passes = [rng.permutation(n) for _ in range(math.ceil(needed / n))]
    return np.concatenate(passes)[:needed].reshape(steps, global_batch)


class PositionedSamples(Dataset):
    """Items ``(index, augmentation seed)`` of a base data set, augmented deterministically."""

    def __init__(self, base: Dataset, transform: TrainTransform, items: list[tuple[int, int]]) -> None:
        self.base, self.transform, self.items = base, transform, items

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> Any:
        index, seed = self.items[i]
        try:
            sample = self.base[int(index)]
        except CorruptSampleError as exc:
            return {"corrupt": str(exc)}
        if not isinstance(sample, StereoSample):
            raise TypeError("training data sets must be built without a transform")
        generator = torch.Generator().manual_seed(seed)
        return dataclasses.replace(self.transform, generator=generator)(sample)


def collate_batch(items: list[dict]) -> dict:
    good = [item for item in items if "corrupt" not in item]
    batch: dict[str, Any] = torch.utils.data.default_collate(good) if good else {}
    batch["corrupt"] = [item["corrupt"] for item in items if "corrupt" in item]
    return batch


def epoch_samples(data: Dataset, config: TrainConfig, round_index: int, epoch: int, steps: int,
                  first_step: int) -> PositionedSamples:
    """The samples of ``config.rank`` for steps ``first_step`` to ``steps`` of (round, epoch) of a run on ``data``,
    in order, ``config.batch_size`` to a step: each rank's share of every global batch, cropped and jittered as
    ``config`` says."""
    global_batch = config.batch_size * config.world_size
    indices = step_indices(len(data), global_batch, steps, config.seed, round_index, epoch)
    items = []
    for step in range(first_step, steps):
        for slot in range(config.rank * config.batch_size, (config.rank + 1) * config.batch_size):
            items.append((int(indices[step, slot]), mix_seed(config.seed, round_index, epoch, step, slot)))
    transform = TrainTransform(config.crop_size,
                               ColorJitter(independent=config.independent_jitter) if config.jitter else None)
    # a curriculum (synthetic presets with stages) gives each round its own samples
    base = data.for_round(round_index) if hasattr(data, "for_round") else data
    return PositionedSamples(base, transform, items)


def epoch_loader(data: Dataset, config: TrainConfig, round_index: int, epoch: int, steps: int, first_step: int,
                 pin_memory: bool = False) -> DataLoader:
    """The batches of :func:`epoch_samples`, through a DataLoader with ``config.workers`` worker processes."""
    return DataLoader(epoch_samples(data, config, round_index, epoch, steps, first_step), batch_size=config.batch_size,
                      num_workers=config.workers, collate_fn=collate_batch, pin_memory=pin_memory)


class Lookahead:
    """An iterator over a loader's batches whose next one another thread can make early (:meth:`prefetch`).

    One thread at a time advances the loader (a lock); what a prefetch raised is raised where the batch is taken.
    """

    def __init__(self, batches: Any) -> None:
        self._iterator = iter(batches)
        self._lock = threading.Lock()
        self._ready: tuple | None = None  # (batch,), (): the end, or (None, exception)

    def prefetch(self) -> None:
        with self._lock:
            if self._ready is None:
                try:
                    self._ready = (next(self._iterator),)
                except StopIteration:
                    self._ready = ()
                except Exception as error:  # raised again by __next__, in the loop's thread
                    self._ready = (None, error)

    def __iter__(self) -> Lookahead:
        return self

    def __next__(self) -> Any:
        with self._lock:
            if self._ready is None:
                return next(self._iterator)
            ready, self._ready = self._ready, None
        if not ready:
            raise StopIteration
        if len(ready) == 2:
            raise ready[1]
        return ready[0]
