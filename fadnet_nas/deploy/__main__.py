"""``python -m fadnet_nas.deploy``: export a spec (and its trained weights) for deployment.

    python -m fadnet_nas.deploy --spec studies/best.yaml --weights runs/best/final.pth --format onnx -o best.onnx
    python -m fadnet_nas.deploy --spec fadnet-t --height 384 --width 768 --format onnx -o fadnet-t-384x768.onnx

Writes an ONNX model (opset 17, BatchNorm folded, no custom operators; see
:mod:`fadnet_nas.deploy.onnx`) for one input size, checks it with ``onnx.checker`` and, unless
``--no-verify``, runs it in ONNX Runtime on a random pair and compares with PyTorch. Without
``--weights`` the model has random weights (for timing and engine building only).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import torch

from .. import cli
from ..cost.memory import memory_problem
from ..errors import EXIT_OK, UsageError, VerificationError
from ..files.names import output_file
from ..model import build_model
from ..model.inference import load_trained
from ..spec import check_size, resolve_spec
from .onnx import EXPORT_PRECISIONS, OPSET, export_onnx, ort_session
from .runtime import onnxruntime_available

#: the largest difference from PyTorch's output, relative to its largest magnitude, that --verify accepts (fp32)
TOLERANCE = 1e-4


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m fadnet_nas.deploy", __doc__)
    cli.add_common_arguments(p, spec=True, size=(576, 960), size_help="the fixed input size of the export (multiples of 64)",
                             out="the model file to write", out_required=True, json_output=True)
    p.add_argument("--weights", default=None, metavar="FILE", help="checkpoint to export (default: random weights)")
    p.add_argument("--trust-checkpoint", action="store_true",
                   help="UNSAFE: load --weights even if it holds arbitrary Python objects (loading such a file can run code)")
    p.add_argument("--format", choices=["onnx"], default="onnx", help="what to write")
    p.add_argument("--precision", choices=EXPORT_PRECISIONS, default="fp32",
                   help="the graph's float type (for TensorRT, export fp32 and let trtexec --fp16 choose)")
    p.add_argument("--batch", type=cli.positive_int, default=1, help="batch size of the export")
    p.add_argument("--no-verify", action="store_true", help="skip the ONNX Runtime check against PyTorch")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not onnxruntime_available():
        raise UsageError("--format onnx: needs the onnx extra (pip install 'fadnet-nas[onnx]')")
    spec = resolve_spec(args.spec)
    height, width = check_size(args.height, args.width, exact=True)
    problem = memory_problem(spec, height, width, args.batch, "cpu", "exporting")  # (export traces a real forward)
    if problem:
        raise UsageError(f"--height/--width/--batch: {problem}; export at a smaller size or batch")
    output_file(args.out)
    torch.set_grad_enabled(False)
    model = load_trained(spec, args.weights, torch.device("cpu"), trust=args.trust_checkpoint) if args.weights \
        else build_model(spec).eval()
    start = time.perf_counter()
    export_onnx(model, args.out, height, width, batch=args.batch, precision=args.precision)
    seconds = time.perf_counter() - start
    report = cli.Reporter(args.json)
    result = {"path": str(args.out), "format": "onnx", "opset": OPSET, "precision": args.precision, "height": height,
              "width": width, "batch": args.batch, "spec_hash": spec.content_hash, "export_s": seconds}
    report.say(f"wrote {args.out}: ONNX opset {OPSET}, {args.precision}, {args.batch}x3x{height}x{width}, BatchNorm folded "
               f"({seconds:.1f} s); onnx.checker accepts it")
    if not args.no_verify:
        generator = torch.Generator().manual_seed(0)
        left = torch.randn(args.batch, spec.input_channels, height, width, generator=generator)
        right = torch.randn(args.batch, spec.input_channels, height, width, generator=generator)
        reference = model.float()(left, right)
        dtype = "float16" if args.precision == "fp16" else "float32"
        out = torch.from_numpy(ort_session(args.out).run(None, {"left": left.numpy().astype(dtype),
                                                                 "right": right.numpy().astype(dtype)})[0]).float()
        # NaN compares false with any tolerance: outputs that are not finite fail the check on their own
        broken = {who: int((~torch.isfinite(t)).sum()) for who, t in (("PyTorch", reference), ("ONNX Runtime", out))}
        if any(broken.values()):
            counts = ", ".join(f"{who}: {n} values" for who, n in broken.items() if n)
            raise VerificationError(f"{args.out}: the model's output is not finite ({counts} of {out.numel()} are NaN "
                                    "or infinite); are the weights finite? (the file is written)")
        diff = float((out - reference).abs().max() / reference.abs().max().clamp_min(1e-12))
        result["max_rel_diff_vs_pytorch"] = diff
        verdict = "within" if diff <= TOLERANCE else "OUTSIDE"
        report.say(f"ONNX Runtime vs PyTorch: largest difference {diff:.1e} of the largest output ({verdict} {TOLERANCE:g}"
                   f"{'; fp16 is expected to be outside' if args.precision == 'fp16' else ''})")
        if args.precision == "fp32" and diff > TOLERANCE:
            raise VerificationError(f"{args.out}: ONNX Runtime's output differs from PyTorch's by {diff:.1e} (> {TOLERANCE:g})")
    report.result(result)
    return EXIT_OK


console = cli.console(main)

if __name__ == "__main__":
    console()
