"""How fast the embedded synthetic data is generated, beside the training step it feeds.

For each size, in one process: the median time to generate one sample of the default
curriculum's last stage (``generate_sample``, main process, after a warm-up), and the median time
of one FADNet-T training step at that size with a batch of ``--batch-size`` (forward, loss,
backward, Adam step). Their ratio says how much of a step the data costs when it is generated in
the training process (``--workers 0``): a batch costs ``batch x sample ms``.

    python benchmarks/bench_synthetic.py [--sizes 64x128,128x256,384x768] [--json benchmarks/results/synthetic.json]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
from _report import cpu_description, write_json

import fadnet_nas
from fadnet_nas.data import generate_sample
from fadnet_nas.data.synthetic import synthetic_preset
from fadnet_nas.training.losses import fadnet_loss


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times)


def sample_ms(height: int, width: int, repeats: int) -> float:
    """Median time to generate one sample (a new index each time) of the default curriculum's last stage."""
    config = synthetic_preset("default", height, width)
    counter = iter(range(10**9))
    return median_ms(lambda: generate_sample(next(counter), config=config), repeats)


def step_ms(model: torch.nn.Module, optimizer: torch.optim.Optimizer, batch: int, height: int, width: int,
            repeats: int) -> float:
    """Median time of one training step (forward, loss, backward, Adam) at ``batch x height x width``."""
    left, right = torch.randn(2, batch, 3, height, width)
    gt = torch.rand(batch, 1, height, width) * 64
    valid = torch.ones_like(gt, dtype=torch.bool)

    def step() -> None:
        optimizer.zero_grad(set_to_none=True)
        initial, final = model(left, right)
        fadnet_loss(initial, final, gt, valid, (1.0,) * len(final), 192.0).backward()
        optimizer.step()

    return median_ms(step, repeats)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="64x128,128x256,384x768", help="HxW sizes, comma-separated")
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = p.parse_args()
    torch.manual_seed(0)
    model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t")).train()
    optimizer = torch.optim.Adam(model.parameters(), 1e-4)
    results = {"cpu": cpu_description(), "threads": torch.get_num_threads(), "batch_size": args.batch_size,
               "repeats": args.repeats, "sizes": {}}
    print(f"{cpu_description()}, {torch.get_num_threads()} threads; FADNet-T training step at batch {args.batch_size}")
    print(f"{'size':>9} {'sample ms':>9} {'step ms':>8} {'batch/step':>10}")
    for size in args.sizes.split(","):
        height, width = (int(v) for v in size.split("x"))
        sample = sample_ms(height, width, args.repeats)
        step = step_ms(model, optimizer, args.batch_size, height, width, args.repeats)
        share = args.batch_size * sample / step
        results["sizes"][size] = {"sample_ms": sample, "step_ms": step, "batch_over_step": share}
        print(f"{size:>9} {sample:9.1f} {step:8.1f} {share:10.2f}", flush=True)
    write_json(args.json, results)


if __name__ == "__main__":
    main()
