"""One trial of the search: sample a spec, reuse a cached result or price and train it.

What a trial stores (user attributes): ``content_hash``, ``spec`` (the spec as a dict),
``latency_ms``, ``latency_source`` (measured | predicted), ``device``, ``resolution``,
``gflops`` (**GMACs**, fvcore's multiply-accumulate convention, like the rest of the project;
also stored as ``gmacs``), ``params_m``, ``status`` and ``worker``. Its values are
(EPE, latency_ms) and its constraint is ``latency_ms - budget_ms`` (feasible when <= 0).

- **Trained** (``status: trained``, ``trained: true``): latency within ``prune_factor x budget``;
  the proxy EPE is real. Over-budget ones in that margin are COMPLETE and infeasible, so the
  dashboard draws them grey and ``study.best_trials`` leaves them out.
- **Over budget** (``status: over-budget``): latency above ``prune_factor x budget``: recorded
  **PRUNED**, with its real latency and constraint but no values, never trained. An EPE
  placeholder would be a number nobody measured: it would be plotted on the dashboard and
  could end up in an export, so the trial carries no objective values at all.
- **FLOP bound** (the cheap proxy, ``latency_bound_ms``): every trial records its MACs (fvcore's
  count) divided by the device's peak rate, a latency no implementation can beat. On a
  *measured* device, a candidate whose bound alone exceeds ``prune_factor x budget`` is
  recorded over-budget as above **without being measured**, with ``latency_source:
  flop-bound`` and ``latency_ms`` = the bound (a true lower bound, so "infeasible by at least
  this much" stays truthful). On a profile the prediction costs no more than the bound and is
  never below it, so profiles always price with the prediction.
- **Cached** (``status: cached``, ``cached_from: N``): a spec whose content hash already has a
  COMPLETE (or over-budget PRUNED) trial in the study gets that trial's values and attributes;
  nothing is trained or measured again. A spec that another worker is evaluating right now (a
  RUNNING trial with the same hash and a lower number) is waited for, then reused; if that
  worker died (its trial turns FAIL through the heartbeat), this trial evaluates the spec itself.
"""

from __future__ import annotations

import dataclasses
import math
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NoReturn

import optuna
import torch
from optuna.storages import BaseStorage
from optuna.trial import FrozenTrial, Trial, TrialState

from ..cost import FlopBound, LatencyEstimator, Target, latency_estimator, spec_costs
from ..deploy.runtime import Runtime
from ..errors import CandidateFailed, TrainingError
from ..model import build_model
from ..spec import SearchSpace, Spec, padded_size
from .accuracy import AccuracyEstimate, ProxyAccuracy
from .optuna_compat import fail_stale_trials, set_dashboard_constraints
from .proxy import ProxyConfig

CONSTRAINT_KEY = "latency_over_budget_ms"
_COPIED_ATTRS = ("latency_ms", "latency_source", "device", "resolution", "gflops", "gmacs", "params_m",
                 "latency_bound_ms", "latency_p10_ms", "latency_p90_ms", "epe", "accuracy_source", "supernet_hash",
                 "backend", "precision")


