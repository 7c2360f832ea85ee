"""How fast a spec's siamese features learn to match when told to directly: the floor under "matching early".

The full network reaches its correlation's features only through the decoders that read the volume.
This benchmark trains the feature extractor alone (``extract_network``, the layers up to the
correlation) with the matching loss (:func:`fadnet_nas.training.matching_loss`) as its only loss, on
the synthetic curriculum's round-1 scenes, batch 4 (``--batch``), at 128x256, and reports every ``--every`` steps the
error of the correlation's argmax (displacement steps of ``2**level`` pixels, over the displacements
the data can have) against the ground truth pooled to the correlation's scale, on 8 validation pairs
of round 1's scenes and 8 of round 4's (the validated ones), beside the constant guess on the same
pixels. A step costs a tenth of a full training step, so this says in seconds how many steps the
features need at best: a full run cannot match before its features do.

    python benchmarks/bench_feature_matching.py --lrs 2e-3,1e-2 --seeds 0,1,2 --steps 300
    python benchmarks/bench_feature_matching.py --normalize channels   # the correlation standardised over channels
    python benchmarks/bench_feature_matching.py --table
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _batch(stage, indices, split: str = "train"):
    import torch

    from fadnet_nas.data.synthetic import generate_sample
    from fadnet_nas.data.transforms import normalize_image

    samples = [generate_sample(i, 0, stage, split) for i in indices]
    left = torch.stack([normalize_image(s.left) for s in samples])
    right = torch.stack([normalize_image(s.right) for s in samples])
    disparity = torch.stack([torch.from_numpy(s.disparity) for s in samples])[:, None]
    return left, right, disparity, torch.ones_like(disparity, dtype=torch.bool)


def _volume(model, left, right):
    from fadnet_nas.model.correlation import correlation, standardise_channels

    name = model.extract_network.skip_names[model.cunet.level]
    features = [model.extract_network(view)[name] for view in (left, right)]
    if model.cunet.normalize:  # correlation.normalize: channels, as RB-NetC computes it
        features = [standardise_channels(f) for f in features]
    return correlation(*features, model.cunet.displacements)


def _argmax_error(volume, disparity, valid, stride: int, max_disp: float) -> tuple[float, float]:
    """(the argmax's mean error, the constant guess's: the median of the same pixels), in pixels."""
    import torch

    from fadnet_nas.training.losses import pool_ground_truth

    gt, ok = pool_ground_truth(disparity, valid, stride)
    count = min(volume.shape[1], int(math.ceil(max_disp / stride)) + 1)
    guess = volume[:, :count].argmax(1, keepdim=True).float() * stride
    columns = torch.arange(volume.shape[3]).view(1, 1, 1, -1) * stride
    mask = ok & (gt > 0) & (gt < max_disp) & (gt <= columns)
    return float((guess - gt).abs()[mask].mean()), float((gt[mask] - gt[mask].median()).abs().mean())


def _child(spec_name: str, lr: float, seed: int, steps: int, every: int, batch: int, normalize: str) -> None:
    import torch

    from fadnet_nas import build_model, variant
    from fadnet_nas.data.synthetic import synthetic_stages
    from fadnet_nas.training.losses import matching_loss

    torch.set_num_threads(1)
    spec = variant(spec_name)
    if normalize != "none":
        spec = spec.replace(correlation={"normalize": normalize})
    torch.manual_seed(seed)
    model = build_model(spec).train()
    stride = 2 ** spec.correlation_level
    stages = synthetic_stages("default", 128, 256)
    max_disp = stages[-1].resolved_max_disp
    vals = [_batch(stages[0], range(8), "val"), _batch(stages[-1], range(8), "val")]

    def point(step: int) -> None:
        with torch.no_grad():
            errors = [_argmax_error(_volume(model, *b[:2]), b[2], b[3], stride, max_disp) for b in vals]
        print(json.dumps({"step": step, "round1": errors[0][0], "round1_constant": errors[0][1],
                          "round4": errors[1][0], "round4_constant": errors[1][1]}), flush=True)

    point(0)
    optimizer = torch.optim.Adam(model.extract_network.parameters(), lr=lr, amsgrad=True)
    for step in range(steps):
        first = batch * step + 10_000 * seed  # (seeds apart by more than a run of 600 steps of 16 pairs)
        left, right, disparity, valid = _batch(stages[0], range(first, first + batch))
        loss = matching_loss(_volume(model, left, right), disparity, valid, stride, spec.max_disp)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if (step + 1) % every == 0:
            point(step + 1)


def table(results: dict, steps: list[int]) -> str:
    lines = ["| spec | lr | seeds | " + " | ".join(f"step {s}: round 1 / round 4" for s in steps) + " |",
             "|" + "---|" * (3 + len(steps))]
    for key, runs in results.items():
        spec, lr = key.split("@")
        cells = []
        for step in steps:
            at = [next((p for p in run["points"] if p["step"] == step), None) for run in runs]
            at = [p for p in at if p]
            if not at:
                cells.append("-")
                continue
            r1 = sorted(p["round1"] / p["round1_constant"] for p in at)
            r4 = sorted(p["round4"] / p["round4_constant"] for p in at)
            cells.append(f"{r1[len(r1) // 2]:.2f} ({r1[0]:.2f}-{r1[-1]:.2f}) / {r4[len(r4) // 2]:.2f} ({r4[0]:.2f}-{r4[-1]:.2f})")
        lines.append(f"| {spec} | {lr} | {len(runs)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--specs", default="fadnet-t")
    p.add_argument("--lrs", default="2e-3,1e-2")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--every", type=int, default=50)
    p.add_argument("--batch", type=int, default=4, help="training pairs a step (the runs' key gets /bBATCH when not 4)")
    p.add_argument("--normalize", default="none", choices=("none", "channels"),
                   help="the spec's correlation.normalize (the runs' key gets /channels when set)")
    p.add_argument("--jobs", type=int, default=2, help="runs at once, one thread each")
    p.add_argument("--results", default="benchmarks/results/feature_matching.json")
    p.add_argument("--table-steps", default="0,100,300")
    p.add_argument("--table", action="store_true")
    p.add_argument("--child", nargs=7, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        _child(args.child[0], float(args.child[1]), int(args.child[2]), int(args.child[3]), int(args.child[4]), int(args.child[5]),
               args.child[6])
        return
    path = Path(args.results)
    results = json.loads(path.read_text()) if path.is_file() else {}
    if not args.table:
        jobs = [(s, lr, seed) for s in args.specs.split(",") for lr in args.lrs.split(",") for seed in args.seeds.split(",")]
        done: dict[tuple, list] = {}
        active: list = []
        while jobs or active:
            while jobs and len(active) < args.jobs:
                spec, lr, seed = jobs.pop(0)
                command = [sys.executable, __file__, "--child", spec, lr, seed, str(args.steps), str(args.every), str(args.batch),
                           args.normalize]
                active.append(((spec, lr, seed), subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, text=True,
                                                                  env={**os.environ, "OMP_NUM_THREADS": "1"})))
            key, process = active.pop(0)
            out, _ = process.communicate()
            if process.returncode:
                sys.exit(f"run {key} failed")
            done[key] = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
        for (spec, lr, seed), points in sorted(done.items()):
            key = f"{spec}@{lr}" + (f"/b{args.batch}" if args.batch != 4 else "")
            key += f"/{args.normalize}" if args.normalize != "none" else ""
            runs = [r for r in results.get(key, []) if r["seed"] != int(seed)]
            results[key] = sorted([*runs, {"seed": int(seed), "steps": args.steps, "points": points}],
                                             key=lambda r: r["seed"])
        path.write_text(json.dumps(results, indent=1) + "\n")
    print(table(results, [int(s) for s in args.table_steps.split(",")]))


if __name__ == "__main__":
    main()
