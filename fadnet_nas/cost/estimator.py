"""Where latency comes from: one interface, three estimators, and the one reader of ``--device``.

``--device`` names either a **local torch device** (``auto``, ``cpu``, ``cuda``, ``cuda:N``) or a
**device profile** (a built-in name such as ``agx``, or a profile file ending in ``.yaml``/``.yml``).
:func:`resolve_device` is the only function that decides which; every command calls it. A name
without a YAML suffix is never read as a file, so a file called ``agx`` or ``cpu`` in the working
folder cannot take over the option.

Latency estimators share one call, ``estimate(spec, height, width) -> LatencyResult``:

- :class:`MeasuredLatency` — timed here (median of synchronised eval-mode forwards, :mod:`.timing`);
- :class:`PredictedLatency` — a profile's per-layer model (:mod:`.profiles`);
- :class:`FlopBound` — MACs at the device's peak rate: a latency no implementation can beat,
  the cheap proxy that prunes hopeless candidates before anything is measured.

>>> target = resolve_device("agx")
>>> target.label
'profile:agx'
>>> import fadnet_nas
>>> round(latency_estimator(target).estimate(fadnet_nas.variant("fadnet-t"), 576, 960).latency_ms)  # doctest: +SKIP
44
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import torch

from ..deploy.runtime import DEFAULT_RUNTIME, Runtime
from ..errors import UsageError
from ..model import build_model
from ..spec import Spec, padded_size
from .layers import SpecCosts, spec_costs
from .profiles import DeviceProfile, device_profile, list_profiles, load_profile
from .timing import measure_latency, measure_peak_macs_per_s

_PROFILE_SUFFIXES = (".yaml", ".yml")


@dataclass(frozen=True)
class Target:
    """What ``--device`` resolved to: a local torch device or a device profile (exactly one)."""

    label: str  # what results record: "cpu", "cuda:0", "profile:agx"
    torch_device: torch.device | None = None
    profile: DeviceProfile | None = None

    @property
    def is_profile(self) -> bool:
        return self.profile is not None


def _torch_device(value: str, what: str) -> torch.device:
    if value == "auto":
        return torch.device("cuda:0" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(value)
    except RuntimeError:
        raise UsageError(f"{value!r} is not a torch device (auto, cpu, cuda, cuda:N)", field=what) from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise UsageError(f"{value} requested but CUDA is not available on this machine", field=what)
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise UsageError(f"{value} does not exist ({torch.cuda.device_count()} CUDA device(s))", field=what)
    elif device.type != "cpu":
        raise UsageError(f"{value!r} is not supported (auto, cpu, cuda, cuda:N)", field=what)
    return device


def resolve_device(value: str, profiles: bool = True, what: str = "device") -> Target:
    """Resolve a device name; with ``profiles=False`` only local torch devices are accepted. Errors are about
    ``what`` (their :attr:`~fadnet_nas.errors.FadnetError.field`).

    ``auto`` is the first CUDA device when there is one, else the CPU.

    >>> resolve_device("cpu").torch_device
    device(type='cpu')
    """
    value = str(value).strip()
    if profiles and value.endswith(_PROFILE_SUFFIXES):
        profile = load_profile(Path(value))
        return Target(f"profile:{profile.name}", profile=profile)
    if profiles and value in list_profiles():
        profile = device_profile(value)
        return Target(f"profile:{profile.name}", profile=profile)
    try:
        device = _torch_device(value, what)
    except UsageError as exc:
        if not profiles or value.startswith(("cuda", "cpu")):
            raise
        raise UsageError(f"{exc}, nor a device profile (built-in: {', '.join(list_profiles())}; "
                         "or a profile .yaml file)", field=what) from None
    return Target(str(device), torch_device=device)


@dataclass(frozen=True)
class LatencyResult:
    """Latency of one spec at one resolution; ``spread_ms`` is (p10, p90) when measured."""

    latency_ms: float
    source: str  # "measured" | "predicted" | "flop-bound"
    device: str  # the target's label
    spread_ms: tuple[float, float] | None = None
    runtime: Runtime = DEFAULT_RUNTIME  # the backend and precision it holds for


class LatencyEstimator(Protocol):
    """Anything that gives a spec's batch-1 eval-mode latency at a resolution."""

    target: Target

    def estimate(self, spec: Spec, height: int, width: int, costs: SpecCosts | None = None) -> LatencyResult:
        """Latency of ``spec`` at ``height x width`` (padded to multiples of 64)."""
        ...


@dataclass
class MeasuredLatency:
    """Times the model on the local device: median of ``repeats`` forwards after ``warmup``."""

    target: Target
    warmup: int = 2
    repeats: int = 5
    runtime: Runtime = DEFAULT_RUNTIME

    def estimate(self, spec: Spec, height: int, width: int, costs: SpecCosts | None = None) -> LatencyResult:
        h, w = padded_size(height, width)
        report = measure_latency(build_model(spec), h, w, self.target.torch_device, warmup=self.warmup,
                                 repeats=self.repeats, runtime=self.runtime)
        return LatencyResult(report.median_ms, "measured", self.target.label, (report.p10_ms, report.p90_ms),
                             self.runtime)


@dataclass
class PredictedLatency:
    """Predicts with the profile's per-layer latency model; nothing runs."""

    target: Target
    runtime: Runtime = DEFAULT_RUNTIME

    def __post_init__(self) -> None:
        self.target.profile.require_runtime(self.runtime)

    def estimate(self, spec: Spec, height: int, width: int, costs: SpecCosts | None = None) -> LatencyResult:
        h, w = padded_size(height, width)
        return LatencyResult(self.target.profile.predict_spec_ms(spec, h, w, costs), "predicted", self.target.label,
                             runtime=self.runtime)


@dataclass
class FlopBound:
    """MACs (fvcore's count) at the device's peak rate: a lower bound on any implementation's latency.

    The peak is a profile's fitted rate ``P`` (its prediction is never below ``MACs / P``), or the
    fastest fp32 GEMM measured on the local device (measured once, on first use).
    """

    target: Target
    peak_macs_per_s: float | None = None
    #: the GEMM precision of the local peak (bf16 runs faster than the fp32 peak allows)
    precision: str = "fp32"

    def peak(self) -> float:
        if self.peak_macs_per_s is None:
            dtype = torch.bfloat16 if self.precision == "bf16" else torch.float32
            self.peak_macs_per_s = (self.target.profile.roofline.macs_per_s if self.target.is_profile
                                    else measure_peak_macs_per_s(self.target.torch_device, dtype=dtype))
        return self.peak_macs_per_s

    def estimate(self, spec: Spec, height: int, width: int, costs: SpecCosts | None = None) -> LatencyResult:
        costs = costs or spec_costs(spec, *padded_size(height, width))
        return LatencyResult(costs.macs / self.peak() * 1e3, "flop-bound", self.target.label)


def latency_estimator(target: Target, warmup: int = 2, repeats: int = 5,
                      runtime: Runtime = DEFAULT_RUNTIME) -> LatencyEstimator:
    """The estimator for a target: predicted on a profile, measured on a local device.

    ``runtime`` is the backend and precision the latency is for; a profile measured with another
    one is refused (:meth:`~fadnet_nas.cost.profiles.DeviceProfile.require_runtime`).
    """
    if target.is_profile:
        return PredictedLatency(target, runtime)
    return MeasuredLatency(target, warmup, repeats, runtime)
