"""What a spec costs, in one report: parameters, MACs, activations and (optionally) latency.

This is what ``python -m fadnet_nas.info`` prints (:func:`format_summary`) or gives as JSON
(:func:`summarize`).
"""

from __future__ import annotations

from typing import Any

from ..deploy.runtime import DEFAULT_RUNTIME, Runtime
from ..model import build_model
from ..spec import Spec, padded_size
from .estimator import Target, latency_estimator
from .macs import count_macs, shape_macs
from .memory import available_memory_bytes, forward_bytes, parameter_count
from .timing import measure_latency


def summarize(spec: Spec, height: int, width: int, target: Target | None = None, warmup: int = 3, repeats: int = 10,
              spec_source: str = "", runtime: Runtime = DEFAULT_RUNTIME) -> dict[str, Any]:
    """Everything ``python -m fadnet_nas.info`` reports about ``spec`` at ``height x width``, as a dict.

    ``target`` (from :func:`~fadnet_nas.cost.estimator.resolve_device`) adds the latency: predicted
    by its profile, or measured on its local device. Sizes that are not multiples of 64 are padded.
    """
    run_h, run_w = padded_size(height, width)
    params = parameter_count(spec)
    available = available_memory_bytes()
    model = None
    if (target is not None and not target.is_profile) or available is None or \
            forward_bytes(spec, run_h, run_w) <= available:
        model = build_model(spec)
        compute = count_macs(model, run_h, run_w)
    else:  # fvcore traces a real forward, which would not fit here: the same count from shapes alone
        compute = shape_macs(spec, run_h, run_w)
    result: dict[str, Any] = {
        "spec": spec.to_dict(),
        "spec_source": spec_source or spec.name,
        "content_hash": spec.content_hash,
        "correlation_range": spec.correlation_range,
        "provisioned_range": spec.provisioned_range,
        "parameters": params,
        "params_m": round(params / 1e6, 4),
        "input": [height, width],
        "run_input": [run_h, run_w],
        "gmacs": round(compute.gmacs, 4),
        "macs_by_operator": compute.by_operator,
        "mac_counter": compute.counter,
        "activations": compute.activations,
    }
    if target is not None and target.is_profile:
        profile = target.profile
        predicted = latency_estimator(target, runtime=runtime).estimate(spec, run_h, run_w).latency_ms
        result["latency"] = {
            "source": "predicted", "profile": profile.name, "profile_file": str(profile.path),
            "latency_ms": predicted, "median_ms": predicted, "height": run_h, "width": run_w,
            "calibration_points": len(profile.points),
            "loo_mape_percent": round(profile.loo_mape, 3) if profile.loo_errors else None,
            "loo_max_abs_percent": round(100 * max(map(abs, profile.loo_errors)), 3) if profile.loo_errors else None,
            "holdout_mape_percent": None if profile.holdout_mape is None else round(profile.holdout_mape, 3),
            "device": profile.description, **runtime.to_dict(),
        }
    elif target is not None:
        assert model is not None  # measured: the model was built above
        report = measure_latency(model, run_h, run_w, target.torch_device, warmup=warmup, repeats=repeats, runtime=runtime)
        result["latency"] = {**report.to_dict(), "source": "measured"}
    return result


def format_summary(info: dict[str, Any], spec_yaml: str) -> str:
    """The text ``info`` prints: the spec YAML, then parameters, compute, activations, latency."""
    lines = [spec_yaml.rstrip(), ""]
    lines.append(f"parameters   {info['params_m']:.2f} M ({info['parameters']:,})")
    breakdown = ", ".join(f"{k} {v / 1e9:.3f}" for k, v in sorted(info["macs_by_operator"].items(), key=lambda kv: -kv[1]))
    size = "x".join(map(str, info["run_input"]))
    padded = "" if info["run_input"] == info["input"] else f" (padded from {info['input'][0]}x{info['input'][1]})"
    lines.append(f"compute      {info['gmacs']:.2f} GMAC at {size}{padded} [{info['mac_counter']}; multiply-accumulates, G: {breakdown}]")
    if info["activations"] is not None:
        lines.append(f"activations  {info['activations'] / 1e6:.1f} M elements, "
                     f"{info['activations'] * 4 / 2**20:.0f} MiB at fp32 [fvcore: conv outputs]")
    if "latency" in info and info["latency"]["source"] == "predicted":
        lat = info["latency"]
        accuracy = [f"calibrated on {lat['calibration_points']} points"]
        if lat["loo_mape_percent"] is not None:
            accuracy.append(f"LOO error {lat['loo_mape_percent']:.1f} % mean, {lat['loo_max_abs_percent']:.1f} % max")
        if lat["holdout_mape_percent"] is not None:
            accuracy.append(f"held-out MAPE {lat['holdout_mape_percent']:.1f} %")
        lines.append(f"latency      {lat['latency_ms']:.1f} ms ({lat['backend']}/{lat['precision']}), "
                     f"predicted by profile '{lat['profile']}' "
                     f"({lat['profile_file']}; {', '.join(accuracy)})")
    elif "latency" in info:
        lat = info["latency"]
        lines.append(
            f"latency      {lat['median_ms']:.1f} ms median, measured on {lat['device']} with {lat['backend']}/{lat['precision']} "
            f"({lat['repeats']} runs after {lat['warmup']} warm-up; min {lat['min_ms']:.1f}, "
            f"p10 {lat['p10_ms']:.1f}, p90 {lat['p90_ms']:.1f}; {lat['threads']} threads)"
        )
    return "\n".join(lines)
