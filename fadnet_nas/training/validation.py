"""What a training run scores between its steps: each epoch's validation and the learning curve's points.

:class:`RunValidation` is the part of :class:`~.trainer.Trainer` that scores the network on the run's validation
data: the constant guess the figures are read against (computed once), an epoch's full validation and the
learning curve's cheaper points on the first ``curve_samples`` pairs. Only rank 0 scores; a supernet's trainer
scores a subnet (:meth:`RunValidation.validation_network`).
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import torch

from ..errors import TrainingError
from ..evaluation import ConstantGuess, EvaluationResult, constant_guess, evaluate


class RunValidation:
    """Validation and learning-curve points of a :class:`~.trainer.Trainer` (which sets the attributes used:
    ``config``, ``device``, ``val_data``, ``main``, ``writes``, ``metrics``, ``position``, ``final_network`` and
    ``total_steps``; ``_constant`` and ``_curve_data`` start as None)."""

    _constant: ConstantGuess | None
    _curve_data: list[Any] | None

    @property
    def constant(self) -> ConstantGuess | None:
        """The best constant guess on the validation pairs scored after every epoch (computed once)."""
        if self._constant is None and self.val_data is not None and self.main:
            self._constant = constant_guess(self.val_data, self.config.data_name, self.config.spec.max_disp,
                                            self.config.val_samples)
        return self._constant

    def curve_interval(self) -> int:
        """Steps between learning-curve points (0: no curve)."""
        cfg = self.config
        if cfg.curve_every is not None:
            return max(0, cfg.curve_every)
        if not self.writes or self.val_data is None:
            return 0
        return max(1, self.total_steps // max(1, cfg.curve_points))

    def _curve_point(self) -> None:
        """Validation EPE on the first ``curve_samples`` validation pairs (held in memory; never more than
        ``val_samples``), and train EPE."""
        cfg = self.config
        if self._curve_data is None:
            count = min(cfg.curve_samples, len(self.val_data)) if self.val_data is not None else 0
            count = min(count, cfg.val_samples) if cfg.val_samples else count
            self._curve_data = [self.val_data[i] for i in range(count)]
        val_epe = float("nan")
        if self._curve_data:
            val_epe = evaluate(self.validation_network(), self._curve_data, cfg.data_name, self.device,
                               cfg.spec.max_disp).all.epe
        self.metrics.add_curve_point(self.position.global_step, self.position.round + 1, val_epe)

    def validation_network(self) -> torch.nn.Module:
        """The network each epoch's validation and the learning curve score: :attr:`final_network` (a supernet
        scores a subnet of it)."""
        return self.final_network

    def validation_model(self) -> torch.nn.Module:
        """Deprecated: :meth:`validation_network`."""
        warnings.warn("Trainer.validation_model is deprecated; use Trainer.validation_network", DeprecationWarning,
                      stacklevel=2)
        return self.validation_network()

    def validate(self) -> EvaluationResult | None:
        """The epoch's validation of :meth:`validation_network` (None without validation data or off rank 0)."""
        if self.val_data is None or not self.main:
            return None
        result = evaluate(self.validation_network(), self.val_data, self.config.data_name, self.device,
                          self.config.spec.max_disp, max_samples=self.config.val_samples)
        if not math.isfinite(result.all.epe):
            reason = ("no validation pixel has valid ground truth" if result.all.num_pixels == 0
                      else f"validation EPE is {result.all.epe}")
            raise TrainingError(f"{reason} at round {self.position.round + 1}, epoch {self.position.epoch + 1}")
        return result
