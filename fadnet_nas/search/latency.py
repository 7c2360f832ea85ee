"""The latency of a candidate on the target device: the only place that reads ``--device``.

``--device`` is a local torch device (``cpu``, ``cuda``, ``cuda:N``: the model is **measured**
here with :func:`fadnet_nas.latency.measure_latency`, median of repeated synchronised runs) or
a device profile (a built-in name such as ``agx`` or a profile YAML: the latency is
**predicted** by the profile's per-layer model, :mod:`fadnet_nas.profiles`).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..cli import torch_device
from ..costs import SpecCosts, spec_costs
from ..latency import measure_latency, measure_peak_macs_per_s
from ..model import InputPadder, build_model
from ..profiles import is_profile_reference, resolve_profile
from ..spec import Spec


@dataclass(frozen=True)
class LatencyResult:
    """Latency of one spec at one resolution; ``spread_ms`` is (p10, p90) when measured."""

    latency_ms: float
    source: str  # "measured" | "predicted"
    device: str  # torch device, or "profile:<name>"
    spread_ms: tuple[float, float] | None = None


def device_label(device_arg: str) -> str:
    """What the study records as ``device`` for ``--device device_arg`` (validates it)."""
    if is_profile_reference(device_arg):
        return f"profile:{resolve_profile(device_arg).name}"
    return str(torch_device(device_arg))


def peak_macs_per_s(device_arg: str) -> float:
    """The compute ceiling behind the FLOP-based latency bound on ``device_arg``.

    A profile's fitted peak rate ``P`` (its prediction is never below ``MACs / P``), or the
    fastest fp32 GEMM measured on the local device.
    """
    if is_profile_reference(device_arg):
        return resolve_profile(device_arg).model.macs_per_s
    return measure_peak_macs_per_s(torch_device(device_arg))


def flop_bound_ms(macs: float, peak: float) -> float:
    """A lower bound on latency: the network's MACs (fvcore's count) at the device's peak rate."""
    return macs / peak * 1e3


def latency_for(spec: Spec, device_arg: str, height: int, width: int, warmup: int = 2,
                repeats: int = 5, costs: SpecCosts | None = None) -> LatencyResult:
    """Latency of ``spec`` at ``height x width`` (padded to multiples of 64) on ``device_arg``.

    >>> import fadnet_nas
    >>> latency_for(fadnet_nas.variant("fadnet-t"), "agx", 576, 960).source  # doctest: +SKIP
    'predicted'
    """
    h, w = InputPadder((height, width)).padded_shape
    if is_profile_reference(device_arg):
        profile = resolve_profile(device_arg)
        costs = costs or spec_costs(spec, h, w)
        return LatencyResult(profile.model.predict_costs_ms(costs), "predicted", f"profile:{profile.name}")
    device = torch_device(device_arg)
    report = measure_latency(build_model(spec), h, w, device, warmup=warmup, repeats=repeats)
    return LatencyResult(report.median_ms, "measured", str(device), (report.p10_ms, report.p90_ms))
