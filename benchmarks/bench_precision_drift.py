"""Validation EPE of trained models under every backend and precision: what bf16 costs in accuracy.

For each variant: train it in fp32 (the four-round schedule scaled to ``--steps``, in memory, on
``--data``), or load ``--weights``, then score the same validation pairs with every runtime of
:mod:`fadnet_nas.deploy.runtime` and report each EPE and its drift from eager fp32. Trained models
are kept in ``--cache`` (a stopped benchmark resumes; delete the folder to retrain).

    python benchmarks/bench_precision_drift.py [--variants fadnet-t,fadnet-s] [--steps 600] \
        [--json benchmarks/results/precision_drift.json]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from _report import write_json

import fadnet_nas
from fadnet_nas.deploy import Runtime, prepare
from fadnet_nas.evaluation import constant_guess, evaluate
from fadnet_nas.search.proxy import ProxyConfig, proxy_datasets, proxy_model

RUNTIMES = ("eager/fp32", "compiled/fp32", "onnxruntime/fp32", "eager/bf16", "compiled/bf16")


def trained(name: str, config: ProxyConfig, train, cache: Path) -> torch.nn.Module:
    """``name`` trained as the search's proxy trains (in memory), or loaded from ``cache``."""
    spec = fadnet_nas.variant(name)
    model = fadnet_nas.build_model(spec)
    path = cache / f"{name}-{config.data}-{config.steps}.pth"
    if path.is_file():
        fadnet_nas.load_checkpoint(model, path)
        return model.eval()
    start = time.perf_counter()
    model = proxy_model(spec, config, train, progress=True)
    print(f"{name}: trained {config.steps} steps in {time.perf_counter() - start:.0f} s", flush=True)
    cache.mkdir(parents=True, exist_ok=True)
    torch.save({"state_dict": model.state_dict(), "spec": spec.to_dict()}, path)
    return model


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--variants", default="fadnet-t,fadnet-s")
    p.add_argument("--weights", default=None, help="score this checkpoint (of the single --variants spec) instead of training")
    p.add_argument("--data", default="synthetic-sanity")
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--train-samples", type=int, default=4096)
    p.add_argument("--val-samples", type=int, default=32)
    p.add_argument("--cache", type=Path, default=Path("runs/bench_precision_drift"))
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()

    config = ProxyConfig(steps=args.steps, crop=(args.height, args.width), batch_size=args.batch_size,
                         train_samples=args.train_samples, val_samples=args.val_samples, data=args.data)
    train, val = proxy_datasets(config)
    constant = constant_guess(val, args.data, 192.0, args.val_samples).epe
    print(f"validation: {args.val_samples} pairs of {args.data} at {args.height}x{args.width}; a constant guess scores "
          f"EPE {constant:.3f}", flush=True)
    results = {"data": args.data, "steps": args.steps, "val_samples": args.val_samples, "constant_epe": constant,
               "variants": {}}
    for name in args.variants.split(","):
        if args.weights:
            model = fadnet_nas.build_model(fadnet_nas.variant(name))
            fadnet_nas.load_checkpoint(model, args.weights)
            model.eval()
        else:
            model = trained(name, config, train, args.cache)
        rows = {}
        for label in RUNTIMES:
            runner = prepare(model, Runtime(*label.split("/")))
            result = evaluate(runner, val, args.data, "cpu", 192.0, max_samples=args.val_samples, progress=False)
            rows[label] = {"epe": float(result.all.epe), "d1_all": float(result.all.d1_all)}
        base = rows["eager/fp32"]["epe"]
        for label, row in rows.items():
            row["epe_drift"] = row["epe"] - base
            print(f"{name:9} {label:17} EPE {row['epe']:.4f} (drift {row['epe_drift']:+.4f}, "
                  f"{100 * row['epe_drift'] / base:+.2f} %)", flush=True)
        results["variants"][name] = rows
    write_json(args.json, results)


if __name__ == "__main__":
    main()
