"""Seconds per training step of FADNet-T and of the main job's supernet, for one or more source trees.

A step here is everything the trainer does between two optimizer updates: the batch (generated on
the fly), forward, loss, backward, the optimizer, the weights' moving average. Each workload runs
in a fresh process per source tree (``--tree``, default this checkout), the trees alternating in
rotating order for ``--rounds`` rounds, so that the machine's drift falls on all alike; each
process times ``--steps`` steps after ``--warmup`` untimed ones, of the synthetic schedule's first
round (``--round``: another), on the same data and seed, with the process settings the tree's commands start with
(``fadnet_nas.cli.runner.prepare_process``, where it has it). Reports the median per tree, its ratio
to the first tree, and the share of the CPU's fp32 peak that the step's FLOPs (fvcore, forward x 3) reach.

    git worktree add /tmp/before 2b27034
    python benchmarks/bench_train_step.py --tree /tmp/before --tree . [--workloads train,sandwich]
    python benchmarks/bench_train_step.py --tree '.@{"channels_last": false}' --tree .   # one tree, two settings

A tree may carry TrainConfig fields of its own after an ``@``, as JSON (merged over ``--options``), and
``"threads"``, its process's intra-op threads instead of ``--threads``:

    python benchmarks/bench_train_step.py --tree . --tree '.@{"threads": 1, "workers": 1}' --workloads train

and ``"env"``, environment variables of its process (the OpenMP runtime's, which are read when torch loads):

    python benchmarks/bench_train_step.py --tree . --tree '.@{"env": {"OMP_WAIT_POLICY": "PASSIVE"}}' --workloads train

Only a quiet machine gives ratios worth reporting: on two cores shared with other work, OpenMP's
barriers make a two-thread step up to 6x slower, far more than the work it has lost.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
WORKLOADS = ("train", "sandwich")


def _child(workload: str, steps: int, warmup: int, threads: int, options: str, round_number: int = 1) -> dict:
    """Run in the timed process: build the workload's trainer from the imported tree and time its steps."""
    import torch

    extra = json.loads(options) if options else {}
    torch.set_num_threads(int(extra.pop("threads", threads)))  # a tree's own thread count, else --threads
    import fadnet_nas
    try:  # the process settings every command starts with (oneDNN's primitive cache), where the tree has them
        from fadnet_nas.cli.runner import prepare_process
    except ImportError:
        pass
    else:
        prepare_process()
    from fadnet_nas.data import SyntheticStereo
    from fadnet_nas.data.synthetic import synthetic_stages
    from fadnet_nas.training import TrainConfig, Trainer, load_schedule

    known = set(TrainConfig.__dataclass_fields__)
    extra = {k: v for k, v in extra.items() if k in known}  # an older tree may not have a newer option
    stages = synthetic_stages("default", 128, 256)
    train = SyntheticStereo(1000, "train", seed=0, stages=stages)
    if workload == "train":
        spec = fadnet_nas.variant("fadnet-t")
        config = TrainConfig(spec=spec, schedule=load_schedule("synthetic"), out_dir=None, batch_size=4, crop_size=(128, 256),
                             seed=0, progress=False, report=False, curve_every=0, **extra)
        trainer = Trainer(config, train, None)
    else:
        from fadnet_nas.cost import resolve_device
        from fadnet_nas.search.accuracy import supernet_pairs
        from fadnet_nas.spec import load_space
        from fadnet_nas.spec.space import resolve_space_path
        from fadnet_nas.supernet.slicing import Supernet
        from fadnet_nas.supernet.store import SupernetSettings
        from fadnet_nas.supernet.training import SupernetTrainer

        base = fadnet_nas.variant("fadnet++")
        pairs = tuple(supernet_pairs(load_space(resolve_space_path("ratio-pairs")), base, resolve_device("agx"), 66.0, 576, 960))
        settings = SupernetSettings(base, pairs)
        spec = Supernet(settings.base, settings.pairs).spec
        config = TrainConfig(spec=spec, schedule=settings.resolved_schedule(), out_dir=None, batch_size=settings.batch_size,
                             crop_size=settings.crop, seed=settings.seed, progress=False, report=False, curve_every=0, **extra)
        trainer = SupernetTrainer(config, train, None, settings.base, list(settings.pairs), settings.sandwich)
    trainer.position.round = round_number - 1  # that round's batches (its curriculum stage) and loss weights
    starts: list[float] = []
    step_function = trainer._train_step

    class Enough(Exception):
        pass

    def timed_step(batch, weights):
        starts.append(time.perf_counter())
        if len(starts) > warmup + steps:
            raise Enough
        return step_function(batch, weights)

    trainer._train_step = timed_step
    try:
        trainer.run()
    except Enough:
        pass
    times = [b - a for a, b in zip(starts[warmup:], starts[warmup + 1:])]
    return {"times_s": times, "spec": spec.name, "flops_per_step": _step_flops(spec) if workload == "train" else None}


