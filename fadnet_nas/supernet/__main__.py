"""``python -m fadnet_nas.supernet``: train a weight-sharing supernet, then score subnets of it.

Examples::

    python -m fadnet_nas.supernet --budget-ms 66 --target agx        # the pairs that could meet 66 ms on AGX
    python -m fadnet_nas.supernet --max-ratios 4,4                    # every (E, D) up to (4, 4)
    python -m fadnet_nas.supernet --max-ratios 4,4 --score fadnet-t,fadnet-s   # and score two specs of it
    torchrun --nproc_per_node 2 -m fadnet_nas.supernet --max-ratios 4,4      # DDP

The supernet is trained into ``<--root>/<hash>`` (a run folder: checkpoints, metrics, learning
curve), where ``search --accuracy supernet`` finds and reuses it; run the same command again to
resume an interrupted training.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

import torch.distributed as dist

from .. import cli
from ..cost import resolve_device
from ..errors import EXIT_INTERRUPTED, EXIT_OK, UsageError
from ..search.accuracy import SCORE_SAMPLES, SupernetAccuracy, pairs_up_to, supernet_pairs
from ..spec import check_size, load_space, load_spec, resolve_spec
from ..spec.space import DEFAULT_SPACE, resolve_space_path
from .store import DEFAULT_ROOT, SupernetSettings, supernet_amp, train_supernet
from .training import Sandwich


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m fadnet_nas.supernet", __doc__)
    cli.add_common_arguments(p, size=(576, 960), size_help="the resolution --budget-ms is priced at", progress=True,
                             json_output=True)
    p.add_argument("--space", default=DEFAULT_SPACE, metavar="FILE", help=f"search space whose pairs it covers ({DEFAULT_SPACE})")
    cover = p.add_mutually_exclusive_group(required=True)
    cover.add_argument("--budget-ms", type=cli.finite_positive_float,
                       help="cover the pairs of the space that could meet this latency on --target")
    p.add_argument("--target", default="agx",
                   help="device or profile --budget-ms is priced on (as search --device; default agx)")
    p.add_argument("--data", default="synthetic", help="training data (as train --data; default: the embedded synthetic set)")
    p.add_argument("--train-height", type=cli.pixels, default=SupernetSettings.crop[0], help="training crop height")
    p.add_argument("--train-width", type=cli.pixels, default=SupernetSettings.crop[1], help="training crop width")
    p.add_argument("--batch-size", type=cli.positive_int, default=SupernetSettings.batch_size, help="samples per step per process")
    cli.add_supernet_arguments(p, cover=cover, root_default=str(DEFAULT_ROOT))
    p.add_argument("--score", default=None, metavar="SPEC[,SPEC...]",
                   help="after training, score these specs (files or variant names) as the search would")
    return p


def _pairs(args: argparse.Namespace) -> tuple[list[tuple[int, int]], object]:
    space = load_space(resolve_space_path(args.space))
    base = load_spec(space.base)
    if args.max_ratios:
        pairs = pairs_up_to(space, base, args.max_ratios, "max ratios")
    else:
        pairs = supernet_pairs(space, base, resolve_device(args.target, what="target device"), args.budget_ms,
                               args.height, args.width)
    if not pairs:
        raise UsageError("no pair of the space " + (f"up to {args.max_ratios}" if args.max_ratios else
                         f"could meet {args.budget_ms:g} ms on {args.target}") + ": nothing to cover")
    return pairs, base


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    crop = check_size(args.train_height, args.train_width, "training crop", exact=True)
    specs = [resolve_spec(name) for name in args.score.split(",")] if args.score else []
    pairs, base = _pairs(args)
    device = str(resolve_device(args.device, profiles=False).torch_device)
    settings = SupernetSettings(base, tuple(pairs), data=args.data, schedule=args.schedule, steps=args.steps, crop=crop,
                                batch_size=args.batch_size, seed=args.seed,
                                sandwich=Sandwich(args.random_subnets, args.distill, args.warmup, args.upper),
                                input_scaling=args.input_scaling, amp=supernet_amp(args.amp, device),
                                grad_clip=args.grad_clip)
    world_size, rank = int(os.environ.get("WORLD_SIZE", "1")), int(os.environ.get("RANK", "0"))
    if world_size > 1:
        if device.startswith("cuda"):
            device = f"cuda:{os.environ.get('LOCAL_RANK', '0')}"
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    report = cli.Reporter(args.json)
    e, d = settings.widest
    if rank == 0:
        report.say(f"supernet {settings.content_hash}: {len(pairs)} pairs, widths up to E={e} D={d}, {args.steps} steps, "
                   f"sandwich: largest + smallest + {args.random_subnets} random, distill {args.distill:g}; "
                   f"folder {args.root}/{settings.content_hash}")
    try:
        trained = train_supernet(settings, args.root, device, progress=not args.no_progress, rank=rank,
                                 world_size=world_size)
    except KeyboardInterrupt:
        if rank == 0:
            print("interrupted: checkpoint saved; run the same command again to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if world_size > 1 and dist.is_initialized():
            dist.destroy_process_group()
    if trained is None:
        return EXIT_OK
    scores = []
    if specs:
        estimate = SupernetAccuracy(trained, device, args.score_samples or SCORE_SAMPLES)
        for spec in specs:
            if not estimate.covers(spec):
                raise UsageError(f"--score: {spec.name} (E={spec.encoder_ratio} D={spec.decoder_ratio}) is not a subnet "
                                 f"of the supernet: wider than it (E <= {e}, D <= {d}) or on another base spec")
        scorer = estimate.scorer
        for spec in specs:
            scores.append({"spec": spec.name, "encoder_ratio": spec.encoder_ratio, "decoder_ratio": spec.decoder_ratio,
                           "epe": scorer.score_ratios(spec.encoder_ratio, spec.decoder_ratio)})
    lines = [f"supernet {trained.content_hash} in {trained.folder}"]
    lines += [f"  {s['spec']:>16} E={s['encoder_ratio']:<2} D={s['decoder_ratio']:<2} EPE {s['epe']:.3f}" for s in scores]
    report.report(lines, {"hash": trained.content_hash, "folder": str(trained.folder), "scores": scores,
                          "settings": settings.to_dict()})
    return EXIT_OK


console = cli.console(main)

if __name__ == "__main__":
    console()
