"""How well a measured device profile predicts specs it was not fitted on, on this CPU.

Calibrates the per-layer latency model (:mod:`fadnet_nas.cost.profiles`) on a few ratio pairs of
FADNet-S measured here, then measures at least 20 other random (E, D) pairs and compares
each with the profile's prediction: the MAPE and every spec's error. A reduced resolution
keeps it to a few minutes on a 2-core machine; the profile is written to ``--output``.

    python benchmarks/bench_profile_cpu.py [--height 192 --width 320] [--holdout 20] [--repeats 5] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

import fadnet_nas
from fadnet_nas.cost.calibration import format_report, holdout_pairs, parse_ratio_pairs, profile_device


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--height", type=int, default=192)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--calibration", default="1:1,4:4,16:16,2:12,12:2")
    p.add_argument("--holdout", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--output", default="/tmp/bench-cpu-profile.yaml")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads; 1 by default: on a shared machine, more threads than free cores "
                        "stall every parallel region and the timings say more about the neighbours than the model")
    args = p.parse_args()
    torch.set_grad_enabled(False)
    torch.set_num_threads(args.threads)
    calibration = parse_ratio_pairs(args.calibration)
    holdout = holdout_pairs(args.holdout, calibration, args.seed)
    start = time.perf_counter()
    profile = profile_device("bench-cpu", fadnet_nas.variant("fadnet-s"), calibration, holdout, args.height,
                             args.width, torch.device("cpu"), args.warmup, args.repeats,
                             created_by="benchmarks/bench_profile_cpu.py")
    profile.dump(args.output)
    print(format_report(profile))
    errors = [abs(r["error"]) * 100 for r in profile.holdout]
    print(f"\n{len(calibration)} calibration specs, {len(holdout)} held-out specs at {args.height}x{args.width}, "
          f"{args.repeats} repeats after {args.warmup} warm-up, {torch.get_num_threads()} threads; "
          f"{time.perf_counter() - start:.0f} s")
    print(f"held-out MAPE {statistics.mean(errors):.1f} %, median abs error {statistics.median(errors):.1f} %, "
          f"max {max(errors):.1f} %; profile written to {args.output}")


if __name__ == "__main__":
    main()
