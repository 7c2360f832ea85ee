"""A training run's files of record: ``last.pth`` (an exact resume), ``final.pth`` and ``summary.json``.

``last.pth`` is written atomically after every epoch, on Ctrl-C and at the end, and never with weights
that are not finite (the last good one stays). It is a dict of tensors and plain data saved with
``torch.save`` (so ``weights_only`` loading reads it), tagged ``"format": "fadnet_nas.train/1"``, with
these keys in this order:

- ``format`` — :data:`FORMAT`;
- ``state_dict`` — the trained network's weights (never DDP-wrapped: no ``module.`` prefix);
- ``optimizer``, ``scaler`` — the optimizer's and the AMP gradient scaler's ``state_dict()``;
- ``ema`` — the moving average's ``state_dict()`` (:class:`~.average.WeightAverage`), only where the
  schedule keeps one;
- ``position`` — :class:`Position` as a dict: the next step to run;
- ``rng`` — the global generators' states (:func:`~.state.rng_state`);
- ``spec``, ``schedule`` — the network's spec and the schedule, as dicts; a resume must have the same spec
  (content hash) and the same rounds and average (:func:`read_last`);
- ``history``, ``curve``, ``curve_window``, ``summaries`` — the :class:`~.metrics_log.MetricsLog`: epoch rows,
  curve points, the train EPEs since the last point, finished rounds' summaries (as dicts);
- ``skipped`` — the messages of the corrupt samples skipped;
- a trainer subclass's own entries (:meth:`~.trainer.Trainer._extra_state`; a supernet's ``supernet``),
  checked on resume;
- ``init`` — the checkpoint the run started from, ``{"path", "sha256"}``, or None.

A resume needs the keys of :data:`RESUMABLE` (``curve``, ``curve_window`` and ``skipped`` default to
empty). ``final.pth`` holds ``state_dict`` (the weights validation scored: the moving average, if
any), ``spec``, ``summary`` (what ``summary.json`` holds) and the subclass's entries.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import torch

from ..errors import TrainingError
from ..evaluation import ConstantGuess
from ..files import atomic_save, atomic_write_text
from ..model.checkpoint import read_checkpoint
from ..spec import Spec, spec_from_dict
from .average import WeightAverage
from .metrics_log import MetricsLog, RoundSummary
from .schedule import Schedule, schedule_from_dict
from .state import describe_init, rng_state, set_rng_state

#: the tag of ``last.pth``'s layout (the module docstring); a change of its keys' meaning gets a new one
FORMAT = "fadnet_nas.train/1"
#: the keys a ``last.pth`` must hold to be resumed
RESUMABLE = ("state_dict", "optimizer", "scaler", "position", "rng", "spec", "schedule", "history", "summaries")
#: the files of a run folder a killed write may have left a temporary copy of
RUN_FILES = ("last.pth", "final.pth", "metrics.csv", "curve.csv", "learning_curve.png", "summary.json", "schedule.yaml")


@dataclass
class Position:
    """Where a run stands: the next step to run is (round, epoch, step)."""

    round: int = 0
    epoch: int = 0
    step: int = 0
    global_step: int = 0


def weights_finite(*networks: torch.nn.Module) -> bool:
    """Whether every floating-point parameter and buffer of ``networks`` is finite (one device synchronisation)."""
    tensors = [t for m in networks for t in (*m.parameters(), *m.buffers()) if t.is_floating_point()]
    return bool(torch.stack([torch.isfinite(t).all() for t in tensors]).all())


def last_good(path: Path | None) -> str:
    """Which checkpoint a stop leaves (``path``: a run's ``last.pth``, None in memory): named only when it is there."""
    if path is None:
        return "nothing was saved"
    return f"the last good checkpoint is {path}" if path.is_file() else "no checkpoint was saved yet"


def save_last(path: Path, *, network: torch.nn.Module, optimizer: torch.optim.Optimizer, scaler: torch.amp.GradScaler,
              average: WeightAverage | None, position: Position, spec: Spec, schedule: Schedule, metrics: MetricsLog,
              skipped: list[str], extra: dict[str, Any], init: dict[str, str] | None) -> None:
    """Write ``last.pth`` at ``path`` atomically (the keys of the module docstring).

    Raises :class:`TrainingError` instead where a weight is not finite: weights that turn non-finite
    in an update make the next step's loss non-finite, which stops the run; this check covers the
    update just before a save, at no cost per step.
    """
    if not weights_finite(network, *((average.module,) if average is not None else ())):
        raise TrainingError(f"non-finite weights after {position.global_step} steps (is the learning rate "
                            f"too high?); not saved, {last_good(path)}")
    payload = {
        "format": FORMAT,
        "state_dict": network.state_dict(),
        "optimizer": optimizer.state_dict(),
        "scaler": scaler.state_dict(),
        **({"ema": average.state_dict()} if average is not None else {}),
        "position": dataclasses.asdict(position),
        "rng": rng_state(),
        "spec": spec.to_dict(),
        "schedule": schedule.to_dict(),
        "history": metrics.history,
        "curve": metrics.curve,
        "curve_window": metrics.curve_window,
        "summaries": [dataclasses.asdict(s) for s in metrics.summaries],
        "skipped": skipped,
        **extra,
        "init": init,
    }
    atomic_save(path, lambda f: torch.save(payload, f))


def read_last(path: Path, trust: bool, spec: Spec, schedule: Schedule, check_extra: Callable[[dict[str, Any]], None],
              init: dict[str, str] | None, init_given: bool) -> dict[str, Any]:
    """``last.pth`` at ``path``, checked to be a checkpoint of this run; raises :class:`TrainingError` if not.

    Its spec must be ``spec`` (by content hash) and its schedule ``schedule`` (rounds and average;
    other optimizer settings may change), ``check_extra`` raises for a subclass's entries of another
    run, and where the run was given an init file (``init_given``; ``init`` its record) the checkpoint
    must record the same (by SHA-256). ``trust`` reads a checkpoint that holds arbitrary Python
    objects (see :func:`fadnet_nas.model.checkpoint.read_checkpoint`); ours never need it.
    """
    state = read_checkpoint(path, trust)
    missing = [key for key in RESUMABLE if key not in state]
    if missing:
        raise TrainingError(f"{path}: is not a resumable checkpoint (no {', '.join(missing)}); "
                            "a final.pth holds weights only: resume from the last.pth of a run folder")
    saved_spec = spec_from_dict(state["spec"], source=f"{path}: spec")
    if saved_spec.content_hash != spec.content_hash:
        raise TrainingError(f"{path}: was trained with spec {saved_spec.name!r} ({saved_spec.content_hash}), "
                            f"not {spec.name!r} ({spec.content_hash})")
    saved = schedule_from_dict(state["schedule"])
    if (saved.rounds, saved.ema, saved.ema_warmup, saved.reset_each_round) != (
            schedule.rounds, schedule.ema, schedule.ema_warmup, schedule.reset_each_round):
        raise TrainingError(f"{path}: was trained with a different schedule; resume with the same one")
    check_extra(state)
    recorded = state.get("init")
    if init_given and (recorded or {}).get("sha256") != (init or {}).get("sha256"):
        raise TrainingError(f"{path}: the run started from {describe_init(recorded)}, "
                            f"not from {describe_init(init)}; resume with the same init file or start a new run folder")
    return state


class Restored(NamedTuple):
    """What :func:`restore_last` gives back of a run's state besides what it loads in place."""

    position: Position
    skipped: list[str]
    init: dict[str, str] | None


def restore_last(state: dict[str, Any], *, network: torch.nn.Module, optimizer: torch.optim.Optimizer,
                 scaler: torch.amp.GradScaler, average: WeightAverage | None, metrics: MetricsLog) -> Restored:
    """Load a :func:`read_last` state into the run's objects and the global generators."""
    network.load_state_dict(state["state_dict"])
    optimizer.load_state_dict(state["optimizer"])
    scaler.load_state_dict(state["scaler"])
    if average is not None:
        average.load_state_dict(state["ema"])
    position = Position(**state["position"])
    metrics.history = list(state["history"])
    metrics.curve = list(state.get("curve", []))
    metrics.curve_window = list(state.get("curve_window", []))
    metrics.summaries = [RoundSummary(**s) for s in state["summaries"]]
    skipped = list(state.get("skipped", []))
    set_rng_state(state["rng"])
    return Restored(position, skipped, state.get("init"))


def run_summary(*, spec: Spec, metrics: MetricsLog, position: Position, skipped: list[str], checksums: list[str],
                final_path: Path | None, constant: ConstantGuess | None, init: dict[str, str] | None,
                averaged: bool) -> dict[str, Any]:
    """What ``summary.json`` (and ``final.pth``'s ``summary``) holds of a finished run.

    ``checksums`` are every rank's weight checksums (:func:`~.state.weights_checksum`), ``final_path``
    the ``final.pth`` written (None in memory), ``averaged`` whether the weights are a moving average.
    """
    return {
        "spec": spec.to_dict(),
        "content_hash": spec.content_hash,
        "rounds": [dataclasses.asdict(s) for s in metrics.summaries],
        "global_steps": position.global_step,
        "skipped_corrupt_samples": len(skipped),
        "rank_weight_checksums": checksums,
        "ranks_identical": len(set(checksums)) == 1,
        "final_checkpoint": str(final_path) if final_path is not None else None,
        "constant_guess": dataclasses.asdict(constant) if constant is not None else None,
        "init": init,
        "weights": "moving average" if averaged else "last step",
    }


def write_final(out: Path, network: torch.nn.Module, spec: Spec, summary: dict[str, Any], extra: dict[str, Any]) -> None:
    """``out/final.pth`` (``network``'s weights, the spec, ``summary``, the subclass's ``extra`` entries), then
    ``out/summary.json``, each atomically."""
    payload = {"state_dict": network.state_dict(), "spec": spec.to_dict(), "summary": summary, **extra}
    atomic_save(out / "final.pth", lambda f: torch.save(payload, f))
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
