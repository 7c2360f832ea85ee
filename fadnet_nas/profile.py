"""``python -m fadnet_nas.profile``: measure a device and write its latency profile.

Run it on the target device itself. It times a calibration set of specs (ratio pairs E:D of
one base spec) with ``--backend``/``--precision``: on the eager backends every kernel of their
forwards too, for the kernel-level model of :mod:`fadnet_nas.cost.kernel_model` (``--model auto``);
it also fits the per-layer roofline of :mod:`fadnet_nas.cost.profiles` (the only model of the
compiled and ONNX Runtime backends, or with ``--model roofline``). It then times held-out specs
it did not fit on and reports how well the profile predicts them (MAPE). The profile (models,
runtime, every point with its provenance, fit and held-out errors) is written atomically;
``python -m fadnet_nas.info --device FILE --latency`` then predicts any spec's latency on that
device without it.

Examples::

    python -m fadnet_nas.profile --device cuda --name my-agx -o devices/my-agx.yaml
    python -m fadnet_nas.profile --device cpu --name laptop -o laptop.yaml --height 384 --width 768 --threads 1
    python -m fadnet_nas.profile --device cpu --name laptop-bf16 -o laptop-bf16.yaml --precision bf16
    python -m fadnet_nas.profile --fit-published     # rewrite the built-in paper profiles
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import torch

from . import cli
from .cost import resolve_device
from .cost.calibration import DEFAULT_CALIBRATION, KERNEL_CALIBRATION, format_report, holdout_pairs, parse_ratio_pairs, profile_device
from .cost.profiles import PROFILES
from .deploy.runtime import check_runtime
from .errors import EXIT_OK, UsageError
from .files.names import output_file
from .spec import check_size, padded_size, resolve_spec


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m fadnet_nas.profile", __doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n")[1])
    cli.add_common_arguments(p, spec="fadnet-s", size=(576, 960), size_help="padded to multiples of 64",
                             device="auto", device_help="the local torch device to measure",
                             out="the profile YAML to write (with --fit-published: the folder to write the built-in "
                                 "profiles to; default the package's own)",
                             progress=True, json_output=True)
    cli.add_deprecated_alias(p, "--output", "-o/--out", "out")
    cli.add_deprecated_alias(p, "--output-dir", "-o/--out", "out")
    cli.add_runtime_arguments(p, "the specs are timed (the profile then serves that backend and precision only)")
    p.add_argument("--name", help="profile name (what info --device prints)")
    p.add_argument("--model", choices=["auto", "kernel", "roofline"], default="auto",
                   help="kernel: time every kernel of the calibration forwards and fit one predictor per kernel type "
                        "(eager backends); roofline: the three-number per-layer roofline only; auto: kernel on eager, "
                        "else roofline")
    p.add_argument("--calibration", default=None,
                   help=f"E:D ratio pairs to fit on (default: {KERNEL_CALIBRATION} for the kernel model, "
                        f"{DEFAULT_CALIBRATION} for the roofline)")
    p.add_argument("--threads", type=cli.positive_int, default=None,
                   help="torch threads to time with (default: torch's); the profile records it and is only valid so")
    p.add_argument("--holdout", type=cli.nonneg_int, default=5, help="random held-out E:D pairs to measure and predict (0: none)")
    p.add_argument("--seed", type=cli.seed, default=0, help="seed of the held-out pairs")
    p.add_argument("--warmup", type=cli.nonneg_int, default=3, help="untimed forwards per spec")
    p.add_argument("--repeats", type=cli.positive_int, default=10, help="timed forwards per spec; the median is the point")
    p.add_argument("--balance", type=cli.finite_positive_float, default=None,
                   help="fix the balance P/B (MACs per byte) instead of fitting it")
    p.add_argument("--fit-published", action="store_true",
                   help="instead of measuring: refit the built-in profiles from the FADNet++ paper's runtimes")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    report = cli.Reporter(args.json)
    if args.fit_published:
        from .cost.paper_profiles import write_published_profiles

        folder = Path(args.out) if args.out else PROFILES.folder()
        profiles = write_published_profiles(folder, "python -m fadnet_nas.profile --fit-published")
        for profile in profiles:
            report.say(f"{profile.name:8s} loo errors {' '.join(f'{100 * e:+.1f}%' for e in profile.loo_errors)}"
                       f"  (MAPE {profile.loo_mape:.1f} %) -> {folder / (profile.name + '.yaml')}")
        report.result([p.to_dict() for p in profiles])
        return EXIT_OK
    missing = [opt for opt, value in (("--name", args.name), ("-o/--out", args.out)) if not value]
    if missing:
        raise UsageError(f"{', '.join(missing)}: required to measure a device (or use --fit-published)")
    output_file(args.out)  # before measuring: an unwritable destination fails now
    device = resolve_device(args.device, profiles=False).torch_device
    runtime = check_runtime(args.backend, args.precision, device)
    height, width = padded_size(*check_size(args.height, args.width))
    base = resolve_spec(args.spec)
    kernel_level = args.model == "kernel" or (args.model == "auto" and runtime.backend == "eager")
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    calibration = parse_ratio_pairs(args.calibration or (KERNEL_CALIBRATION if kernel_level else DEFAULT_CALIBRATION))
    if len(calibration) < 2:
        raise UsageError("--calibration: give at least 2 E:D pairs")
    holdout = holdout_pairs(args.holdout, calibration, args.seed)
    command = "python -m fadnet_nas.profile " + " ".join(sys.argv[1:] if argv is None else argv)
    torch.set_grad_enabled(False)
    profile = profile_device(args.name, base, calibration, holdout, height, width, device, args.warmup,
                             args.repeats, args.balance, command, progress=not args.no_progress, runtime=runtime,
                             kernel_level=kernel_level, balance_given="given (--balance)")
    profile.dump(args.out)
    report.say(format_report(profile))
    report.say(f"wrote {args.out}")
    report.result(profile.to_dict())
    return EXIT_OK


console = cli.console(main)

if __name__ == "__main__":
    console()
