"""``python -m fadnet_nas.info``: what a spec costs — parameters, MACs, activations, latency.

Examples::

    python -m fadnet_nas.info --spec spaces/fadnet-s.yaml
    python -m fadnet_nas.info --spec fadnet-t --height 384 --width 768 --latency --json
    python -m fadnet_nas.info --spec fadnet-s --device agx --latency     # predicted by a device profile

``--device`` is a local torch device (latency is measured) or a device profile: a built-in name
(rtx2070, p40, t4, v100, tx2, agx) or a profile file (latency is predicted by the profile's
model, see :mod:`fadnet_nas.cost.profiles`).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import torch

from . import cli
from .cost import resolve_device
from .cost.memory import memory_problem
from .cost.summary import format_summary, summarize
from .deploy.runtime import check_runtime
from .errors import EXIT_OK, UsageError
from .spec import check_size, dumps_spec, resolve_spec


def build_parser() -> argparse.ArgumentParser:
    p = cli.parser("python -m fadnet_nas.info", __doc__.split("\n\n")[0])
    cli.add_common_arguments(p, spec=True, size=(576, 960), size_help="other sizes than multiples of 64 are padded",
                             device="auto", profiles=True, device_help="where latency is measured or predicted",
                             json_output=True)
    p.add_argument("--latency", action="store_true",
                   help="also give the eval-mode latency on --device (measured on a torch device, predicted by a profile)")
    cli.add_runtime_arguments(p, "the latency is measured (a profile must have been measured the same way)")
    p.add_argument("--warmup", type=cli.nonneg_int, default=3, help="untimed forwards before timing")
    p.add_argument("--repeats", type=cli.positive_int, default=10, help="timed forwards; the median is reported")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    torch.set_grad_enabled(False)
    spec = resolve_spec(args.spec)
    check_size(args.height, args.width)
    target = resolve_device(args.device) if args.latency else None
    if target is not None and not target.is_profile:
        problem = memory_problem(spec, args.height, args.width, 1, target.torch_device, "measuring the latency")
        if problem:
            raise UsageError(f"--height/--width: {problem}; measure at a smaller size, or predict it with a device "
                             "profile (--device agx, or a profile .yaml)")
    runtime = check_runtime(args.backend, args.precision, target.torch_device if target else None)
    info = summarize(spec, args.height, args.width, target, args.warmup, args.repeats, spec_source=args.spec,
                     runtime=runtime)
    report = cli.Reporter(args.json)
    if args.json:
        report.result(info)
    else:
        report.say(format_summary(info, dumps_spec(spec)))
    return EXIT_OK


console = cli.console(main)

if __name__ == "__main__":
    console()
