"""``python -m fadnet_nas.predict``: disparity of your own stereo pair.

    python -m fadnet_nas.predict --spec spaces/fadnet-t.yaml --weights runs/fadnet-t/final.pth \\
        left.png right.png -o disparity.png --pfm disparity.pfm

Any size is accepted (padded to multiples of 64, run, cropped back). ``--height/--width`` run the
network at another resolution instead: the views are resized, and the disparity is resized back
and rescaled to the original pixels. Writes a colourised PNG and, with ``--pfm``, the raw
disparities in pixels (``--png16`` adds a KITTI-style 16-bit PNG, disparity x 256).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from . import cli
from .cost import resolve_device
from .cost.memory import memory_problem
from .data import write_pfm
from .data.decode import read_rgb
from .deploy.runtime import check_runtime, prepare
from .errors import EXIT_OK, DataError, UsageError
from .evaluation import colorize_disparity, write_png
from .files.names import output_file
from .model.inference import load_trained, predict_pair
from .spec import check_size, padded_size, resolve_spec

#: The default bound on the pixels predict runs the network on: 6 MP (a Middlebury full-size pair).
MAX_PIXELS = 6e6


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m fadnet_nas.predict", __doc__)
    cli.add_common_arguments(p, spec=True, size=(None, None),
                             size_help="run the network at this size instead of the images' own (both or neither)",
                             device="auto", out="colourised disparity PNG to write", out_required=True,
                             json_output=True)
    cli.add_runtime_arguments(p)
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="UNSAFE: load --weights even if it holds arbitrary Python objects (loading such a file can run "
                        "code); only for files whose source you trust")
    p.add_argument("--weights", required=True, metavar="FILE", help="checkpoint to load")
    p.add_argument("left", help="left image (any format OpenCV reads)")
    p.add_argument("right", help="right image, same size as the left")
    p.add_argument("--pfm", default=None, help="also write the raw disparity as PFM")
    p.add_argument("--png16", default=None, help="also write a KITTI-style uint16 PNG (disparity x 256)")
    p.add_argument("--max-disp-colour", type=cli.finite_positive_float, default=None,
                   help="disparity mapped to the top colour; default: the image's largest")
    p.add_argument("--max-pixels", type=cli.nonneg_float, default=MAX_PIXELS,
                   help="refuse to run the network on more pixels than this (padded size), since memory grows with "
                        "it (FADNet-S needs about 5 GB at 12 MP); 0 lifts the bound")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    spec = resolve_spec(args.spec)
    device = resolve_device(args.device, profiles=False).torch_device
    size = None
    if (args.height is None) != (args.width is None):
        raise UsageError("--height/--width: give both or neither")
    if args.height is not None:
        size = check_size(args.height, args.width)
    for what, out in (("output", args.out), ("PFM output", args.pfm), ("PNG16 output", args.png16)):
        if out is not None:
            output_file(out, what)
    left, right = read_rgb(Path(args.left)), read_rgb(Path(args.right))
    if left.shape != right.shape:
        raise DataError(f"{args.right}: is {right.shape[1]}x{right.shape[0]} but {args.left} is {left.shape[1]}x{left.shape[0]}")
    run_h, run_w = padded_size(*(size or left.shape[:2]))
    if args.max_pixels and run_h * run_w > args.max_pixels:
        raise UsageError(f"{args.left}: running at {run_w}x{run_h} is {run_h * run_w / 1e6:.1f} MP, more than --max-pixels "
                         f"{args.max_pixels / 1e6:.1f} MP; run smaller with --height/--width, or lift the bound with "
                         "--max-pixels 0")
    problem = memory_problem(spec, run_h, run_w, 1, device, "running the network")
    if problem:
        raise UsageError(f"{args.left}: {problem}; run smaller with --height/--width")
    runtime = check_runtime(args.backend, args.precision, device)
    model = prepare(load_trained(spec, args.weights, device, trust=args.trust_checkpoint), runtime, device)
    disparity = predict_pair(model, left, right, device, size)
    write_png(args.out, colorize_disparity(disparity, max_disp=args.max_disp_colour))
    written = [args.out]
    if args.pfm:
        write_pfm(args.pfm, disparity)
        written.append(args.pfm)
    if args.png16:
        write_png(args.png16, np.clip(disparity * 256.0, 0, 65535).round().astype(np.uint16))
        written.append(args.png16)
    report = cli.Reporter(args.json)
    report.say(f"disparity {disparity.shape[1]}x{disparity.shape[0]}: min {disparity.min():.2f}, "
               f"median {np.median(disparity):.2f}, max {disparity.max():.2f} px -> {args.out}")
    report.result({"height": int(disparity.shape[0]), "width": int(disparity.shape[1]),
                   "run_size": list(size) if size else [int(disparity.shape[0]), int(disparity.shape[1])],
                   "min_px": float(disparity.min()), "median_px": float(np.median(disparity)),
                   "max_px": float(disparity.max()), "written": written})
    return EXIT_OK


console = cli.console(main)

if __name__ == "__main__":
    console()
