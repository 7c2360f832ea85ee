"""``python -m fadnet_nas.evaluate``: score trained weights on stereo benchmarks.

Prints EPE, D1-all, bad-1/2/3/4 and RMS per data set on ``all`` (valid ground truth) and
``noc`` (non-occluded) pixels, and each data set's headline figure. By default metrics are
computed per image and averaged over images (``--reduction image``); ``--reduction pixel``
pools every scored pixel of the data set.

    python -m fadnet_nas.evaluate --spec spaces/fadnet-t.yaml --weights runs/fadnet-t/final.pth
    python -m fadnet_nas.evaluate --spec S --weights W --data kitti2015:/d/kitti15,eth3d:/d/eth3d --json
"""

from __future__ import annotations

import json
import sys
from typing import Sequence

from . import cli
from .data import DATA_HELP, EvalTransform, SyntheticConfig, build_dataset, parse_data_spec
from .evaluation import EvaluationResult, evaluate
from .inference import load_trained

#: Data sets without a published train/val split are scored whole by default.
WHOLE_BY_DEFAULT = {"middlebury", "middlebury2014", "eth3d"}


def build_parser():  # noqa: ANN201
    p = cli.parser("python -m fadnet_nas.evaluate", __doc__)
    cli.add_spec_argument(p)
    p.add_argument("--weights", required=True, metavar="FILE", help="checkpoint: our final.pth/last.pth or a released FADNet++ .pth")
    p.add_argument("--data", default="synthetic", help=DATA_HELP)
    p.add_argument("--split", choices=["auto", "train", "val", "all"], default="auto",
                   help="which part to score; auto = val, or all for Middlebury and ETH3D")
    p.add_argument("--reduction", choices=["image", "pixel"], default="image",
                   help="average per-image metrics over images, or pool all pixels")
    p.add_argument("--eval-mode", choices=["pad", "resize"], default="pad",
                   help="bring sizes to multiples of 64 by padding (exact pixels) or by resizing (disparity rescaled)")
    p.add_argument("--max-samples", type=int, default=None, help="score only the first N pairs of each data set")
    p.add_argument("--synthetic-size", default="256x512", help="HxW of synthetic pairs")
    cli.add_device_argument(p)
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    return p


def format_table(results: list[EvaluationResult]) -> str:
    head = f"{'data':16} {'pixels':6} {'EPE':>7} {'D1-all':>7} {'bad-1':>7} {'bad-2':>7} {'bad-3':>7} {'bad-4':>7} {'RMS':>7} {'images':>6}"
    lines = [head]
    for r in results:
        for pixels, m in (("all", r.all), ("noc", r.noc)):
            lines.append(f"{r.name:16} {pixels:6} {m.epe:7.3f} {m.d1_all:7.2f} {m.bad_1:7.2f} {m.bad_2:7.2f} "
                         f"{m.bad_3:7.2f} {m.bad_4:7.2f} {m.rms:7.3f} {m.num_images:6d}")
    lines.append("")
    for r in results:
        unit = " px" if r.headline_metric == "epe" else " %"
        lines.append(f"{r.name}: headline {r.headline_metric} on {r.headline_pixels} pixels = {r.headline:.3f}{unit}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    from .train import parse_size

    args = build_parser().parse_args(argv)
    spec = cli.spec_from_args(args.spec)
    device = cli.torch_device(args.device)
    h, w = parse_size(args.synthetic_size)
    sources = parse_data_spec(args.data)
    model = load_trained(spec, args.weights, device)
    results = []
    for source in sources:
        split = args.split if args.split != "auto" else ("all" if source.name in WHOLE_BY_DEFAULT else "val")
        dataset = build_dataset([source], split, EvalTransform(mode=args.eval_mode), SyntheticConfig(h, w))
        results.append(evaluate(model, dataset, source.name, device, spec.max_disp, args.reduction,
                                args.max_samples, progress=not args.json))
    if args.json:
        print(json.dumps([r.to_dict() for r in results], indent=2))
    else:
        print(format_table(results))
    return cli.EXIT_OK


if __name__ == "__main__":
    sys.exit(cli.run(main))
