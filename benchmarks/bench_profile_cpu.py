"""How well a measured device profile predicts specs it was not calibrated on, on this CPU.

Builds a profile with ``profile_device`` (the code path of ``python -m fadnet_nas.profile``; by default
the kernel-level model of :mod:`fadnet_nas.cost.kernel_model` on its default calibration set) at each
``--sizes`` resolution, then measures ``--holdout`` other random (E, D) pairs in 1..``--max-ratio``
(median of ``--rounds`` interleaved rounds) and compares each with the profile's prediction.
Reports, per resolution: the profile's build time, the mean absolute and the worst held-out error,
and every spec's error; ``--json`` keeps them.

    python benchmarks/bench_profile_cpu.py [--sizes 384x768,576x960] [--holdout 20] [--threads 1] [--model roofline]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
from _report import write_json

import fadnet_nas
from fadnet_nas.cost.calibration import (
    DEFAULT_CALIBRATION,
    KERNEL_CALIBRATION,
    format_report,
    holdout_pairs,
    measure_points,
    parse_ratio_pairs,
    profile_device,
)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="384x768,576x960")
    p.add_argument("--model", choices=["kernel", "roofline"], default="kernel")
    p.add_argument("--calibration", default=None, help="E:D pairs (default: the model's own default set)")
    p.add_argument("--holdout", type=int, default=20)
    p.add_argument("--max-ratio", type=int, default=12, help="held-out E and D are drawn from 1..this")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds of held-out measurements (median)")
    p.add_argument("--output", default="/tmp/bench-cpu-profile-{size}.yaml")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads; 1 by default: on this shared 2-core VM, 2-thread timings of the same spec "
                        "moved by 30 %% within minutes (1-thread ones by 3 %%), more than any model's error")
    args = p.parse_args()
    torch.set_grad_enabled(False)
    torch.set_num_threads(args.threads)
    kernel = args.model == "kernel"
    calibration = parse_ratio_pairs(args.calibration or (KERNEL_CALIBRATION if kernel else DEFAULT_CALIBRATION))
    holdout = holdout_pairs(args.holdout, calibration, args.seed, max_ratio=args.max_ratio)
    results = {"model": args.model, "threads": args.threads, "torch": str(torch.__version__), "sizes": {}}
    summary = []
    for size in args.sizes.split(","):
        height, width = (int(v) for v in size.split("x"))
        start = time.perf_counter()
        profile = profile_device("bench-cpu", fadnet_nas.variant("fadnet-s"), calibration, [], height, width,
                                 torch.device("cpu"), args.warmup, args.repeats, created_by="benchmarks/bench_profile_cpu.py",
                                 progress=False, kernel_level=kernel)
        build_s = time.perf_counter() - start
        # the truth is measured in --rounds interleaved rounds, median over rounds: a burst of the VM's
        # neighbours that spans one spec's repeats is outvoted by the other rounds
        rounds = [measure_points(fadnet_nas.variant("fadnet-s"), holdout, height, width, torch.device("cpu"), args.warmup,
                                 args.repeats, progress=False, label="held-out") for _ in range(args.rounds)]
        rows = []
        for points in zip(*rounds):
            spec = points[0].spec
            measured = statistics.median(p.latency_ms for p in points)
            predicted = profile.predict_ms(spec, height, width)
            rows.append({"encoder_ratio": spec.encoder_ratio, "decoder_ratio": spec.decoder_ratio,
                         "measured_ms": measured, "rounds_ms": [p.latency_ms for p in points], "predicted_ms": predicted,
                         "error": predicted / measured - 1.0})
        profile.dump(args.output.format(size=size))
        print(format_report(profile))
        for r in rows:
            print(f"  held E={r['encoder_ratio']:<2} D={r['decoder_ratio']:<2} measured {r['measured_ms']:8.1f} ms  "
                  f"predicted {r['predicted_ms']:8.1f} ms ({100 * r['error']:+.1f} %)")
        errors = [abs(r["error"]) * 100 for r in rows]
        line = (f"{size}: profile built in {build_s:.0f} s on {len(calibration)} specs; {len(rows)} held-out specs: "
                f"mean absolute error {statistics.mean(errors):.1f} %, worst {max(errors):.1f} %")
        print(line, flush=True)
        summary.append(line)
        results["sizes"][size] = {"build_s": build_s, "calibration": calibration, "holdout": rows,
                                  "mae_percent": statistics.mean(errors), "worst_percent": max(errors)}
    print("\n" + "\n".join(summary))
    print(f"({args.model} model, {args.threads} thread(s), {args.repeats} repeats after {args.warmup} warm-up; held-out "
          f"truth: median of {args.rounds} interleaved rounds)")
    write_json(args.json, results)


if __name__ == "__main__":
    main()
