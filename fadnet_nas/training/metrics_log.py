"""What a training run records of how it learns: per-epoch rows, learning-curve points, per-round summaries.

:class:`MetricsLog` holds them (``last.pth`` saves and restores them, see :mod:`.run_checkpoint`) and
writes them into the run folder: ``metrics.csv`` (one row per epoch), ``curve.csv`` (one row per
learning-curve point), ``learning_curve.png`` (:mod:`.curve`) and, where ``tensorboard`` is installed,
TensorBoard scalars. It also words the line printed after every epoch and the table printed at the end
(:func:`summary_table`).
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..evaluation import ConstantGuess, EvaluationResult
from ..files import atomic_write_text
from .curve import plot_learning_curve

#: the scalars each epoch adds to TensorBoard
TENSORBOARD_KEYS = ("train_loss", "train_epe", "val_epe", "val_d1_all", "lr")


@dataclass
class RoundSummary:
    """One finished round: its steps, its last 50 steps' mean loss and EPE, its last validation and duration."""

    round: int
    steps: int
    train_loss: float
    train_epe: float
    val_epe: float | None
    val_d1_all: float | None
    seconds: float


def recent_mean(values: list[float]) -> float:
    """The mean of the last 50 values (NaN for none): what a row and a summary report of a round's steps."""
    return float(np.mean(values[-50:])) if values else float("nan")


def round_summary(number: int, losses: list[float], epes: list[float], val: EvaluationResult | None,
                  started: float) -> RoundSummary:
    """The summary of round ``number`` (1-based) whose steps (this session's) had ``losses`` and ``epes``."""
    return RoundSummary(number, len(losses), recent_mean(losses), recent_mean(epes),
                        val.all.epe if val else None, val.all.d1_all if val else None, time.time() - started)


class MetricsLog:
    """A run's per-epoch rows (:attr:`history`), curve points (:attr:`curve`) and round summaries, and their files.

    ``out`` is the run folder the files go to (None: nothing is written: an in-memory run, or a rank
    other than 0); ``title`` and ``rounds`` head the learning-curve picture.
    """

    def __init__(self, out: Path | None, title: str = "", rounds: int | None = None) -> None:
        self.out, self.title, self.rounds = out, title, rounds
        #: one row per epoch (``metrics.csv``)
        self.history: list[dict[str, Any]] = []
        #: learning-curve points (``curve.csv``): global_step, round, train_epe (mean since the last point), val_epe, time
        self.curve: list[dict[str, Any]] = []
        #: the train EPE of every step since the last curve point
        self.curve_window: list[float] = []
        self.summaries: list[RoundSummary] = []
        self._tensorboard: Any = None
        self._tensorboard_opened = False

    def add_curve_point(self, global_step: int, round_number: int, val_epe: float) -> None:
        """A curve point after step ``global_step`` (in round ``round_number``, 1-based); starts a new window."""
        self.curve.append({
            "global_step": global_step, "round": round_number,
            "train_epe": float(np.mean(self.curve_window)) if self.curve_window else float("nan"),
            "val_epe": val_epe, "time": time.time(),
        })
        self.curve_window = []

    def add_epoch(self, round_number: int, epoch_number: int, global_step: int, losses: list[float],
                  epes: list[float], val: EvaluationResult | None, constant: ConstantGuess | None, lr: float
                  ) -> dict[str, Any]:
        """The row of an epoch (round and epoch 1-based) that ended after step ``global_step``, added to :attr:`history`.

        ``losses`` and ``epes`` are the round's steps so far; ``constant`` is the best constant guess to
        report beside the validation (None: none, or no validation).
        """
        row = {
            "round": round_number, "epoch": epoch_number, "global_step": global_step,
            "train_loss": recent_mean(losses), "train_epe": recent_mean(epes),
            "val_epe": val.all.epe if val else float("nan"), "val_d1_all": val.all.d1_all if val else float("nan"),
            "val_bad_3": val.all.bad_3 if val else float("nan"),
            "constant_epe": constant.epe if constant else float("nan"), "lr": lr, "time": time.time(),
        }
        self.history.append(row)
        return row

    @staticmethod
    def epoch_line(row: dict[str, Any], constant: ConstantGuess | None) -> str:
        """The line printed after an epoch: its loss and EPEs, the validation as a multiple of ``constant`` (if any)."""
        versus = ""
        if constant:
            versus = f" ({row['val_epe'] / constant.epe:.2f}x the constant guess {constant.epe:.3f})"
        return (f"round {row['round']} epoch {row['epoch']}: loss {row['train_loss']:.3f}, train EPE "
                f"{row['train_epe']:.3f}, val EPE {row['val_epe']:.3f}{versus}, val D1 {row['val_d1_all']:.2f} %")

    def to_tensorboard(self, row: dict[str, Any]) -> None:
        """The row's scalars into ``out/tensorboard``, at its global step (nothing without an ``out`` or tensorboard)."""
        writer = self._writer()
        if writer is not None:
            for key in TENSORBOARD_KEYS:
                writer.add_scalar(key, row[key], row["global_step"])

    def _writer(self) -> Any:
        if not self._tensorboard_opened and self.out is not None:
            self._tensorboard_opened = True
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # tensorboard is optional
                pass
            else:
                self._tensorboard = SummaryWriter(str(self.out / "tensorboard"))
        return self._tensorboard

    def write(self, constant: Callable[[], ConstantGuess | None]) -> None:
        """``metrics.csv`` and ``curve.csv`` rewritten from the rows held (so a resumed run never repeats a row), and
        ``learning_curve.png`` drawn from them with ``constant()`` as its dashed line (asked only when there is a row
        to draw: it may read the validation data, which a stop before the first row must not need)."""
        if self.out is None:
            return
        for name, rows in (("metrics.csv", self.history), ("curve.csv", self.curve)):
            if rows:
                buffer = io.StringIO()
                writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
                writer.writeheader()
                writer.writerows(rows)
                atomic_write_text(self.out / name, buffer.getvalue())
        if self.curve or self.history:
            plot_learning_curve(self.out / "learning_curve.png", self.curve, self.history, constant(), title=self.title,
                                rounds=self.rounds)


def summary_table(summaries: list[RoundSummary]) -> str:
    """The per-round table printed at the end of a run."""
    lines = [f"{'round':>5} {'steps':>6} {'train loss':>10} {'train EPE':>9} {'val EPE':>8} {'val D1 %':>8} {'time s':>7}"]
    for s in summaries:
        val_epe = f"{s.val_epe:8.3f}" if s.val_epe is not None else f"{'-':>8}"
        val_d1 = f"{s.val_d1_all:8.2f}" if s.val_d1_all is not None else f"{'-':>8}"
        lines.append(f"{s.round:5d} {s.steps:6d} {s.train_loss:10.3f} {s.train_epe:9.3f} {val_epe} {val_d1} {s.seconds:7.0f}")
    return "\n".join(lines)
