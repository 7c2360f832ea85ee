"""The search's accuracy estimates behind one call: ``estimate.score(spec) -> EPE``.

- :class:`ProxyAccuracy` trains each candidate from scratch for a few hundred steps (minutes each);
- :class:`SupernetAccuracy` slices the candidate out of a trained weight-sharing supernet,
  recalibrates its BN statistics and validates it (seconds each).

Each has a ``source`` and a ``key`` the trials record (``accuracy_source``, ``accuracy_key``) so
that results of different estimates are never mixed in the cache, and a ``settings`` dict the
study stores. :func:`supernet_pairs` says which candidates a supernet must cover for a search.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from torch import Tensor

from ..cost import FlopBound, Target, latency_estimator, spec_costs
from ..deploy.runtime import Runtime
from ..errors import TrainingError, UsageError
from ..evaluation import constant_guess
from ..spec import SearchSpace, Spec, padded_size
from ..supernet.scorer import SupernetScorer
from ..supernet.store import SupernetSettings, TrainedSupernet, find_supernet, open_trained, train_supernet
from ..training import TRAINING_REVISION, load_schedule
from .proxy import ProxyConfig, proxy_epe

Pair = tuple[int, int]
#: validation pairs a search's supernet score is the EPE over (``search --supernet-score-samples``): the supernet's own 16
#: rank the same 12 subnets as 256 pairs do at Kendall tau 0.39, 128 at 0.76 (README, "Supernet fidelity")
SCORE_SAMPLES = 128
RATIO_KEYS = ("encoder_ratio", "decoder_ratio")


class AccuracyEstimate(Protocol):
    source: str

    @property
    def key(self) -> str: ...

    def settings(self) -> dict[str, Any]: ...

    def covers(self, spec: Spec) -> bool: ...

    def score(self, spec: Spec, precision: str = "fp32") -> float:
        """Validation EPE of ``spec`` run (not trained) in ``precision``."""
        ...


@dataclass
class ProxyAccuracy:
    """Validation EPE after a short from-scratch training of the candidate (:mod:`.proxy`)."""

    proxy: ProxyConfig
    source: str = "proxy"

    @property
    def key(self) -> str:
        return "proxy"

    def settings(self) -> dict[str, Any]:
        p = self.proxy
        return {"steps": p.steps, "crop": list(p.crop), "batch_size": p.batch_size, "train_samples": p.train_samples,
                "val_samples": p.val_samples, "data": p.data, "schedule": load_schedule(p.schedule).to_dict(),
                "training_revision": TRAINING_REVISION}

    def covers(self, spec: Spec) -> bool:
        return True

    def score(self, spec: Spec, precision: str = "fp32") -> float:
        return proxy_epe(spec, self.proxy, precision)


@dataclass
class SupernetAccuracy:
    """Validation EPE of the candidate's slice of a trained supernet, BN recalibrated."""

    trained: TrainedSupernet
    device: str = "cpu"
    #: validation pairs a score is the EPE over (None: the supernet's own ``val_samples``, which its training validated on)
    val_samples: int | None = None
    source: str = "supernet"
    _scorer: SupernetScorer | None = field(default=None, init=False, repr=False)

    @property
    def score_samples(self) -> int:
        return self.trained.settings.val_samples if self.val_samples is None else self.val_samples

    @property
    def supernet_hash(self) -> str:
        return self.trained.content_hash

    @property
    def key(self) -> str:
        # scores over the supernet's own validation pairs keep the key they had before the count could be chosen
        own = self.score_samples == self.trained.settings.val_samples
        return f"supernet:{self.trained.content_hash}" + ("" if own else f":val{self.score_samples}")

    def settings(self) -> dict[str, Any]:
        s = self.trained.settings
        return {"source": "supernet", "supernet": s.content_hash, "steps": s.steps, "crop": list(s.crop),
                "batch_size": s.batch_size, "val_samples": s.val_samples, "score_samples": self.score_samples, "data": s.data,
                "widest": list(s.widest), "sandwich": s.sandwich.to_dict()}

    @property
    def scorer(self) -> SupernetScorer:
        if self._scorer is None:
            self._scorer = self.trained.scorer(self.device, self.score_samples)
        return self._scorer

    def constant_epe(self) -> float:
        """EPE of the best constant guess on the validation pairs every subnet is scored on."""
        s = self.trained.settings
        return constant_guess(self.scorer.val_data, s.data.split(":")[0], s.base.max_disp, self.score_samples).epe

    def weights(self, spec: Spec) -> dict[str, Tensor]:
        """The weights ``spec`` inherits from the supernet, BN recalibrated (what export writes beside it)."""
        return self.scorer.subnet(spec.encoder_ratio, spec.decoder_ratio).state_dict()

    def covers(self, spec: Spec) -> bool:
        base = self.trained.settings.base
        same_rest = spec.replace(name=base.name, encoder_ratio=base.encoder_ratio,
                                 decoder_ratio=base.decoder_ratio).content_hash == base.content_hash
        widest = self.trained.settings.widest
        return same_rest and spec.encoder_ratio <= widest[0] and spec.decoder_ratio <= widest[1]

    def score(self, spec: Spec, precision: str = "fp32") -> float:
        if not self.covers(spec):
            widest = self.trained.settings.widest
            raise TrainingError(f"E={spec.encoder_ratio} D={spec.decoder_ratio} is not a subnet of supernet "
                                f"{self.trained.content_hash} (widths up to E={widest[0]} D={widest[1]}, one base spec)")
        return self.scorer.score_ratios(spec.encoder_ratio, spec.decoder_ratio, precision)


