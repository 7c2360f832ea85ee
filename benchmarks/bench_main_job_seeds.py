"""The main job (`make run`) over several supernet seeds: its front's accuracy and size, with the seeds' spread.

Each run is ``python -m fadnet_nas.search --budget-ms 66 --device agx --supernet-seed S`` (what ``make run``
runs, on another draw of its supernet: its own data, initial weights and subnet draws) plus an experiment's
extra search arguments, into its own folder ``<--runs>/<experiment>-s<seed>`` (study database, supernet,
export). A folder with a finished study is read, not run again, so a stopped benchmark resumes. Per run it
records the constant guess the study scores, how many candidates beat it, the feasible front's size and its
most accurate point over the constant guess, and the supernet's training seconds; the table gives the
median over seeds with their range.

    python benchmarks/bench_main_job_seeds.py --experiment default --seeds 0,1,2
    python benchmarks/bench_main_job_seeds.py --experiment r0n660 --seeds 0,1,2 -- \\
        --supernet-random-subnets 0 --supernet-steps 660
    python benchmarks/bench_main_job_seeds.py --table

One run at a time, two threads: the supernet's training is what a `make run` spends its time on, and two
runs side by side on two cores would slow both far more than twice.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
from _report import cpu_description, write_json  # noqa: E402

MAIN_JOB = ["--budget-ms", "66", "--device", "agx"]


def read_run(folder: Path) -> dict | None:
    """The figures of the finished study in ``folder`` (None: none there yet)."""
    import optuna

    database = folder / "fadnet.db"
    if not database.is_file():
        return None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    url = f"sqlite:///{database}"
    names = optuna.get_all_study_names(url)
    if not names:
        return None
    study = optuna.load_study(study_name=names[0], storage=url)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if not done or "proxy_constant_epe" not in study.user_attrs:
        return None
    constant = float(study.user_attrs["proxy_constant_epe"])
    front = sorted(study.best_trials, key=lambda t: t.values[1])
    best = min(front, key=lambda t: t.values[0]) if front else None
    manifests = list((folder / "supernets").glob("*/supernet.json"))
    train_s = json.loads(manifests[0].read_text()).get("train_seconds_this_session") if manifests else None
    return {
        "study": names[0], "constant": constant, "candidates": len(done),
        "beat_constant": sum(t.values[0] < constant for t in done),
        "front": [{"E": t.params["encoder_ratio"], "D": t.params["decoder_ratio"], "epe": t.values[0],
                   "latency_ms": t.values[1]} for t in front],
        "best_epe": best.values[0] if best else None,
        "best_ratio": best.values[0] / constant if best else None,
        "supernet_train_s": train_s,
    }


def run(folder: Path, seed: int, extra: list[str]) -> dict:
    """The main job with supernet seed ``seed`` into ``folder`` (or what a finished run there recorded)."""
    found = read_run(folder)
    if found is not None:
        return found
    folder.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, "-m", "fadnet_nas.search", *MAIN_JOB, "--supernet-seed", str(seed), "--out", str(folder),
               "--storage", f"sqlite:///{folder / 'fadnet.db'}", "--no-progress", *extra]
    print(" ".join(command), flush=True)
    start = time.perf_counter()
    with open(folder / "search.log", "w") as log:
        code = subprocess.call(command, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    if code != 0:
        raise SystemExit(f"error: the run in {folder} failed (exit {code}); see {folder / 'search.log'}")
    result = read_run(folder)
    result["wall_s"] = time.perf_counter() - start
    return result


def spread(values: list[float]) -> str:
    return f"{statistics.median(values):.3f} ({min(values):.3f}-{max(values):.3f})"


def table(results: dict) -> None:
    print("| experiment | extra arguments | seeds | front's best / constant, median (range) | per seed | front points "
          "| beat the constant | supernet training s |")
    print("|---|---|---|---|---|---|---|---|")
    for name, entry in results.get("experiments", {}).items():
        runs = [entry["runs"][s] for s in sorted(entry["runs"], key=int)]
        ratios = [r["best_ratio"] for r in runs]
        train = [r["supernet_train_s"] for r in runs if r.get("supernet_train_s")]
        print(f"| {name} | `{' '.join(entry['extra']) or '(none)'}` | {len(runs)} | {spread(ratios)} | "
              f"{' / '.join(f'{v:.3f}' for v in ratios)} | {' / '.join(str(len(r['front'])) for r in runs)} | "
              f"{' / '.join(str(r['beat_constant']) + ' of ' + str(r['candidates']) for r in runs)} | "
              f"{' / '.join(f'{v:.0f}' for v in train)} |")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--experiment", default=None, help="a name for the extra arguments (after --)")
    p.add_argument("--seeds", default="0,1,2", help="comma-separated supernet seeds")
    p.add_argument("--runs", default="runs/main-job", help="where the runs' folders are kept (and found again)")
    p.add_argument("--results", default="benchmarks/results/main_job_seeds.json")
    p.add_argument("--table", action="store_true", help="print the table of the results file and stop")
    p.add_argument("extra", nargs="*", help="search arguments of the experiment (after --)")
    args = p.parse_args()
    path = ROOT / args.results
    results = json.loads(path.read_text()) if path.is_file() else {"cpu": cpu_description(), "experiments": {}}
    if args.table:
        table(results)
        return
    if not args.experiment:
        p.error("--experiment is needed to run (or --table)")
    entry = results["experiments"].setdefault(args.experiment, {"extra": args.extra, "runs": {}})
    if entry["extra"] != args.extra:
        p.error(f"experiment {args.experiment!r} was recorded with other arguments: {entry['extra']}")
    for seed in (int(s) for s in args.seeds.split(",")):
        entry["runs"][str(seed)] = run(Path(args.runs) / f"{args.experiment}-s{seed}", seed, args.extra)
        r = entry["runs"][str(seed)]
        print(f"{args.experiment} seed {seed}: front {len(r['front'])} points, best {r['best_epe']:.3f} = "
              f"{r['best_ratio']:.3f}x the constant {r['constant']:.3f}; {r['beat_constant']} of {r['candidates']} "
              f"beat it", flush=True)
        write_json(path, results)
    table(results)


if __name__ == "__main__":
    main()
