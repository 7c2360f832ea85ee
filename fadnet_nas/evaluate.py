"""``python -m fadnet_nas.evaluate``: score trained weights on stereo benchmarks.

Prints EPE, D1-all, bad-1/2/3/4 and RMS per data set on ``all`` (valid ground truth) and
``noc`` (non-occluded) pixels, and each data set's headline figure. By default metrics are
computed per image and averaged over images (``--reduction image``); ``--reduction pixel``
pools every scored pixel of the data set.

    python -m fadnet_nas.evaluate --spec spaces/fadnet-t.yaml --weights runs/fadnet-t/final.pth
    python -m fadnet_nas.evaluate --spec S --weights W --data kitti2015:/d/kitti15,eth3d:/d/eth3d --json
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from . import cli
from .cost import resolve_device
from .cost.memory import memory_problem
from .data import DATA_HELP, EvalTransform, SyntheticConfig, build_dataset, dataset_entry, parse_data_spec
from .deploy.runtime import DEFAULT_RUNTIME, check_runtime, prepare
from .errors import EXIT_OK, UsageError
from .evaluation import evaluate, format_results, require_scored_pixels
from .model.inference import load_trained
from .spec import check_size, resolve_spec


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m fadnet_nas.evaluate", __doc__)
    cli.add_common_arguments(p, spec=True, size=(256, 512), size_help="of the synthetic pairs (multiples of 64)",
                             device="auto", progress=True, json_output=True)
    cli.add_deprecated_alias(p, "--synthetic-size", "--height H --width W", "synthetic_size")
    cli.add_runtime_arguments(p)
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="UNSAFE: load --weights even if it holds arbitrary Python objects (loading such a file can run "
                        "code); only for files whose source you trust")
    p.add_argument("--weights", required=True, metavar="FILE", help="checkpoint: our final.pth/last.pth or a released FADNet++ .pth")
    p.add_argument("--data", default="synthetic", help=DATA_HELP)
    p.add_argument("--split", choices=["auto", "train", "val", "all"], default="auto",
                   help="which part to score; auto = the data set's default (val, or all for Middlebury and ETH3D)")
    p.add_argument("--reduction", choices=["image", "pixel"], default="image",
                   help="average per-image metrics over images, or pool all pixels")
    p.add_argument("--eval-mode", choices=["pad", "resize"], default="pad",
                   help="bring sizes to multiples of 64 by padding (exact pixels) or by resizing (disparity rescaled)")
    p.add_argument("--max-samples", type=cli.positive_int, default=None, help="score only the first N pairs of each data set")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    size_field = "size"
    if getattr(args, "synthetic_size", None):
        size_field = "synthetic size"
        args.height, args.width = cli.parse_size(args.synthetic_size, "--synthetic-size")
    spec = resolve_spec(args.spec)
    device = resolve_device(args.device, profiles=False).torch_device
    h, w = check_size(args.height, args.width, size_field, exact=True)
    sources = parse_data_spec(args.data)
    synthetic = any(dataset_entry(s.name).preset is not None for s in sources)
    # other data come in their files' own sizes, known only when read: the weights at least must fit
    problem = memory_problem(spec, *((h, w) if synthetic else (64, 64)), 1, device, "scoring")
    if problem:
        raise UsageError(f"{cli.flag_of(size_field) if synthetic else '--spec'}: {problem}")
    runtime = check_runtime(args.backend, args.precision, device)
    model = prepare(load_trained(spec, args.weights, device, trust=args.trust_checkpoint), runtime, device)
    results = []
    for source in sources:
        split = args.split if args.split != "auto" else dataset_entry(source.name).eval_split
        dataset = build_dataset([source], split, EvalTransform(mode=args.eval_mode), SyntheticConfig(h, w))
        result = evaluate(model, dataset, source.name, device, spec.max_disp, args.reduction, args.max_samples,
                          progress=not (args.json or args.no_progress))
        results.append(require_scored_pixels(result, spec.max_disp))  # (NaN metrics would read as a score)
    report = cli.Reporter(args.json)
    if runtime != DEFAULT_RUNTIME:
        report.say(f"run with --backend {runtime.backend} --precision {runtime.precision}")
    report.say(format_results(results))
    report.result([{**r.to_dict(), **runtime.to_dict()} for r in results])
    return EXIT_OK


console = cli.console(main)

if __name__ == "__main__":
    console()
