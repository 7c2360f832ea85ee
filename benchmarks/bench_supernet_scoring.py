"""Speed of the search's scoring: every covered pair of a trained supernet scored at each batch size.

What the main job does after training its supernet: for each candidate, slice the subnet, recalibrate its BN and
validate it on the scoring pairs (128 by default). This scores every pair the supernet covers once per batch size
(``SupernetScorer.batch_size``: pairs per forward pass), the batch sizes alternating in rounds so that the machine's
drift falls on all of them alike, and reports the median seconds per candidate, the ratio to the first batch size
and the largest difference between their scores (which should be float32 summation noise).

    python benchmarks/bench_supernet_scoring.py studies/supernets/<hash> [--batches 1,8] [--samples 128] [--rounds 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import torch
from _report import cpu_description, write_json

from fadnet_nas.supernet.store import open_trained


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("supernet", help="a trained supernet's folder (studies/supernets/<hash>)")
    p.add_argument("--batches", default="1,8", help="comma-separated batch sizes; the first is the baseline")
    p.add_argument("--samples", type=int, default=128, help="scoring pairs (the search's --supernet-score-samples)")
    p.add_argument("--rounds", type=int, default=2, help="times each batch size scores every pair")
    p.add_argument("--json", type=Path, default=None, help="write the results here")
    args = p.parse_args()
    sizes = [int(b) for b in args.batches.split(",")]
    trained = open_trained(args.supernet)
    base = trained.scorer(val_samples=args.samples)
    for i in range(args.samples):  # make every pair before timing (the search makes them once, for its first candidate)
        base.val_data[i]
    pairs = list(trained.settings.pairs)
    seconds: dict[int, list[float]] = {b: [] for b in sizes}
    scores: dict[int, dict[str, float]] = {b: {} for b in sizes}
    for r in range(args.rounds):
        for b in sizes[r % len(sizes):] + sizes[: r % len(sizes)]:
            scorer = dataclasses.replace(base, batch_size=b, cache={})
            for e, d in pairs:
                start = time.perf_counter()
                scores[b][f"E{e}/D{d}"] = scorer.score_ratios(e, d)
                seconds[b].append(time.perf_counter() - start)
    first = sizes[0]
    medians = {b: statistics.median(v) for b, v in seconds.items()}
    results = {"cpu": cpu_description(), "threads": torch.get_num_threads(), "supernet": trained.content_hash,
               "pairs": len(pairs), "samples": args.samples, "rounds": args.rounds,
               "seconds_per_candidate": medians, "speedup": {b: medians[first] / m for b, m in medians.items()},
               "max_score_difference": {b: max(abs(scores[b][k] - scores[first][k]) for k in scores[first]) for b in sizes},
               "scores": scores}
    print(f"{len(pairs)} candidates x {args.samples} pairs, {args.rounds} rounds, {torch.get_num_threads()} threads, "
          f"{cpu_description()}")
    for b in sizes:
        print(f"batch {b:3d}: {medians[b]:.2f} s a candidate (median), {medians[first] / medians[b]:.2f}x, "
              f"largest score difference {results['max_score_difference'][b]:.2e} px")
    write_json(args.json, results)


if __name__ == "__main__":
    main()
