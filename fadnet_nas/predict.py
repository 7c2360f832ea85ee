"""``python -m fadnet_nas.predict``: disparity of your own stereo pair.

    python -m fadnet_nas.predict --spec spaces/fadnet-t.yaml --weights runs/fadnet-t/final.pth \\
        left.png right.png -o disparity.png --pfm disparity.pfm

Any size is accepted (padded to multiples of 64, run, cropped back). Writes a colourised PNG
and, with ``--pfm``, the raw disparities in pixels (``--png16`` adds a KITTI-style 16-bit PNG,
disparity x 256).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from . import cli
from .data import write_pfm
from .data.decode import read_rgb
from .data.transforms import normalize_image
from .errors import DataError
from .inference import load_trained
from .model.padding import run_padded
from .visualize import colorize_disparity, write_png


def build_parser():  # noqa: ANN201
    p = cli.parser("python -m fadnet_nas.predict", __doc__)
    cli.add_spec_argument(p)
    p.add_argument("--weights", required=True, metavar="FILE", help="checkpoint to load")
    p.add_argument("left", help="left image (any format OpenCV reads)")
    p.add_argument("right", help="right image, same size as the left")
    p.add_argument("-o", "--out", required=True, help="colourised disparity PNG to write")
    p.add_argument("--pfm", default=None, help="also write the raw disparity as PFM")
    p.add_argument("--png16", default=None, help="also write a KITTI-style uint16 PNG (disparity x 256)")
    p.add_argument("--max-disp-colour", type=float, default=None, help="disparity mapped to the top colour; default: the image's largest")
    cli.add_device_argument(p)
    return p


def predict_pair(model: torch.nn.Module, left: np.ndarray, right: np.ndarray, device: torch.device) -> np.ndarray:
    """Disparity ``(H, W)`` in pixels for RGB 0..255 views of any (equal) size."""
    left_t = normalize_image(left).unsqueeze(0).to(device)
    right_t = normalize_image(right).unsqueeze(0).to(device)
    with torch.inference_mode():
        return run_padded(model, left_t, right_t)[0, 0].float().cpu().numpy()


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    spec = cli.spec_from_args(args.spec)
    device = cli.torch_device(args.device)
    left, right = read_rgb(Path(args.left)), read_rgb(Path(args.right))
    if left.shape != right.shape:
        raise DataError(f"{args.right}: is {right.shape[1]}x{right.shape[0]} but {args.left} is {left.shape[1]}x{left.shape[0]}")
    for out in (args.out, args.pfm, args.png16):
        if out is not None and Path(out).is_dir():
            raise DataError(f"{out}: is a folder; give a file name")
    model = load_trained(spec, args.weights, device)
    disparity = predict_pair(model, left, right, device)
    write_png(args.out, colorize_disparity(disparity, max_disp=args.max_disp_colour))
    if args.pfm:
        write_pfm(args.pfm, disparity)
    if args.png16:
        write_png(args.png16, np.clip(disparity * 256.0, 0, 65535).round().astype(np.uint16))
    print(f"disparity {disparity.shape[1]}x{disparity.shape[0]}: min {disparity.min():.2f}, "
          f"median {np.median(disparity):.2f}, max {disparity.max():.2f} px -> {args.out}")
    return cli.EXIT_OK


if __name__ == "__main__":
    sys.exit(cli.run(main))
