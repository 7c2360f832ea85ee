"""Helper processes that make part of each batch while the training process makes the rest.

A CPU training step with ``workers=0`` makes its batch in line, in one thread: for FADNet-T on the
embedded synthetic data that is 40-70 ms of a 170-250 ms step on two cores, with the second core idle.
Making the batch ahead in a DataLoader worker or a thread overlaps it with the step, whose intra-op
threads then lose their cores to it (measured slower: ``benchmarks/README.md``, "The training step").
:class:`BatchHelpers` makes each batch *when it is needed*, its samples shared between this process and
the helpers through a counter, so every core that the step will use next makes samples now, and none is
taken from the step. The samples are functions of their position (:mod:`.batches`), so a batch is the
same to the bit whichever process made which of its samples.

One helper set serves a whole run; :meth:`BatchHelpers.close` ends it (and it ends with the process).
The helpers ignore SIGINT: Ctrl-C is the training process's to handle (checkpoint, then stop).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from ..errors import TrainingError
from .batches import collate_batch


def available_cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def default_helper_count(batch_size: int, workers: int) -> int:
    """How many helpers a run gets when its config leaves it to the machine: one fewer than the cores the step's
    intra-op threads use (``torch.get_num_threads()``, at most the cores available), at most one fewer than the
    batch's samples; none with DataLoader workers (they make the batches ahead)."""
    if workers > 0:
        return 0
    return max(0, min(torch.get_num_threads(), available_cores(), batch_size) - 1)


def _to_arrays(item: Any) -> Any:
    # tensors go as numpy arrays in the pickle: torch's own reduction would make a shared-memory file of each
    if isinstance(item, dict):
        return {key: _to_arrays(value) for key, value in item.items()}
    return item.numpy() if isinstance(item, torch.Tensor) else item


def _to_tensors(item: Any) -> Any:
    if isinstance(item, dict):
        return {key: _to_tensors(value) for key, value in item.items()}
    return torch.from_numpy(item) if isinstance(item, np.ndarray) else item


def _take(counter: Any, count: int) -> int | None:
    """The next unclaimed slot of the current batch, claimed; None when every slot is taken."""
    with counter.get_lock():
        slot = counter.value
        if slot >= count:
            return None
        counter.value = slot + 1
    return slot


def _helper_main(connection: Any, counter: Any) -> None:
    """A helper's loop: an epoch's samples (``("samples", dataset)``), then batches (``("batch", positions)``):
    claim slots until none is left, then send back ``[(slot, item), ...]`` (an item that raised: the error)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):  # blocked since the fork (BatchHelpers): a Ctrl-C meanwhile is dropped now
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    # one intra-op thread: the cores are the training process's and the other helpers'. (Not cv2.setNumThreads: in
    # a child forked after OpenCV's thread pool ran, reconfiguring the pool waits for threads that are not there.)
    torch.set_num_threads(1)
    samples: Dataset | None = None
    while True:
        try:
            message = connection.recv()
        except (EOFError, OSError):  # the training process has gone
            return
        if message is None:
            return
        kind, payload = message
        if kind == "samples":
            samples = payload
            continue
        made: list[tuple[int, Any]] = []
        error: BaseException | None = None
        while error is None and (slot := _take(counter, len(payload))) is not None:
            try:
                made.append((slot, _to_arrays(samples[payload[slot]])))
            except BaseException as exc:  # every error is the training process's to raise
                error = exc
        try:
            connection.send((made, error))
        except Exception as exc:  # an error that does not pickle: its message
            connection.send((made, TrainingError(f"a batch helper failed: {type(error).__name__}: {error} ({exc})")))


@contextlib.contextmanager
def _sigint_blocked() -> Iterator[None]:
    """SIGINT blocked in the calling thread (a child started meanwhile inherits the mask); a Ctrl-C that came
    meanwhile is delivered when it ends. Nothing where the platform has no signal masks."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    before = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


class BatchHelpers:
    """``count`` helper processes that make each batch's samples together with the calling process.

    >>> # helpers = BatchHelpers(1); helpers.start_epoch(samples); batch = helpers.batch([0, 1, 2, 3]); helpers.close()
    """

    def __init__(self, count: int) -> None:
        if count < 1:
            raise ValueError(f"need at least one helper, got {count}")
        # fork where the platform has it, as DataLoader workers: a helper starts in milliseconds, and a script
        # without a __main__ guard is not run again in it
        methods = multiprocessing.get_all_start_methods()
        self._context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        self._counter = self._context.Value("q", 0)
        self._samples: Dataset | None = None
        self._helpers: list[tuple[Any, Any]] = []
        for _ in range(count):
            ours, theirs = self._context.Pipe()
            process = self._context.Process(target=_helper_main, args=(theirs, self._counter), daemon=True,
                                            name="fadnet-batch-helper")
            with _sigint_blocked():  # a helper is born deaf to Ctrl-C, not only once it has set its handler
                process.start()
            theirs.close()
            self._helpers.append((process, ours))

    @property
    def count(self) -> int:
        return len(self._helpers)

    def _send(self, message: Any) -> None:
        for process, connection in self._helpers:
            try:
                connection.send(message)
            except (BrokenPipeError, ConnectionError, OSError) as exc:
                raise self._gone(process) from exc

    def _gone(self, process: Any) -> TrainingError:
        process.join(timeout=1.0)
        return TrainingError(f"a helper process ended unexpectedly (exit status {process.exitcode}); 0 of them "
                             "makes the batches in the training process", field="batch helpers")

    def start_epoch(self, samples: Dataset) -> None:
        """The data set whose items the next batches index (sent to every helper once)."""
        self._samples = samples
        self._send(("samples", samples))

    def batch(self, positions: list[int]) -> list[Any]:
        """The items at ``positions`` of the epoch's data set, in order, made by this process and the helpers."""
        if self._samples is None:
            raise RuntimeError("start_epoch() first")
        with self._counter.get_lock():
            self._counter.value = 0
        self._send(("batch", positions))
        items: list[Any] = [None] * len(positions)
        error: BaseException | None = None
        while (slot := _take(self._counter, len(positions))) is not None:
            try:
                items[slot] = self._samples[positions[slot]]
            except BaseException as exc:
                error = exc
                with self._counter.get_lock():  # let the helpers stop early: nothing more is needed
                    self._counter.value = len(positions)
                break
        for process, connection in self._helpers:  # every helper answers, so the next batch starts clean
            try:
                made, theirs = connection.recv()
            except (EOFError, OSError) as exc:
                raise self._gone(process) from exc
            for slot, item in made:
                items[slot] = _to_tensors(item)
            error = error or theirs
        if error is not None:
            raise error
        return items

    def batches(self, samples: Dataset, batch_size: int) -> Iterator[dict]:
        """The collated batches of ``samples`` (consecutive items, ``batch_size`` at a time), as a DataLoader
        without workers gives them."""
        self.start_epoch(samples)
        for start in range(0, len(samples), batch_size):
            yield collate_batch(self.batch(list(range(start, min(start + batch_size, len(samples))))))

    def close(self) -> None:
        """End the helpers (idempotent)."""
        helpers, self._helpers = self._helpers, []
        for _, connection in helpers:
            try:
                connection.send(None)
            except (BrokenPipeError, ConnectionError, OSError):
                pass
            connection.close()
        for process, _ in helpers:
            process.join(timeout=1.0)  # a helper still sending a batch nobody reads is killed
            if process.is_alive():
                process.kill()
                process.join()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # at interpreter exit, modules may be gone
            pass
