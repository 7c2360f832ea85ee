"""Speed of one supernet training step (the sandwich rule) under each precision and optimizer kernel.

Builds the default search's supernet (the 21 pairs within 66 ms on AGX, FADNet++ base, widths up
to E6/D6) and times its training step, the same steps on the same batches, at 128x256, batch 4,
in one process: one trainer per variant, the variants alternating in a rotating order, so that the
machine's drift falls on all of them alike. Reports the median seconds per step and the ratio to the
first variant (fp32 autocast off, Adam with ``foreach``, the trainer's default).

Variants: ``fp32`` / ``bf16`` (CPU autocast, :attr:`SupernetSettings.amp`), each with Adam's
``foreach`` or ``fused`` kernel.

    python benchmarks/bench_supernet_step.py [--steps 12] [--variants fp32-foreach,bf16-foreach,fp32-fused]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import torch
from _report import cpu_description, write_json

import fadnet_nas
from fadnet_nas.cost import resolve_device
from fadnet_nas.search.accuracy import supernet_pairs
from fadnet_nas.spec import load_space
from fadnet_nas.spec.space import resolve_space_path
from fadnet_nas.supernet.slicing import Supernet
from fadnet_nas.supernet.store import SupernetSettings, datasets
from fadnet_nas.supernet.training import SupernetTrainer
from fadnet_nas.training import TrainConfig

VARIANTS = ("fp32-foreach", "bf16-foreach", "fp32-fused", "bf16-fused")


def trainer_for(settings: SupernetSettings, variant: str, train) -> SupernetTrainer:
    precision, kernel = variant.split("-")
    config = TrainConfig(spec=Supernet(settings.base, settings.pairs).spec, schedule=settings.resolved_schedule(),
                         out_dir=None, batch_size=settings.batch_size, crop_size=settings.crop, device="cpu",
                         seed=settings.seed, progress=False, report=False, amp=precision == "bf16")
    trainer = SupernetTrainer(config, train, None, settings.base, list(settings.pairs), settings.sandwich)
    if kernel == "fused":
        old = trainer.optimizer
        trainer.optimizer = torch.optim.Adam(trainer.network.parameters(), lr=old.param_groups[0]["lr"],
                                             betas=old.param_groups[0]["betas"], amsgrad=old.param_groups[0]["amsgrad"],
                                             fused=True)
    return trainer


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=12, help="timed steps per variant (after 2 untimed)")
    p.add_argument("--variants", default=",".join(VARIANTS[:3]), help=f"comma-separated, of {', '.join(VARIANTS)}")
    p.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--results", default="benchmarks/results/supernet_step.json")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    variants = args.variants.split(",")
    base = fadnet_nas.variant("fadnet++")
    space = load_space(resolve_space_path("ratio-pairs"))
    pairs = tuple(supernet_pairs(space, base, resolve_device("agx"), 66.0, 576, 960))
    settings = SupernetSettings(base, pairs)
    train, _ = datasets(settings)
    trainers = {v: trainer_for(settings, v, train) for v in variants}
    first = next(iter(trainers.values()))
    loader = iter(first._loader(0, 0, args.steps + 2, 0))
    batches = [next(loader) for _ in range(args.steps + 2)]
    weights = first.config.schedule.rounds[0].weights
    times: dict[str, list[float]] = {v: [] for v in variants}
    for step, batch in enumerate(batches):
        order = variants[step % len(variants):] + variants[:step % len(variants)]
        for v in order:
            trainer = trainers[v]
            trainer.position.step = step  # the same subnets for every variant
            started = time.perf_counter()
            trainer._train_step(batch, weights)
            if step >= 2:
                times[v].append(time.perf_counter() - started)
    baseline = statistics.median(times[variants[0]])
    rows = {}
    print(f"{len(pairs)} pairs, 128x256, batch 4, {args.threads} threads, {cpu_description()}; median of {args.steps} steps")
    for v in variants:
        median = statistics.median(times[v])
        rows[v] = {"median_s": median, "ratio": median / baseline, "times_s": times[v]}
        print(f"{v:>14}: {median:.3f} s a step, {median / baseline:.2f}x {variants[0]}")
    write_json(Path(args.results), {"cpu": cpu_description(), "threads": args.threads, "pairs": [list(q) for q in pairs],
                                 "steps": args.steps, "variants": rows})


if __name__ == "__main__":
    main()
