"""Short screens of training changes on `make train`: each change run over a few seeds to a step limit.

A screen is cheaper than `bench_train_seeds.py` (which runs the whole 1500 steps): each run is
`python -m fadnet_nas.train --spec spaces/fadnet-t.yaml --seed S` with one change patched into the
library in its own process (the changes below are not options of the command: they are what is being
tried), stopped at the first learning-curve point at or past ``--limit`` steps. The table gives the
learning-curve points over the constant guess on the same 16 pairs, per seed, at the steps asked for.
The patches apply to the built-in synthetic schedule as it is: its rate is 4e-3 since d5608e1, 2e-3 in
every screen recorded before (so ``default`` and ``stdcorr`` now run at 4e-3, as ``lr4`` and ``stdcorr-lr4`` do).

    python benchmarks/bench_train_screens.py --screens default,noams,lr4 --seeds 0,1 --limit 300
    python benchmarks/bench_train_screens.py --table

A change that wins a screen is then run to the end over three seeds (``bench_train_seeds.py``, as a
schedule file or an option) before anything is said about it: over two seeds and 300 steps the points
differ by about 0.05x between seeds alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: the stages of the synthetic preset with every round as round 4 (the validation's scenes)
_LAST_STAGE = {"min_objects": 2, "max_objects": 5, "photometric": 1.0, "weak_texture": 0.25, "repetitive": 0.5, "slant": 1.0}
_NCC = {"correlation": {"normalize": "channels"}}
#: name -> (what it changes, the patch)
SCREENS: dict[str, tuple[str, dict]] = {
    "default": ("the synthetic schedule as it is", {}),
    "photo": ("rounds 1-3 with round 4's photometric differences between the views", {"stage_update": {"photometric": 1.0}}),
    "flat": ("no curriculum: every round on round 4's scenes", {"stages": [_LAST_STAGE]}),
    "noams": ("Adam without AMSGrad", {"amsgrad": False}),
    "lr4": ("learning rate 4e-3 (the default was 2e-3 until d5608e1)", {"lr": 4e-3}),
    "lr1": ("learning rate 1e-3", {"lr": 1e-3}),
    "nodecay": ("no halving of the rate within rounds 1-3", {"nodecay": True}),
    "head10": ("10x the learning rate for the disparity heads (pred_*)", {"head_lr": 10.0}),
    "head30": ("30x the learning rate for the disparity heads", {"head_lr": 30.0}),
    "combo": ("noams + lr4 + head10 + nodecay", {"amsgrad": False, "lr": 4e-3, "head_lr": 10.0, "nodecay": True}),
    "w8": ("rounds 1-2 weighted towards 1/8, the correlation's scale",
           {"weights": [[0.16, 0.16, 0.16, 0.32, 0.08, 0.04, 0.02], [0.32, 0.32, 0.16, 0.16, 0.04, 0.02, 0.01]]}),
    # (the schedule's reset_each_round, on in the synthetic schedule since training revision 4: now the default)
    "reset": ("a fresh Adam state at each round, as the released code's one run per round", {"reset": True}),
    "match": ("the matching loss (weight 1) in rounds 1-3", {"matching": 1.0}),
    "feat5": ("5x the learning rate for the feature extractor (extract_network)", {"feature_lr": 5.0}),
    "feat5m": ("feat5 + the matching loss (weight 1) in rounds 1-3", {"feature_lr": 5.0, "matching": 1.0}),
    # the spec's correlation.normalize: channels (each pixel's features zero-mean, unit-RMS over channels)
    "stdcorr": ("correlation.normalize: channels (features standardised over channels)", {"spec": _NCC}),
    "stdcorrm": ("stdcorr + the matching loss (weight 1) in rounds 1-3", {"spec": _NCC, "matching": 1.0}),
    "stdcorr-lr4": ("stdcorr + learning rate 4e-3", {"spec": _NCC, "lr": 4e-3}),
    "stdcorr-feat5": ("stdcorr + 5x the learning rate for the feature extractor", {"spec": _NCC, "feature_lr": 5.0}),
}


def _child(name: str, seed: int, limit: int, out: str) -> None:
    """In the run's process: patch the library as screen ``name`` says, then run the train command."""
    import torch

    import fadnet_nas.data.synthetic as synthetic
    import fadnet_nas.training.schedule as schedule_module
    import fadnet_nas.training.trainer as trainer_module
    from fadnet_nas.train import main

    patch = SCREENS[name][1]
    if "stages" in patch:
        synthetic.PRESETS["default"] = tuple(patch["stages"])
    if "stage_update" in patch:
        stages = list(synthetic.PRESETS["default"])
        synthetic.PRESETS["default"] = tuple({**s, **patch["stage_update"]} if i < len(stages) - 1 else s for i, s in enumerate(stages))
    spec_path = "spaces/fadnet-t.yaml"
    if "spec" in patch:  # a spec change: the run trains FADNet-T with it, from a spec file beside the run's folder
        from fadnet_nas import dump_spec, variant

        spec_path = f"{out}.yaml"
        dump_spec(variant("fadnet-t").replace(name=f"fadnet-t-{name}", **patch["spec"]), spec_path)
    built_in = schedule_module.synthetic_schedule

    def patched_schedule():
        s = built_in()
        rounds = list(s.rounds)
        for i, weights in enumerate(patch.get("weights", [])):
            rounds[i] = dataclasses.replace(rounds[i], weights=tuple(weights))
        if "lr" in patch:
            rounds = [dataclasses.replace(r, lr=patch["lr"]) for r in rounds]
        if "matching" in patch:
            rounds = [dataclasses.replace(r, matching=patch["matching"]) if i < 3 else r for i, r in enumerate(rounds)]
        if patch.get("nodecay"):
            rounds = [dataclasses.replace(r, lr_decay_every=10**6) if i < 3 else r for i, r in enumerate(rounds)]
        return dataclasses.replace(s, rounds=tuple(rounds), amsgrad=patch.get("amsgrad", s.amsgrad),
                                   reset_each_round=patch.get("reset", s.reset_each_round))

    schedule_module.BUILTIN["synthetic"] = patched_schedule
    if "head_lr" in patch or "feature_lr" in patch:
        part, scale = ("pred_", patch["head_lr"]) if "head_lr" in patch else ("extract_network.", patch["feature_lr"])

        class ScaledAdam(torch.optim.Adam):
            def step(self, closure=None):
                for group in self.param_groups:
                    group["lr"] *= group.get("scale", 1.0)
                result = super().step(closure)
                for group in self.param_groups:
                    group["lr"] /= group.get("scale", 1.0)
                return result

        def make_optimizer(model, schedule, device):
            heads = [p for n, p in model.named_parameters() if part in n]
            ids = {id(p) for p in heads}
            rest = [p for p in model.parameters() if id(p) not in ids]
            return ScaledAdam([{"params": rest}, {"params": heads, "scale": scale}], lr=schedule.rounds[0].lr,
                              betas=schedule.betas, amsgrad=schedule.amsgrad, weight_decay=schedule.weight_decay, fused=True)

        trainer_module.make_optimizer = make_optimizer
    point = trainer_module.Trainer._curve_point
    start = time.time()

    def reported_point(self):
        point(self)
        c = self.metrics.curve[-1]
        print(json.dumps({"step": c["global_step"], "val": c["val_epe"], "train": c["train_epe"], "t": time.time() - start}), flush=True)
        if limit and c["global_step"] >= limit:
            os._exit(0)

    trainer_module.Trainer._curve_point = reported_point
    sys.exit(main(["--spec", spec_path, "--seed", str(seed), "--out", out, "--no-progress"]))


