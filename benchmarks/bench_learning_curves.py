"""Learning curves on the synthetic data: which choices make FADNet++ learn *matching* in CPU minutes.

Each experiment trains one spec (default FADNet-T) with the four-round schedule compressed
to ``--steps`` steps per round, records validation EPE every ``--every`` steps on a fixed set
of validation pairs, and scores it against the best constant guess on the same pairs (the
EPE of predicting the median disparity everywhere). An experiment is a set of overrides of
the default: the data's content (disparity range, objects, textures, photometric change),
the crop, the batch, the learning rate and its warm-up, the disparity heads' initialisation,
the loss weights. Results are appended to ``--results`` (JSON) as runs finish, so a stopped
benchmark resumes where it was; ``--table`` prints the table of what is there.

    python benchmarks/bench_learning_curves.py --list
    python benchmarks/bench_learning_curves.py --only legacy,default --steps 250
    python benchmarks/bench_learning_curves.py --table
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fadnet_nas.data import EvalTransform, SyntheticStereo
from fadnet_nas.data.synthetic import PRESETS, synthetic_stages
from fadnet_nas.evaluation import constant_guess, evaluate
from fadnet_nas.files import atomic_write_text
from fadnet_nas.spec import resolve_spec
from fadnet_nas.training import TrainConfig, Trainer, load_schedule
from fadnet_nas.training.schedule import scaled_schedule

#: name -> (what it tests, overrides). Keys: preset, data (SyntheticConfig fields), crop, batch, lr,
#: warmup (steps), amsgrad (False: plain Adam), ema (the moving average's decay, None: none), amp (bf16 autocast
#: on the CPU), lengths and decays (steps and halvings per round), stage_data (SyntheticConfig fields per round),
#: head ("prior": disparity heads start at the data's median), weights ("flat": equal weights over the seven
#: scales in every round), jitter (False: no colour jitter), spec.
PREVIOUS: dict[str, Any] = {"ema": None, "lengths": (200, 200, 200, 700), "decays": (1, 1, 1, 1),
                            "stage_data": ({}, {}, {}, {"weak_texture": 0.5})}
EXPERIMENTS: dict[str, tuple[str, dict[str, Any]]] = {
    "legacy": ("the FlyingThings-like set that was the default (3-8 objects, max disp W/4)", {"preset": "flyingthings"}),
    "legacy-prior": ("legacy data, heads start at the median disparity", {"preset": "flyingthings", "head": "prior"}),
    "legacy-lr3e-4": ("legacy data, learning rate 3e-4 instead of 1e-3", {"preset": "flyingthings", "lr": 3e-4}),
    "legacy-warmup": ("legacy data, 50-step linear warm-up of the learning rate", {"preset": "flyingthings", "warmup": 50}),
    "legacy-batch8": ("legacy data, batch 8 instead of 4", {"preset": "flyingthings", "batch": 8}),
    "legacy-flat": ("legacy data, equal loss weights at every scale", {"preset": "flyingthings", "weights": "flat"}),
    "legacy-nojitter": ("legacy data, no colour jitter", {"preset": "flyingthings", "jitter": False}),
    "legacy-clean": ("legacy scenes without photometric change", {"preset": "flyingthings", "data": {"photometric": False}}),
    "legacy-few": ("legacy data with 1-3 objects", {"preset": "flyingthings", "data": {"min_objects": 1, "max_objects": 3}}),
    "legacy-narrow": ("legacy data, max disparity W/8", {"preset": "flyingthings", "data": {"max_disp": 32.0}}),
    "legacy-64x128": ("legacy data on 64x128 crops (the old proxy size)", {"preset": "flyingthings", "crop": (64, 128)}),
    "easy": ("1-3 objects, max disp W/8, no photometric change", {"preset": "flyingthings", "data": {
        "min_objects": 1, "max_objects": 3, "max_disp": 32.0, "photometric": False}}),
    "easy-prior": ("easy, heads start at the median disparity", {"preset": "flyingthings", "head": "prior", "data": {
        "min_objects": 1, "max_objects": 3, "max_disp": 32.0, "photometric": False}}),
    "sanity": ("1-2 fronto-parallel objects, noise textures only, max disp W/8, clean views", {"preset": "sanity"}),
    "noise": ("legacy scenes with noise textures only (no weak or repetitive texture)", {
        "preset": "flyingthings", "data": {"weak_texture": 0.0, "repetitive": 0.0}}),
    "legacy-adam": ("legacy data, plain Adam instead of AMSGrad", {"preset": "flyingthings", "amsgrad": False}),
    "legacy-lr3e-3": ("legacy data, learning rate 3e-3", {"preset": "flyingthings", "lr": 3e-3}),
    "sanity-adam": ("sanity data, plain Adam instead of AMSGrad", {"preset": "sanity", "amsgrad": False}),
    "sanity-prior": ("sanity data, heads start at the median disparity", {"preset": "sanity", "head": "prior"}),
    "sanity-lr3e-3": ("sanity data, learning rate 3e-3", {"preset": "sanity", "lr": 3e-3}),
    "sanity-batch8": ("sanity data, batch 8", {"preset": "sanity", "batch": 8}),
    "sanity-64x128": ("sanity data on 64x128 crops", {"preset": "sanity", "crop": (64, 128)}),
    "sanity-final": ("sanity data, round 4's loss weights (full resolution only) in every round",
                     {"preset": "sanity", "weights": "final"}),
    "sanity-r4long": ("sanity data, rounds of 150/150/150/600 steps", {"preset": "sanity", "lengths": (150, 150, 150, 600)}),
    "sanity-flat": ("sanity data, equal loss weights at every scale in every round", {"preset": "sanity", "weights": "flat"}),
    "sanity-wide": ("sanity scenes with max disparity W/4", {"preset": "sanity", "data": {"max_disp": 64.0}}),
    "default": ("the default: the curriculum preset and the synthetic schedule (200/200/200/900, moving average)", {}),
    "default-v1": ("the curriculum preset, rounds 250/250/250/1000 at lr 1e-3 (first version)",
                   {"lengths": (250, 250, 250, 1000), "lr": 1e-3}),
    "default-v1-adam": ("default-v1 with plain Adam instead of AMSGrad",
                        {"lengths": (250, 250, 250, 1000), "lr": 1e-3, "amsgrad": False}),
    "default-v1-lr2e-3": ("default-v1 at lr 2e-3 (the default keeps the rate, in 200/200/200/700 steps)",
                          {"lengths": (250, 250, 250, 1000), "lr": 2e-3}),
    "proxy": ("the search's proxy: the default data and schedule scaled to 400 steps", {"total": 400}),
    "proxy-64x128": ("the search's proxy at the old 64x128 crops", {"total": 400, "crop": (64, 128)}),
    # the default before the weights' moving average: rounds 200/200/200/700, one halving per round,
    # round 4 and validation with weakly textured surfaces at 0.5
    "previous-default": ("the previous default (200/200/200/700, one halving a round, no moving average, weak texture 0.5)",
                         PREVIOUS),
    "previous-bf16": ("previous-default trained under bf16 autocast (AMX)", {**PREVIOUS, "amp": True}),
    "previous-r4decay2": ("previous-default, round 4 halving its rate twice (as the paper's 30 epochs every 10)",
                          {**PREVIOUS, "decays": (1, 1, 1, 2)}),
    "previous-r4-900-decay2": ("previous-r4decay2 with rounds 200/200/200/900",
                               {**PREVIOUS, "lengths": (200, 200, 200, 900), "decays": (1, 1, 1, 2)}),
    "previous-coarse1": ("previous-default, round 1's noise textures no finer than 8 px (the correlation's stride)",
                         {**PREVIOUS, "stage_data": ({"texture_cell": 8}, {}, {}, {"weak_texture": 0.5})}),
    "default-short-early": ("the default with rounds 150/150/150/1050 (the same 1500 steps)",
                            {"lengths": (150, 150, 150, 1050), "decays": (1, 1, 1, 2)}),
    "default-flyingthings": ("the FlyingThings-like set with the new synthetic schedule", {"preset": "flyingthings"}),
}


def _same_weights(schedule, weights):
    """``schedule`` with ``weights`` in every round."""
    return dataclasses.replace(schedule, rounds=tuple(dataclasses.replace(r, weights=weights) for r in schedule.rounds))


def _start_at_median(trainer: Trainer, train: SyntheticStereo, max_disp: float) -> None:
    """Heads that start at the median training disparity: RB-NetS's residual heads at zero, RB-NetC's
    with zero weights and a bias at the median. The released layout has no such bias, so this lives
    here, as an experiment, and not in the model."""
    samples = [train[i] for i in range(min(64, len(train)))]
    median = float(np.median(np.concatenate([s.disparity[s.valid & (s.disparity < max_disp)] for s in samples])))
    for name, module in trainer.network.named_modules():
        if name.startswith(("dispnetres.pred_res", "cunet.pred_flow")):
            torch.nn.init.zeros_(module.weight)
        if name.startswith("cunet.pred_flow"):
            module.bias = torch.nn.Parameter(torch.full((1,), median))
    schedule = trainer.config.schedule
    trainer.optimizer = torch.optim.Adam(trainer.network.parameters(), lr=schedule.rounds[0].lr, betas=schedule.betas,
                                         amsgrad=schedule.amsgrad)


def run_experiment(name: str, overrides: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    spec = resolve_spec(overrides.get("spec", args.spec))
    crop = tuple(overrides.get("crop", (args.height, args.width)))
    preset = overrides.get("preset", "default")
    stages = synthetic_stages(preset, crop[0], crop[1], **overrides.get("data", {}))
    if "stage_data" in overrides:  # SyntheticConfig fields per round (the last entry repeats)
        extra = list(overrides["stage_data"])
        stages = tuple(dataclasses.replace(stage, **extra[min(i, len(extra) - 1)]) for i, stage in enumerate(stages))
    train = SyntheticStereo(args.train_samples, "train", seed=0, stages=stages)
    val = SyntheticStereo(args.val_samples, "val", seed=0, transform=EvalTransform(), stages=stages[-1:])
    schedule = load_schedule("synthetic")
    if args.steps:
        schedule = schedule.with_length(steps=args.steps)
    if "lr" in overrides:
        schedule = dataclasses.replace(
            schedule, rounds=tuple(dataclasses.replace(r, lr=overrides["lr"]) for r in schedule.rounds))
    if "warmup" in overrides:
        schedule = dataclasses.replace(
            schedule, rounds=tuple(dataclasses.replace(r, warmup=overrides["warmup"]) for r in schedule.rounds))
    if "amsgrad" in overrides:
        schedule = dataclasses.replace(schedule, amsgrad=overrides["amsgrad"])
    if "ema" in overrides:  # the decay of the weights' moving average (None: none)
        schedule = dataclasses.replace(schedule, ema=overrides["ema"])
    if overrides.get("weights") == "flat":
        schedule = _same_weights(schedule, (1.0,) * 7)
    if overrides.get("weights") == "final":  # round 4's weights (full resolution only) in every round
        schedule = _same_weights(schedule, schedule.rounds[-1].weights)
    if "total" in overrides:
        schedule = scaled_schedule(schedule, overrides["total"])
    if "lengths" in overrides:  # steps per round; the decay keeps its place (halved twice per 300 steps)
        schedule = dataclasses.replace(schedule, rounds=tuple(
            dataclasses.replace(r, steps=n, lr_decay_every=max(1, n // 2)) for r, n in zip(schedule.rounds, overrides["lengths"])))
    if "decays" in overrides:  # halvings of the learning rate in each round (the default: one, mid-round)
        schedule = dataclasses.replace(schedule, rounds=tuple(
            dataclasses.replace(r, lr_decay_every=max(1, r.steps // (n + 1))) for r, n in zip(schedule.rounds, overrides["decays"])))
    config = TrainConfig(spec=spec, schedule=schedule, out_dir=None, batch_size=overrides.get("batch", args.batch_size),
                         crop_size=crop, seed=args.seed, val_samples=args.val_samples, progress=args.progress,
                         report=False, curve_every=args.every, curve_samples=args.val_samples,
                         jitter=overrides.get("jitter", True), amp=overrides.get("amp"))
    trainer = Trainer(config, train, val)
    if overrides.get("head") == "prior":
        _start_at_median(trainer, train, spec.max_disp)
    floor = constant_guess(val, "synthetic", spec.max_disp)
    started = time.time()
    trainer.run()
    seconds = time.time() - started
    final = evaluate(trainer.final_network, val, "synthetic", "cpu", spec.max_disp)
    curve = [{"step": p["global_step"], "round": p["round"], "train_epe": round(p["train_epe"], 4),
              "val_epe": round(p["val_epe"], 4)} for p in trainer.metrics.curve]
    rounds = [round(s.val_epe, 4) if s.val_epe is not None else None for s in trainer.metrics.summaries]
    below = next((p["global_step"] for p in trainer.metrics.curve if p["val_epe"] < 0.75 * floor.epe), None)
    return {"name": name, "what": EXPERIMENTS[name][0] if name in EXPERIMENTS else name, "overrides": overrides,
            "spec": spec.name, "crop": list(crop), "steps_per_round": args.steps,
            "total_steps": sum(r.steps for r in schedule.rounds), "constant_epe": round(floor.epe, 4),
            "constant_value": round(floor.value, 3), "final_epe": round(final.all.epe, 4),
            "final_d1_all": round(final.all.d1_all, 2), "ratio": round(final.all.epe / floor.epe, 3),
            "round_val_epe": rounds, "first_step_below_0.75x": below, "train_seconds": round(seconds, 1),
            "threads": torch.get_num_threads(), "curve": curve}


def table(results: dict[str, dict[str, Any]]) -> str:
    lines = ["| experiment | what | steps | constant EPE | final EPE | × constant | D1-all % | per-round val EPE | "
             "first step < 0.75× | train s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results.values():
        rounds = " → ".join(f"{v:.2f}" for v in r["round_val_epe"] if v is not None)
        lines.append(f"| {r['name']} | {r['what']} | {r.get('total_steps', 4 * r['steps_per_round'])} | {r['constant_epe']:.2f} | "
                     f"{r['final_epe']:.2f} | {r['ratio']:.2f} | {r['final_d1_all']:.1f} | {rounds} | "
                     f"{r['first_step_below_0.75x'] or '-'} | {r['train_seconds']:.0f} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", default=None, help="comma-separated experiment names (default: all)")
    p.add_argument("--list", action="store_true", help="list the experiments and exit")
    p.add_argument("--table", action="store_true", help="print the table of --results and exit")
    p.add_argument("--spec", default="fadnet-t")
    p.add_argument("--steps", type=int, default=0, help="steps of every round; 0: the synthetic schedule's own lengths")
    p.add_argument("--every", type=int, default=50, help="steps between validation points")
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--train-samples", type=int, default=1000)
    p.add_argument("--val-samples", type=int, default=24)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--progress", action="store_true")
    p.add_argument("--rerun", action="store_true", help="run experiments that --results already holds again")
    p.add_argument("--results", default="benchmarks/results/learning_curves.json")
    args = p.parse_args()
    if args.list:
        for name, (what, overrides) in EXPERIMENTS.items():
            print(f"{name:18} {what}  {overrides}")
        print(f"presets: {', '.join(PRESETS)}")
        return
    path = Path(args.results)
    results = json.loads(path.read_text()) if path.is_file() else {}
    if args.table:
        print(table(results))
        return
    torch.set_num_threads(args.threads)
    names = args.only.split(",") if args.only else list(EXPERIMENTS)
    for name in names:
        if name not in EXPERIMENTS:
            raise SystemExit(f"--only: unknown experiment {name!r}; --list shows them")
        key = f"{name}@{args.steps}"
        if key in results and not args.rerun:
            continue
        result = run_experiment(name, EXPERIMENTS[name][1], args)
        results[key] = result
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(results, indent=1) + "\n")
        print(f"{name}: EPE {result['final_epe']:.3f} vs constant {result['constant_epe']:.3f} "
              f"({result['ratio']:.2f}x), rounds {result['round_val_epe']}, {result['train_seconds']:.0f} s", flush=True)
    print(table({k: v for k, v in results.items() if k.split("@")[0] in names}))


if __name__ == "__main__":
    main()
