"""`make train` over several seeds: what the default (or another schedule) learns, with the seeds' spread.

Each experiment is a ``python -m fadnet_nas.train`` command (the one ``make train`` runs, FADNet-T on
the embedded synthetic data) with a seed and optional extra arguments; its run folders are kept under
``--runs`` and reused, so a stopped benchmark resumes (an unfinished run is resumed with
``--resume``). The table gives, per experiment, the median over seeds and the range of: the final
validation EPE over the constant guess on the run's 50 validation pairs, and the learning-curve
point (the first 16 pairs, against the constant guess on those 16) at given steps; and the first step
whose point is below ``--below`` x the constant guess.

    python benchmarks/bench_train_seeds.py --experiment default --seeds 0,1,2 [--jobs 2]
    python benchmarks/bench_train_seeds.py --experiment matching --seeds 0,1,2 --schedule my.yaml
    python benchmarks/bench_train_seeds.py --experiment bf16 --seeds 0,1,2 --amp on
    python benchmarks/bench_train_seeds.py --table

With ``--jobs 2`` two runs train at once, one thread each (on two cores, one two-thread run is not
twice as fast: the step's small operators do not split well).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: the spec ``make train`` trains
MAKE_TRAIN_SPEC = "spaces/fadnet-t-ncc.yaml"


def constant_on(seed: int, samples: int, size: tuple[int, int]) -> float:
    """The constant guess's EPE on the first ``samples`` validation pairs of a seed's synthetic data."""
    from fadnet_nas.data import EvalTransform, SyntheticConfig, build_dataset
    from fadnet_nas.evaluation import constant_guess

    val = build_dataset("synthetic", "val", EvalTransform(), synthetic=SyntheticConfig(height=size[0], width=size[1]), seed=seed)
    return constant_guess(val, "synthetic", 192, samples).epe


def run_folder(runs: Path, experiment: str, seed: int) -> Path:
    return runs / f"{experiment}-seed{seed}"


def launch(runs: Path, experiment: str, seed: int, extra: list[str], threads: int, spec: str = MAKE_TRAIN_SPEC
           ) -> subprocess.Popen | None:
    folder = run_folder(runs, experiment, seed)
    if (folder / "summary.json").is_file():
        return None
    command = [sys.executable, "-m", "fadnet_nas.train", "--spec", spec, "--seed", str(seed),
               "--out", str(folder), "--no-progress", *extra]
    if (folder / "last.pth").is_file():
        command.append("--resume")
    folder.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": str(threads)}
    log = open(folder.parent / f"{folder.name}.log", "a")
    return subprocess.Popen(command, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)


def collect(runs: Path, experiment: str, seed: int, steps: list[int], below: float) -> dict | None:
    folder = run_folder(runs, experiment, seed)
    summary_path = folder / "summary.json"
    if not summary_path.is_file():
        return None
    summary = json.loads(summary_path.read_text())
    rounds = summary["rounds"]
    final = rounds[-1]["val_epe"] / summary["constant_guess"]["epe"]
    curve = list(csv.DictReader(open(folder / "curve.csv")))
    schedule_crop = (128, 256)
    constant16 = constant_on(seed, 16, schedule_crop)
    points = [(int(r["global_step"]), float(r["val_epe"]) / constant16) for r in curve]
    at = {}
    for step in steps:
        earlier = [ratio for s, ratio in points if s <= step]
        at[step] = earlier[-1] if earlier else None
    first = next((s for s, ratio in points if ratio < below), None)
    seconds = sum(r["seconds"] for r in rounds)
    return {"seed": seed, "final_ratio": final, "final_epe": rounds[-1]["val_epe"], "constant_epe": summary["constant_guess"]["epe"],
            "at": at, "first_below": first, "train_seconds": seconds, "round_ratios": [r["val_epe"] / summary["constant_guess"]["epe"]
                                                                                        for r in rounds]}


def spread(values: list[float]) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    return f"{statistics.median(values):.2f} ({min(values):.2f}-{max(values):.2f})"


def table(results: dict, steps: list[int]) -> str:
    head = "| experiment | seeds | final × constant, median (range) | " + " | ".join(f"step {s}" for s in steps) + \
        " | first step < 0.9× | train s |"
    lines = [head, "|" + "---|" * (5 + len(steps))]
    for name, rows in results.items():
        rows = [r for r in rows if r]
        if not rows:
            continue
        firsts = [r["first_below"] for r in rows]
        first = "/".join(str(f) if f is not None else "-" for f in firsts)
        cells = [spread([r["at"].get(str(s), r["at"].get(s)) for r in rows]) for s in steps]
        lines.append(f"| {name} | {len(rows)} | {spread([r['final_ratio'] for r in rows])} | " + " | ".join(cells)
                     + f" | {first} | {statistics.median([r['train_seconds'] for r in rows]):.0f} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--experiment", default="default", help="a name for these runs (their folder prefix)")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--jobs", type=int, default=2, help="runs at once")
    p.add_argument("--threads", type=int, default=1, help="threads per run")
    p.add_argument("--runs", default="runs/seeds", help="where the run folders go")
    p.add_argument("--steps", default="100,200,300,600,900", help="curve steps in the table")
    p.add_argument("--below", type=float, default=0.9)
    p.add_argument("--results", default="benchmarks/results/train_seeds.json")
    p.add_argument("--table", action="store_true", help="print the table of --results and exit")
    p.add_argument("--spec", default=MAKE_TRAIN_SPEC, help=f"the runs' --spec (default: {MAKE_TRAIN_SPEC}, what make train trains)")
    p.add_argument("--schedule", default=None, help="the runs' --schedule (default: train's own)")
    p.add_argument("--amp", choices=("auto", "on", "off"), default=None, help="the runs' --amp (default: train's own)")
    p.add_argument("extra", nargs="*", help="after --: more arguments of python -m fadnet_nas.train")
    args = p.parse_args()
    if args.schedule:
        args.extra = ["--schedule", args.schedule, *args.extra]
    if args.amp:
        args.extra = ["--amp", args.amp, *args.extra]
    steps = [int(s) for s in args.steps.split(",")]
    results_path = Path(args.results)
    results = json.loads(results_path.read_text()) if results_path.is_file() else {}
    if not args.table:
        runs = Path(args.runs)
        seeds = [int(s) for s in args.seeds.split(",")]
        pending = list(seeds)
        active: list[subprocess.Popen] = []
        while pending or active:
            while pending and len(active) < args.jobs:
                process = launch(runs, args.experiment, pending.pop(0), args.extra, args.threads, args.spec)
                if process is not None:
                    active.append(process)
            time.sleep(5)
            for process in [q for q in active if q.poll() is not None]:
                active.remove(process)
                if process.returncode:
                    raise SystemExit(f"a run failed (exit {process.returncode}): {' '.join(process.args)}")
        results[args.experiment] = [collect(runs, args.experiment, s, steps, args.below) for s in seeds]
        results[args.experiment + ":command"] = " ".join(["python -m fadnet_nas.train --spec", args.spec, *args.extra])
        results_path.parent.mkdir(parents=True, exist_ok=True)
        results_path.write_text(json.dumps(results, indent=1) + "\n")
    print(table({k: v for k, v in results.items() if ":" not in k}, steps))  # name:command, name:note are strings


if __name__ == "__main__":
    main()
