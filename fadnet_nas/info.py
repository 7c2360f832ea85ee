"""``python -m fadnet_nas.info``: what a spec costs — parameters, MACs, activations, latency.

Examples::

    python -m fadnet_nas.info --spec spaces/fadnet-s.yaml
    python -m fadnet_nas.info --spec fadnet-t --height 384 --width 768 --latency --json
    python -m fadnet_nas.info --spec fadnet-s --device agx --latency     # predicted by a device profile

``--device`` is a local torch device (latency is measured) or a device profile: a built-in name
(rtx2070, p40, t4, v100, tx2, agx) or a profile file (latency is predicted by the profile's
model, see :mod:`fadnet_nas.cost.profiles`).
"""

from __future__ import annotations

from typing import Any, Sequence

import torch

from . import cli
from .cost import count_macs, latency_estimator, measure_latency, resolve_device
from .errors import EXIT_OK, UsageError
from .model import build_model
from .spec import check_size, dumps_spec, padded_size, resolve_spec


def build_parser():  # noqa: ANN201
    p = cli.parser("python -m fadnet_nas.info", __doc__.split("\n\n")[0])
    cli.add_common_arguments(p, spec=True, size=(576, 960), size_help="other sizes than multiples of 64 are padded",
                             device="auto", profiles=True, device_help="where latency is measured or predicted",
                             json_output=True)
    p.add_argument("--latency", action="store_true",
                   help="also give the eval-mode latency on --device (measured on a torch device, predicted by a profile)")
    p.add_argument("--warmup", type=int, default=3, help="untimed forwards before timing")
    p.add_argument("--repeats", type=int, default=10, help="timed forwards; the median is reported")
    return p


def describe(spec_arg: str, height: int, width: int, device: str = "auto", latency: bool = False,
             warmup: int = 3, repeats: int = 10) -> dict[str, Any]:
    """Everything ``info`` prints, as a dict (the ``--json`` output)."""
    spec = resolve_spec(spec_arg)
    check_size(height, width)
    run_h, run_w = padded_size(height, width)
    target = resolve_device(device) if latency else None
    model = build_model(spec)
    params = sum(p.numel() for p in model.parameters())
    compute = count_macs(model, run_h, run_w)
    result: dict[str, Any] = {
        "spec": spec.to_dict(),
        "spec_source": spec_arg,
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
        predicted = latency_estimator(target).estimate(spec, run_h, run_w).latency_ms
        result["latency"] = {
            "source": "predicted", "profile": profile.name, "profile_file": str(profile.path),
            "latency_ms": predicted, "median_ms": predicted, "height": run_h, "width": run_w,
            "calibration_points": len(profile.points),
            "loo_mape_percent": round(profile.loo_mape, 3) if profile.loo_errors else None,
            "loo_max_abs_percent": round(100 * max(map(abs, profile.loo_errors)), 3) if profile.loo_errors else None,
            "holdout_mape_percent": None if profile.holdout_mape is None else round(profile.holdout_mape, 3),
            "device": profile.description,
        }
    elif target is not None:
        report = measure_latency(model, run_h, run_w, target.torch_device, warmup=warmup, repeats=repeats)
        result["latency"] = {**report.to_dict(), "source": "measured"}
    return result


def format_text(info: dict[str, Any], spec_yaml: str) -> str:
    lines = [spec_yaml.rstrip(), ""]
    lines.append(f"parameters   {info['params_m']:.2f} M ({info['parameters']:,})")
    breakdown = ", ".join(f"{k} {v / 1e9:.3f}" for k, v in sorted(info["macs_by_operator"].items(), key=lambda kv: -kv[1]))
    size = "x".join(map(str, info["run_input"]))
    padded = "" if info["run_input"] == info["input"] else f" (padded from {info['input'][0]}x{info['input'][1]})"
    lines.append(f"compute      {info['gmacs']:.2f} GMAC at {size}{padded} [{info['mac_counter']}; multiply-accumulates, G: {breakdown}]")
    if info["activations"] is not None:
        lines.append(f"activations  {info['activations'] / 1e6:.1f} M elements, {info['activations'] * 4 / 2**20:.0f} MiB at fp32 [fvcore: conv outputs]")
    if "latency" in info and info["latency"]["source"] == "predicted":
        lat = info["latency"]
        accuracy = [f"calibrated on {lat['calibration_points']} points"]
        if lat["loo_mape_percent"] is not None:
            accuracy.append(f"LOO error {lat['loo_mape_percent']:.1f} % mean, {lat['loo_max_abs_percent']:.1f} % max")
        if lat["holdout_mape_percent"] is not None:
            accuracy.append(f"held-out MAPE {lat['holdout_mape_percent']:.1f} %")
        lines.append(f"latency      {lat['latency_ms']:.1f} ms, predicted by profile '{lat['profile']}' "
                     f"({lat['profile_file']}; {', '.join(accuracy)})")
    elif "latency" in info:
        lat = info["latency"]
        lines.append(
            f"latency      {lat['median_ms']:.1f} ms median, measured on {lat['device']} "
            f"({lat['repeats']} runs after {lat['warmup']} warm-up; min {lat['min_ms']:.1f}, "
            f"p10 {lat['p10_ms']:.1f}, p90 {lat['p90_ms']:.1f}; {lat['threads']} threads)"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.repeats < 1 or args.warmup < 0:
        raise UsageError("--repeats must be >= 1 and --warmup >= 0")
    torch.set_grad_enabled(False)
    info = describe(args.spec, args.height, args.width, args.device, args.latency, args.warmup, args.repeats)
    report = cli.Reporter(args.json)
    if args.json:
        report.result(info)
    else:
        report.say(format_text(info, dumps_spec(resolve_spec(args.spec))))
    return EXIT_OK


console = cli.console(main)

if __name__ == "__main__":
    console()
