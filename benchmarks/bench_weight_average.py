"""Why the synthetic schedule averages the weights: validation EPE of the raw weights against a moving average.

Trains FADNet-T on the synthetic data as the schedule did before it had a moving average
(200/200/200/700 steps, rounds 1-3 halving the rate once and round 4 twice, round 4's scenes with
weakly textured surfaces at 0.5) and, at every learning-curve point from step 600 on, scores four
models on the same 50 validation pairs, as a multiple of the best constant guess:

- the raw weights with their BN running statistics (what validation scored before);
- the raw weights with BN statistics re-estimated on 16 fixed training batches ("precise BN");
- the trainer's exponential moving average of weights and BN statistics (``ema: --decay``);
- that average with re-estimated BN statistics.

    python benchmarks/bench_weight_average.py --json benchmarks/results/weight_average.json
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import time

import torch
from _report import write_json

from fadnet_nas.data import EvalTransform, SyntheticStereo
from fadnet_nas.data.synthetic import synthetic_stages
from fadnet_nas.evaluation import constant_guess, evaluate
from fadnet_nas.spec import resolve_spec
from fadnet_nas.supernet.scorer import calibration_batches, recalibrate_bn
from fadnet_nas.training import TrainConfig, Trainer, load_schedule


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--decay", type=float, default=0.99)
    p.add_argument("--every", type=int, default=50)
    p.add_argument("--from-step", type=int, default=600)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    spec = resolve_spec("fadnet-t")
    stages = synthetic_stages("default", 128, 256)
    stages = (*stages[:3], dataclasses.replace(stages[3], weak_texture=0.5))
    train = SyntheticStereo(1000, "train", seed=0, stages=stages)
    val = SyntheticStereo(50, "val", seed=0, transform=EvalTransform(), stages=stages[-1:])
    schedule = load_schedule("synthetic")
    schedule = dataclasses.replace(schedule, ema=args.decay, rounds=tuple(
        dataclasses.replace(r, steps=n, lr_decay_every=n // (k + 1))
        for r, n, k in zip(schedule.rounds, (200, 200, 200, 700), (1, 1, 1, 2))))
    config = TrainConfig(spec=spec, schedule=schedule, out_dir=None, batch_size=4, crop_size=(128, 256), seed=0,
                         val_samples=50, progress=False, report=False, curve_every=args.every, curve_samples=50)
    trainer = Trainer(config, train, val)
    floor = constant_guess(val, "synthetic", spec.max_disp, 50)
    calibration = calibration_batches(SyntheticStereo(1000, "train", seed=0, stages=stages[-1:]), (128, 256), 16, 4)
    point, rows = trainer._curve_point, []

    def ratio(model: torch.nn.Module, recalibrate: bool) -> float:
        model = copy.deepcopy(model)
        if recalibrate:
            recalibrate_bn(model, calibration)
        return round(evaluate(model.eval(), val, "synthetic", "cpu", spec.max_disp, max_samples=50).all.epe / floor.epe, 3)

    def curve_point() -> None:
        point()
        if trainer.position.global_step >= args.from_step:
            # the curve point scored the average (trainer.final_network); trainer.network holds the raw weights
            rows.append({"step": trainer.position.global_step, "raw": ratio(trainer.network, False),
                         "raw_precise_bn": ratio(trainer.network, True),
                         "average": round(trainer.metrics.curve[-1]["val_epe"] / floor.epe, 3),
                         "average_precise_bn": ratio(trainer.final_network, True)})
            print(rows[-1], flush=True)

    trainer._curve_point = curve_point
    started = time.time()
    trainer.run()
    result = {"decay": args.decay, "constant_epe": round(floor.epe, 3), "seconds": round(time.time() - started, 1),
              "rows": rows}
    print(f"constant guess {floor.epe:.3f}; {len(rows)} points; {result['seconds']:.0f} s")
    if args.json:
        write_json(args.json, result)


if __name__ == "__main__":
    main()