def _step_flops(spec) -> float:
    """FLOPs of one FADNet-T step at 128x256, batch 4: forward MACs x 2 (multiply and add) x 3 (forward, two backward)."""
    import fadnet_nas
    from fadnet_nas.cost import count_macs

    report = count_macs(fadnet_nas.build_model(spec).eval(), 128, 256)
    return 3 * 2 * report.gmacs * 1e9 * 4


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tree", action="append", default=None, help="a source tree to time (repeatable; default: this checkout)")
    p.add_argument("--workloads", default=",".join(WORKLOADS), help=f"comma-separated, of {', '.join(WORKLOADS)}")
    p.add_argument("--steps", type=int, default=20, help="timed steps per process")
    p.add_argument("--warmup", type=int, default=3, help="untimed steps first (compilation, allocator)")
    p.add_argument("--rounds", type=int, default=3, help="processes per tree and workload, alternating")
    p.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--round", type=int, default=1, help="the schedule's round whose steps are timed (its data and loss)")
    p.add_argument("--options", default="", help="JSON of TrainConfig fields for every tree that has them")
    p.add_argument("--peak-gflops", type=float, default=None, help="the CPU's fp32 peak, for the share column")
    p.add_argument("--results", default="benchmarks/results/train_step.json")
    p.add_argument("--child", nargs=6, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        workload, steps, warmup, threads, options, round_number = args.child
        print(json.dumps(_child(workload, int(steps), int(warmup), int(threads), options, int(round_number))))
        return
    sys.path.insert(0, str(HERE))
    from _report import cpu_description, write_json

    trees = args.tree or [str(HERE.parent)]
    results: dict = {"cpu": cpu_description(), "threads": args.threads, "steps": args.steps, "round": args.round,
                     "options": args.options, "trees": trees,
                     "workloads": {}}
    for workload in args.workloads.split(","):
        times: dict[str, list[float]] = {t: [] for t in trees}
        flops = None
        for round_index in range(args.rounds):
            order = trees[round_index % len(trees):] + trees[:round_index % len(trees)]
            for tree in order:
                folder, _, own = tree.partition("@")
                folder = str(Path(folder).resolve())
                fields = {**json.loads(args.options or "{}"), **json.loads(own or "{}")}
                variables = {key: str(value) for key, value in fields.pop("env", {}).items()}
                options = json.dumps(fields)
                env = {**os.environ, **variables, "PYTHONPATH": folder + os.pathsep + os.environ.get("PYTHONPATH", "")}
                out = subprocess.run([sys.executable, __file__, "--child", workload, str(args.steps), str(args.warmup),
                                      str(args.threads), options, str(args.round)], env=env, cwd=folder, capture_output=True, text=True)
                if out.returncode:
                    raise SystemExit(f"{tree}: {workload} failed:\n{out.stderr[-2000:]}")
                child = json.loads(out.stdout.strip().splitlines()[-1])
                times[tree] += child["times_s"]
                flops = child["flops_per_step"] or flops
                print(f"{workload} round {round_index + 1} {tree}: median {statistics.median(child['times_s']):.3f} s", flush=True)
        baseline = statistics.median(times[trees[0]])
        rows = {}
        for tree in trees:
            median = statistics.median(times[tree])
            row = {"median_s": median, "speedup": baseline / median, "times_s": times[tree]}
            if flops:
                row["gflops"] = flops / median / 1e9
                if args.peak_gflops:
                    row["peak_share"] = row["gflops"] / args.peak_gflops
            rows[tree] = row
            share = f", {row['gflops']:.1f} GFLOP/s" if flops else ""
            print(f"{workload:>9} {tree}: {median:.3f} s a step, {baseline / median:.2f}x the first tree{share}")
        results["workloads"][workload] = rows
    write_json(Path(args.results), results)


if __name__ == "__main__":
    main()