def ratio_pairs(space: SearchSpace, base: Spec) -> list[Pair]:
    """Every (E, D) of a space over the ratios only (a supernet covers nothing else)."""
    others = sorted(set(space.params) - set(RATIO_KEYS))  # (a space's precision is not a param: scored per trial)
    if others:
        raise UsageError(f"accuracy supernet: space {space.name!r} also searches {', '.join(others)}; a supernet "
                         "shares weights across ratios only: score this space with the proxy", field="accuracy")
    def values(key: str, fixed: int) -> tuple[int, ...]:
        return space.params[key].values() if key in space.params else (fixed,)
    return [(e, d) for e in values("encoder_ratio", base.encoder_ratio) for d in values("decoder_ratio", base.decoder_ratio)
            if space.ratio_problem(e, d) is None]


def pairs_up_to(space: SearchSpace, base: Spec, limit: str, what: str = "max ratios") -> list[Pair]:
    """Every pair of the space up to ``limit`` ("E,D"; errors are about ``what``)."""
    try:
        e_max, d_max = (int(v) for v in limit.split(","))
    except ValueError:
        raise UsageError(f"{limit!r} is not E,D (two integers)", field=what) from None
    if e_max < 1 or d_max < 1:
        raise UsageError(f"{limit!r}: E and D must be at least 1", field=what)
    return [(e, d) for e, d in ratio_pairs(space, base) if e <= e_max and d <= d_max]


def supernet_pairs(space: SearchSpace, base: Spec, target: Target, budget_ms: float, height: int,
                   width: int, backend: str = "eager", precision: str = "fp32") -> list[Pair]:
    """The candidates a supernet must cover: every pair of the space that could meet the budget, fastest first.

    On a device profile that is the pairs its predicted latency puts within the budget. On a measured
    device, timing every pair would cost more than the search, so the FLOP bound (a latency no
    implementation beats) decides: a superset of the feasible pairs. Both grow with E and with D
    (every layer widens), so each row of E is priced upwards in D only until the budget is passed.
    """
    precisions = space.precisions or (precision,)
    if target.is_profile:  # the fastest precision the space may run a pair in decides
        estimators = [latency_estimator(target, runtime=Runtime(backend, p)) for p in precisions]
    else:
        estimators = [FlopBound(target, precision="bf16" if "bf16" in precisions else "fp32")]
    run_size = padded_size(height, width)
    by_encoder: dict[int, list[int]] = {}
    for e, d in ratio_pairs(space, base):
        by_encoder.setdefault(e, []).append(d)
    within: list[tuple[float, Pair]] = []
    for e in sorted(by_encoder):
        row = 0
        for d in sorted(by_encoder[e]):
            spec = base.replace(encoder_ratio=e, decoder_ratio=d)
            costs = spec_costs(spec, *run_size)
            latency = min(e.estimate(spec, height, width, costs).latency_ms for e in estimators)
            if latency > budget_ms:
                break
            within.append((latency, (e, d)))
            row += 1
        if row == 0:  # even the narrowest decoder of this E is over: wider E are too
            break
    return [pair for _, pair in sorted(within)]


def parse_accuracy(value: str) -> tuple[str, str | None]:
    """``proxy``, ``supernet`` or ``supernet:PATH`` (a trained supernet's folder): how candidates are scored."""
    kind, _, path = value.partition(":")
    if kind not in ("proxy", "supernet") or (kind == "proxy" and path):
        raise UsageError(f"{value!r} is not proxy, supernet or supernet:PATH", field="accuracy")
    return kind, path or None


def supernet_accuracy(settings: SupernetSettings, path: str | None, root: str | Path, device: str, progress: bool,
                      log: Callable[[str], None], val_samples: int | None = None) -> SupernetAccuracy:
    """The supernet estimate for a search: the given one, a matching finished one under ``root``, or a new one.

    A new one is trained here (resumably: rerun the command after an interruption to continue it).
    """
    if path is not None:
        trained = open_trained(path)
        wide = trained.settings.widest
        if trained.settings.base.content_hash != settings.base.content_hash:
            raise UsageError(f"accuracy supernet:{path}: was trained on another base spec than the space's "
                             f"({trained.settings.base.name})", field="accuracy")
        if wide[0] < settings.widest[0] or wide[1] < settings.widest[1]:
            log(f"note: supernet {trained.content_hash} reaches E={wide[0]} D={wide[1]}; candidates wider than that "
                "that could meet the budget are left unscored")
        log(f"accuracy: supernet {trained.content_hash} from {trained.folder}")
        return SupernetAccuracy(trained, device, val_samples)
    found = find_supernet(settings, root)
    if found is not None:
        log(f"accuracy: reusing supernet {found.content_hash} ({found.folder}; widths up to "
            f"E={found.settings.widest[0]} D={found.settings.widest[1]})")
        return SupernetAccuracy(found, device, val_samples)
    e, d = settings.widest
    log(f"accuracy: training supernet {settings.content_hash} over {len(settings.pairs)} pairs (widths up to E={e} D={d}), "
        f"{settings.steps} steps with the sandwich rule at {settings.crop[0]}x{settings.crop[1]} into "
        f"{Path(root) / settings.content_hash}; interrupted, it resumes when the command is run again")
    trained = train_supernet(settings, root, device, progress=progress, report=progress)
    return SupernetAccuracy(trained, device, val_samples)
