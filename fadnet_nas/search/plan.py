"""A search's plan, decided before its first trial: the sampler, how many trials, the study's name and what the
study records about how its candidates are scored.

The command (``python -m fadnet_nas.search``) reads the options and reports; what they amount to is decided
here, so that a search started from Python is planned the same way.
"""

from __future__ import annotations

import math
from typing import Any

import optuna

from ..files.names import safe_name
from ..spec import SearchSpace, Spec
from ..supernet.store import SupernetSettings
from ..supernet.training import Sandwich
from .accuracy import SCORE_SAMPLES, AccuracyEstimate, SupernetAccuracy
from .proxy import ProxyConfig

#: finished trials of a study unless told (the TPE default) and the proxy's training steps (12 min on 2 cores)
DEFAULT_TRIALS, DEFAULT_PROXY_STEPS = 40, ProxyConfig.steps
#: a quick search (a smoke test): its trials, proxy steps and proxy samples
QUICK = dict(trials=4, proxy_steps=4, train_samples=4, val_samples=2)
#: a quick search's supernet: a smoke test of the whole path in seconds
QUICK_SUPERNET = dict(steps=4, crop=(64, 128), train_samples=4, val_samples=2, calibration_batches=1, batch_size=2)


def choose_sampler(sampler: str, accuracy: str) -> tuple[str, bool]:
    """The sampler to run and whether the feasible pairs are queued as a grid first: ``auto`` scored by the supernet
    queues every pair that could meet the budget (a score costs seconds), then runs TPE; ``auto`` otherwise is TPE."""
    if sampler != "auto":
        return sampler, False
    return "tpe", accuracy == "supernet"


def grid_size(space: SearchSpace) -> int:
    """Points of the space (each precision it searches counts once per point)."""
    return math.prod(len(d.values()) for d in space.params.values()) * len(space.precisions or (None,))


def trial_count(requested: int | None, sampler: str, space: SearchSpace, quick: bool = False) -> int:
    """Finished trials the study should hold: as requested, else a quick run's, the grid's size, or the default."""
    return requested or (QUICK["trials"] if quick else grid_size(space) if sampler == "grid" else DEFAULT_TRIALS)


def feasible_grid_trials(requested: int | None, covered: int, space: SearchSpace, quick: bool = False) -> int:
    """Trials of a feasible-grid search over ``covered`` pairs (each in every precision the space searches)."""
    per_pair = len(space.precisions or (None,))
    return requested or (min(QUICK["trials"], covered * per_pair) if quick else covered * per_pair)


def proxy_steps(requested: int | None, quick: bool = False) -> int:
    return requested or (QUICK["proxy_steps"] if quick else DEFAULT_PROXY_STEPS)


def proxy_config(steps: int, device: str, data: str, crop: tuple[int, int], quick: bool = False) -> ProxyConfig:
    """The accuracy proxy of a search (a quick one trains and validates on a handful of samples)."""
    return ProxyConfig(steps=steps, device=device, data=data, crop=crop,
                       **({k: QUICK[k] for k in ("train_samples", "val_samples")} if quick else {}))


def supernet_settings(base: Spec, pairs: list[tuple[int, int]], data: str, steps: int, sandwich: Sandwich,
                      input_scaling: float, amp: bool | None, grad_clip: float | None,
                      quick: bool = False, schedule: str = SupernetSettings.schedule,
                      seed: int = SupernetSettings.seed) -> SupernetSettings:
    """How the search's supernet over ``pairs`` is trained (a quick one: :data:`QUICK_SUPERNET`)."""
    extra = QUICK_SUPERNET if quick else {}
    return SupernetSettings(base, tuple(pairs), data=data, schedule=schedule, steps=extra.get("steps", steps),
                            seed=seed, sandwich=sandwich, input_scaling=input_scaling, amp=amp, grad_clip=grad_clip,
                            **{k: v for k, v in extra.items() if k != "steps"})


def score_samples(requested: int | None, quick: bool = False) -> int:
    """Validation pairs each supernet score is the EPE over."""
    return requested or (QUICK_SUPERNET["val_samples"] if quick else SCORE_SAMPLES)


def study_name(space: SearchSpace, device: str, budget_ms: float, height: int, width: int,
               accuracy: AccuracyEstimate, backend: str = "eager", precision: str = "fp32", quick: bool = False) -> str:
    """The default study name: space, device, budget, resolution, the supernet's hash, the runtime where it is not
    eager fp32, and ``-quick``, so that searches whose trials are not comparable never share a study."""
    tag = f"-sn{accuracy.trained.content_hash[:8]}" if isinstance(accuracy, SupernetAccuracy) else ""
    if space.precisions or (backend, precision) != ("eager", "fp32"):  # latencies of another runtime
        tag += f"-{backend}-{'+'.join(space.precisions or (precision,))}"
    short = device.split(":", 1)[-1]
    return safe_name(f"{space.name}-{short}-{budget_ms:g}ms-{height}x{width}{tag}" + ("-quick" if quick else ""))


def record_accuracy(study: optuna.Study, constant_epe: float, accuracy: AccuracyEstimate) -> None:
    """Record on a new study how its candidates are scored: the constant guess's EPE (the floor a candidate must
    beat), the estimate's source and, for a supernet, its folder (what a re-export takes the weights from).
    A resumed study keeps what it recorded."""
    if "proxy_constant_epe" in study.user_attrs:
        return
    attrs: dict[str, Any] = {"proxy_constant_epe": constant_epe, "accuracy_floor_epe": constant_epe,
                             "accuracy_source": accuracy.source}
    if isinstance(accuracy, SupernetAccuracy):
        attrs["supernet_folder"] = str(accuracy.trained.folder.resolve())
    for key, value in attrs.items():
        study.set_user_attr(key, value)


def queue_pairs(study: optuna.Study, pairs: list[tuple[int, int]], precisions: tuple[str, ...] | None = None) -> int:
    """Queue the (E, D) pairs (in each of ``precisions``, if the space searches them) the study has not tried or
    queued yet (a resumed study queues nothing twice); returns how many were queued."""
    keys = ("encoder_ratio", "decoder_ratio", "precision")
    trials = study.get_trials(deepcopy=False)
    seen = {tuple(t.params.get(k) for k in keys) for t in trials}
    seen |= {tuple(t.system_attrs.get("fixed_params", {}).get(k) for k in keys) for t in trials}
    fresh = [(e, d, p) for e, d in pairs for p in (precisions or (None,)) if (e, d, p) not in seen]
    for e, d, p in fresh:
        params = {"encoder_ratio": e, "decoder_ratio": d, **({"precision": p} if p else {})}
        study.enqueue_trial(params, user_attrs={"queued": "feasible-grid"})
    return len(fresh)