def _points(log: Path) -> list[dict]:
    return [json.loads(line) for line in log.read_text().splitlines() if line.startswith("{")] if log.is_file() else []


def table(results: dict, steps: list[int]) -> str:
    lines = ["| screen | what | seeds | " + " | ".join(f"step {s}" for s in steps) + " |", "|" + "---|" * (3 + len(steps))]
    for name, entry in results.items():
        cells = []
        for step in steps:
            values = []
            for run in entry["runs"]:
                before = [p for p in run["points"] if p["step"] <= step]
                values.append(f"{before[-1]['val'] / run['constant']:.2f}" if before and before[-1]["step"] > step - 40 else "-")
            cells.append(" / ".join(values))
        lines.append(f"| {name} | {entry['what']} | {len(entry['runs'])} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--screens", default="default", help=f"comma-separated, of {', '.join(SCREENS)}")
    p.add_argument("--seeds", default="0,1")
    p.add_argument("--limit", type=int, default=300, help="stop each run at its first curve point at or past this step (0: run to the end)")
    p.add_argument("--jobs", type=int, default=2, help="runs at once, one thread each")
    p.add_argument("--runs", default="runs/screens")
    p.add_argument("--steps", default="111,222,296", help="curve steps in the table")
    p.add_argument("--results", default="benchmarks/results/train_screens.json")
    p.add_argument("--table", action="store_true")
    p.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        _child(args.child[0], int(args.child[1]), int(args.child[2]), args.child[3])
        return
    steps = [int(s) for s in args.steps.split(",")]
    results_path = Path(args.results)
    results = json.loads(results_path.read_text()) if results_path.is_file() else {}
    if not args.table:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from bench_train_seeds import constant_on

        seeds = [int(s) for s in args.seeds.split(",")]
        runs = Path(args.runs)
        runs.mkdir(parents=True, exist_ok=True)
        pending = [(name, seed) for name in args.screens.split(",") for seed in seeds]
        active: list[subprocess.Popen] = []
        while pending or active:
            while pending and len(active) < args.jobs:
                name, seed = pending.pop(0)
                log = open(runs / f"{name}-seed{seed}.log", "w")
                command = [sys.executable, __file__, "--child", name, str(seed), str(args.limit), str(runs / f"{name}-seed{seed}")]
                active.append(subprocess.Popen(command, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}, stdout=log,
                                               stderr=subprocess.STDOUT))
            time.sleep(2)
            active = [q for q in active if q.poll() is None]
        for name in args.screens.split(","):
            results[name] = {"what": SCREENS[name][0], "limit": args.limit, "runs": [
                {"seed": s, "constant": constant_on(s, 16, (128, 256)), "points": _points(runs / f"{name}-seed{s}.log")} for s in seeds]}
        results_path.write_text(json.dumps(results, indent=1) + "\n")
    print(table(results, steps))


if __name__ == "__main__":
    main()