@dataclass
class SearchObjective:
    """The callable handed to ``study.optimize``; returns (EPE, latency_ms).

    ``estimator`` gives a candidate's latency on ``target`` (default: predicted on a profile,
    measured on a local device); ``bound`` is the FLOP bound used to prune before measuring.
    """

    space: SearchSpace
    base: Spec
    budget_ms: float
    target: Target
    height: int
    width: int
    proxy: ProxyConfig
    storage: BaseStorage
    prune_factor: float = 1.2
    name_prefix: str = "search"
    poll_s: float = 1.0
    log: Callable[[str], None] = print
    estimator: LatencyEstimator | None = None
    bound: FlopBound | None = None
    #: the accuracy estimate (default: the per-candidate training proxy of ``proxy``)
    accuracy: AccuracyEstimate | None = None
    #: how candidates run (their latency is that backend's); the space's ``precision`` choices,
    #: when it has them, replace ``precision`` trial by trial
    backend: str = "eager"
    precision: str = "fp32"
    _run_size: tuple[int, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.accuracy = self.accuracy or ProxyAccuracy(self.proxy)
        self.estimator = self.estimator or latency_estimator(self.target, runtime=Runtime(self.backend, self.precision))
        self.bound = self.bound or FlopBound(self.target)
        self._bf16_bound = FlopBound(self.target, precision="bf16")
        self._run_size = padded_size(self.height, self.width)
        if self.target.is_profile:  # refuse now, not at the first bf16 trial
            for precision in self.space.precisions or (self.precision,):
                self.target.profile.require_runtime(Runtime(self.backend, precision))

    def precision_for(self, trial: Trial) -> str:
        if self.space.precisions:
            return trial.suggest_categorical("precision", list(self.space.precisions))
        return self.precision

    def estimator_for(self, precision: str) -> LatencyEstimator:
        runtime = Runtime(self.backend, precision)
        if getattr(self.estimator, "runtime", runtime) == runtime:
            return self.estimator
        return dataclasses.replace(self.estimator, runtime=runtime)

    def _failed(self, trial: Trial, cause: str) -> NoReturn:
        """Record why ``trial`` could not be scored and fail it (the search goes on; see run_search).

        ``cause`` says it without naming the trial (``fail_cause``), so that failures of the same cause compare equal.
        """
        reason = f"trial {trial.number} {trial.params}: {cause}"
        trial.set_user_attr("status", "failed")
        trial.set_user_attr("fail_reason", reason)
        trial.set_user_attr("fail_cause", cause)
        self.log(reason)
        raise CandidateFailed(reason)

    def set_constraint(self, trial: Trial, value: float) -> None:
        """Record ``latency - budget`` where both Optuna 5 and optuna-dashboard 0.21 read it."""
        trial.set_constraint(CONSTRAINT_KEY, value)
        set_dashboard_constraints(self.storage, trial, [value])

    def spec_for(self, trial: Trial) -> Spec:
        changes = {}
        for key, domain in self.space.params.items():
            if domain.choices is not None:
                changes[key] = trial.suggest_categorical(key, list(domain.choices))
            else:
                changes[key] = trial.suggest_int(key, domain.low, domain.high, step=domain.step)
        e, d = changes.get("encoder_ratio", self.base.encoder_ratio), changes.get("decoder_ratio", self.base.decoder_ratio)
        return self.base.replace(name=f"{self.name_prefix}-e{e}d{d}", **changes)

    # cache -------------------------------------------------------------------------------
    def _same_spec(self, trial: Trial, content_hash: str) -> tuple[FrozenTrial | None, FrozenTrial | None]:
        """(a finished trial with this hash, an earlier RUNNING trial with it) in the study."""
        done = running = None
        key = self.accuracy.key
        mine = (trial.user_attrs.get("backend", "eager"), trial.user_attrs.get("precision", "fp32"))
        for other in trial.study.get_trials(deepcopy=False):
            if other.number == trial.number or other.user_attrs.get("content_hash") != content_hash:
                continue
            if (other.user_attrs.get("backend", "eager"), other.user_attrs.get("precision", "fp32")) != mine:
                continue
            if other.user_attrs.get("accuracy_key", "proxy") != key:  # scored by another estimate
                continue
            finished = other.state == TrialState.COMPLETE or (
                other.state == TrialState.PRUNED and other.user_attrs.get("status") == "over-budget")
            if finished and done is None:
                done = other
            elif other.state == TrialState.RUNNING and other.number < trial.number and running is None:
                running = other
        return done, running

    def _cached(self, trial: Trial, content_hash: str) -> FrozenTrial | None:
        while True:
            done, running = self._same_spec(trial, content_hash)
            if done is not None or running is None:
                return done
            # Another worker evaluates this spec: wait for it rather than train it twice. A dead
            # worker's trial turns FAIL once its heartbeat is stale; then we evaluate it ourselves.
            time.sleep(self.poll_s)
            fail_stale_trials(trial.study)

    def _reuse(self, trial: Trial, source: FrozenTrial) -> tuple[float, float]:
        for key in _COPIED_ATTRS:
            if key in source.user_attrs:
                trial.set_user_attr(key, source.user_attrs[key])
        trial.set_user_attr("status", "cached")
        trial.set_user_attr("cached_from", source.number)
        latency = float(source.user_attrs["latency_ms"])
        self.set_constraint(trial, latency - self.budget_ms)
        self.log(f"trial {trial.number}: {trial.params} is trial {source.number}'s spec; reused its result")
        if source.state == TrialState.PRUNED:
            raise optuna.TrialPruned(f"over budget (cached from trial {source.number})")
        epe, latency_value = source.values
        return float(epe), float(latency_value)

    # the trial ---------------------------------------------------------------------------
    def __call__(self, trial: Trial) -> tuple[float, float]:
        spec = self.spec_for(trial)
        precision = self.precision_for(trial)
        content_hash = spec.content_hash
        trial.set_user_attr("backend", self.backend)
        trial.set_user_attr("precision", precision)
        trial.set_user_attr("content_hash", content_hash)  # after the runtime: other workers look for both
        trial.set_user_attr("accuracy_key", self.accuracy.key)
        trial.set_user_attr("accuracy_source", self.accuracy.source)
        if self.accuracy.source == "supernet":
            trial.set_user_attr("supernet_hash", self.accuracy.supernet_hash)
        trial.set_user_attr("spec", spec.to_dict())
        trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
        cached = self._cached(trial, content_hash)
        if cached is not None:
            return self._reuse(trial, cached)

        costs = spec_costs(spec, *self._run_size)
        with torch.device("meta"):  # shapes only: no memory, no initialisation cost
            params = sum(p.numel() for p in build_model(spec).parameters())
        bound = (self._bf16_bound if precision == "bf16" else self.bound).estimate(spec, self.height, self.width, costs)
        trial.set_user_attr("resolution", f"{self.height}x{self.width}")
        trial.set_user_attr("gflops", costs.macs / 1e9)
        trial.set_user_attr("gmacs", costs.macs / 1e9)
        trial.set_user_attr("params_m", params / 1e6)
        trial.set_user_attr("latency_bound_ms", bound.latency_ms)
        limit_ms = self.prune_factor * self.budget_ms
        if not self.target.is_profile and bound.latency_ms > limit_ms:
            trial.set_user_attr("latency_ms", bound.latency_ms)
            trial.set_user_attr("latency_source", bound.source)
            trial.set_user_attr("device", bound.device)
            trial.set_user_attr("status", "over-budget")
            self.set_constraint(trial, bound.latency_ms - self.budget_ms)
            self.log(f"trial {trial.number}: {trial.params} needs at least {bound.latency_ms:.1f} ms at the device's "
                     f"peak rate ({costs.macs / 1e9:.1f} GMACs), over {self.prune_factor:g} x the {self.budget_ms:g} ms "
                     f"budget; recorded without measuring or training (pruned)")
            raise optuna.TrialPruned("over budget (FLOP bound)")

        latency = self.estimator_for(precision).estimate(spec, self.height, self.width, costs)
        trial.set_user_attr("latency_ms", latency.latency_ms)
        trial.set_user_attr("latency_source", latency.source)
        trial.set_user_attr("device", latency.device)
        if latency.spread_ms is not None:
            trial.set_user_attr("latency_p10_ms", latency.spread_ms[0])
            trial.set_user_attr("latency_p90_ms", latency.spread_ms[1])
        self.set_constraint(trial, latency.latency_ms - self.budget_ms)

        if latency.latency_ms > limit_ms:
            trial.set_user_attr("status", "over-budget")
            self.log(f"trial {trial.number}: {trial.params} {latency.latency_ms:.1f} ms ({latency.source}) is over "
                     f"{self.prune_factor:g} x the {self.budget_ms:g} ms budget; recorded without scoring (pruned)")
            raise optuna.TrialPruned("over budget")
        if latency.latency_ms > self.budget_ms and not self.accuracy.covers(spec):
            # a supernet covers the pairs that could meet the budget; this one cannot
            trial.set_user_attr("status", "over-budget")
            self.log(f"trial {trial.number}: {trial.params} {latency.latency_ms:.1f} ms is over the {self.budget_ms:g} ms "
                     "budget and outside the supernet; recorded without scoring (pruned)")
            raise optuna.TrialPruned("over budget (outside the supernet)")

        source = self.accuracy.source
        trial.set_user_attr("status", "training" if source == "proxy" else "scoring")
        try:
            epe = self.accuracy.score(spec, precision)
        except TrainingError as exc:
            self._failed(trial, f"the accuracy {source} could not score it: {exc}")
        if not math.isfinite(epe):
            self._failed(trial, f"the accuracy {source}'s validation EPE is {epe}")
        trial.set_user_attr("epe", epe)
        trial.set_user_attr("status", "trained" if source == "proxy" else "scored")
        trial.set_user_attr("trained", True)  # scored by the accuracy estimate (proxy_check counts these)
        return epe, latency.latency_ms
