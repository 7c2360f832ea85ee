"""Inference speed of the published variants: the released FADNet++ code and every backend x precision.

For each variant, in one process and timed alternately in a rotating order (median of
``--repeats`` after ``--warmup``), batch 1, ``torch.inference_mode``, at 576x960 by default:

- ``released``: the released model definition (``networks/FADNet.py`` of a checkout of
  https://github.com/HKBU-HPML/FADNet-PP, given with ``--released``; nothing of it is copied
  into this project), with random weights that are then loaded into ours, so that every output
  can be compared with the released one;
- ``eager``, ``compiled`` and ``onnxruntime`` in fp32, ``eager`` and ``compiled`` in bf16
  (:mod:`fadnet_nas.deploy.runtime`).

Reported: median ms, speed-up over the released code, GMAC/s (fvcore MACs / time), that as a
fraction of this run's fp32 and bf16 matmul peaks (2048^3 GEMMs timed here, bf16's where a bf16 runtime is
timed; a MAC is 2 FLOPs),
and each output's largest difference from the released output relative to its largest magnitude.
The glibc allocator setting of the backends (:func:`fadnet_nas.deploy.tune_cpu_allocator`) is made
before anything is timed, so the released code runs with it too.

    git clone https://github.com/HKBU-HPML/FADNet-PP /tmp/FADNet-PP
    python benchmarks/bench_inference.py --released /tmp/FADNet-PP [--variants fadnet-t,fadnet-s] \
        [--backends eager/fp32,compiled/fp32] [--json benchmarks/results/inference.json]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import types
import warnings
from pathlib import Path

import torch
from _report import cpu_description, write_json

import fadnet_nas
from fadnet_nas.cost.macs import fvcore_macs
from fadnet_nas.deploy import Runtime, prepare, tune_cpu_allocator

RUNTIMES = ("eager/fp32", "compiled/fp32", "onnxruntime/fp32", "eager/bf16", "compiled/bf16")


def load_released(folder: Path):
    """The released ``FADNet`` class, imported without its package ``__init__`` (which needs CUDA extensions)."""
    if not (folder / "networks" / "FADNet.py").is_file():
        raise SystemExit(f"--released {folder}: no networks/FADNet.py there (a checkout of HKBU-HPML/FADNet-PP)")
    for name in ("torchvision", "torchvision.utils"):  # imported for save_image only, never called here
        module = types.ModuleType(name)
        module.save_image = None
        module.utils = module
        sys.modules.setdefault(name, module)
    package = types.ModuleType("networks")
    package.__path__ = [str(folder / "networks")]
    sys.modules["networks"] = package
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from networks.FADNet import FADNet  # type: ignore[import-not-found]
    return FADNet


def matmul_peak_flops(dtype: torch.dtype, n: int = 2048, repeats: int = 10, budget_s: float = 10.0) -> float:
    """FLOP/s of an n^3 GEMM in ``dtype``: the median of ``repeats`` after 3 warm-ups, fewer of each once ``budget_s``
    is spent (a CPU without bf16 arithmetic runs bf16 GEMMs on one thread at a few GFLOP/s: 30 s or more each)."""
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    started = time.perf_counter()
    for _ in range(3):
        a @ b
        if time.perf_counter() - started > budget_s / 2:
            break
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        a @ b
        times.append(time.perf_counter() - start)
        if time.perf_counter() - started > budget_s:
            break
    return 2 * n**3 / statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--released", type=Path, default=None, help="a checkout of HKBU-HPML/FADNet-PP (omit: no released column)")
    p.add_argument("--variants", default="fadnet-t,fadnet-s,fadnet-m,fadnet++")
    p.add_argument("--backends", default=",".join(RUNTIMES), help="backend/precision pairs to time")
    p.add_argument("--height", type=int, default=576)
    p.add_argument("--width", type=int, default=960)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = p.parse_args()

    warnings.filterwarnings("ignore")  # the released code's deprecation notes
    tune_cpu_allocator()
    torch.manual_seed(0)
    released_cls = load_released(args.released) if args.released else None
    runtimes = [Runtime(*label.split("/")) for label in args.backends.split(",")]
    # the bf16 peak only where a bf16 runtime is timed (without bf16 arithmetic it takes a minute to measure)
    peaks = {"fp32": matmul_peak_flops(torch.float32)}
    if any(runtime.precision == "bf16" for runtime in runtimes):
        peaks["bf16"] = matmul_peak_flops(torch.bfloat16)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {cpu_description()}; matmul 2048^3: "
          + ", ".join(f"{k} {v / 1e9:.0f} GFLOP/s" for k, v in peaks.items()), flush=True)
    results = {"torch": torch.__version__, "threads": torch.get_num_threads(), "cpu": cpu_description(),
               "height": args.height, "width": args.width, "repeats": args.repeats,
               "peak_gflops": {k: v / 1e9 for k, v in peaks.items()}, "variants": {}}
    print(f"{'variant':9} {'runtime':17} {'ms':>8} {'vs released':>11} {'GMAC/s':>7} {'%fp32pk':>7} {'%bf16pk':>7} "
          f"{'max|diff|':>9}", flush=True)
    for name in args.variants.split(","):
        spec = fadnet_nas.variant(name)
        ours = fadnet_nas.build_model(spec).eval()
        released = None
        if released_cls is not None:
            released = released_cls(encoder_ratio=spec.encoder_ratio, decoder_ratio=spec.decoder_ratio).eval()
            ours.load_state_dict(released.state_dict())
        macs = fvcore_macs(ours, args.height, args.width).macs
        left, right = torch.randn(1, 3, args.height, args.width), torch.randn(1, 3, args.height, args.width)
        both = torch.cat((left, right), 1)
        runners = {"released": (lambda m=released, x=both: m(x)[1]) if released is not None else None}
        for runtime in runtimes:
            runner = prepare(ours, runtime)
            runners[runtime.label] = (lambda r=runner, a=left, b=right: r(a, b))
        runners = {k: v for k, v in runners.items() if v is not None}
        times: dict[str, list[float]] = {k: [] for k in runners}
        outputs: dict[str, torch.Tensor] = {}
        with torch.inference_mode():
            for label, run in runners.items():  # first calls compile / export: not timed
                outputs[label] = run()
            labels = list(runners)
            for i in range(args.warmup + args.repeats):
                shift = i % len(labels)  # a rotating order: no runtime always follows the same one
                for label in labels[shift:] + labels[:shift]:
                    run = runners[label]
                    start = time.perf_counter()
                    run()
                    if i >= args.warmup:
                        times[label].append((time.perf_counter() - start) * 1e3)
        reference = outputs.get("released", outputs[next(iter(outputs))])
        scale = max(reference.abs().max().item(), 1e-12)
        rows = {}
        base_ms = statistics.median(times["released"]) if "released" in times else None
        for label, values in times.items():
            ms = statistics.median(values)
            gmacs = macs / 1e9 / (ms / 1e3)
            row = {"median_ms": ms, "times_ms": values, "gmacs_per_s": gmacs,
                   "fraction_fp32_peak": 2 * gmacs * 1e9 / peaks["fp32"],
                   "fraction_bf16_peak": 2 * gmacs * 1e9 / peaks["bf16"] if "bf16" in peaks else None,
                   "max_rel_diff": (outputs[label] - reference).abs().max().item() / scale,
                   "speedup_vs_released": base_ms / ms if base_ms else None}
            rows[label] = row
            speedup = f"{row['speedup_vs_released']:10.2f}x" if base_ms else f"{'-':>11}"
            bf16_share = f"{100 * row['fraction_bf16_peak']:6.1f}%" if "bf16" in peaks else f"{'-':>7}"
            print(f"{name:9} {label:17} {ms:8.1f} {speedup} {gmacs:7.1f} {100 * row['fraction_fp32_peak']:6.1f}% "
                  f"{bf16_share} {row['max_rel_diff']:9.1e}", flush=True)
        results["variants"][name] = {"gmacs": macs / 1e9, "runtimes": rows}
        del runners, outputs
    print("max|diff|: largest difference from the released output (or the first runtime's), relative to its largest "
          "magnitude; bf16 differences are on random weights (see benchmarks/README.md for the EPE drift of trained ones).")
    write_json(args.json, results)


if __name__ == "__main__":
    main()
