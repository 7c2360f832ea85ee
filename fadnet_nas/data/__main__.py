"""``python -m fadnet_nas.data preview``: look at stereo samples as PNG files.

Writes ``NNNN_left.png``, ``NNNN_right.png`` and ``NNNN_disparity.png`` (disparity colourised
with the turbo colour map, scaled to the sample's largest valid disparity; invalid pixels
black) for the first ``--count`` samples of ``--data`` (the synthetic data by default).
Exit status 0 ok, 1 failure, 2 bad usage or input (one ``error: ...`` line on stderr).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from .. import cli
from ..cost.memory import gigabytes, machine_memory_bytes
from ..errors import EXIT_OK, DataError
from ..files.names import output_folder
from .preview import write_preview
from .registry import DATA_HELP, build_dataset, dataset_entry, parse_data_spec
from .sample import SPLITS
from .synthetic import SAMPLE_BYTES_PER_PIXEL, SyntheticConfig, SyntheticStereo, synthetic_stages


def build_parser() -> argparse.ArgumentParser:
    top = cli.parser("python -m fadnet_nas.data", "Stereo data tools. COMMAND --help explains each command.")
    commands = top.add_subparsers(dest="command", metavar="COMMAND", required=True)
    p = commands.add_parser(
        "preview", formatter_class=cli.Formatter, help="write left/right/disparity PNGs of a few samples",
        description="Write NNNN_left.png, NNNN_right.png and NNNN_disparity.png for the first samples of a data set.",
    )
    cli.add_common_arguments(p, size=(256, 512), size_help="of synthetic samples (synthetic data only)",
                             out="folder to write into (created if missing)", out_required=True, json_output=True)
    p.add_argument("--count", type=cli.positive_int, default=4, help="number of samples to write")
    p.add_argument("--data", default="synthetic", metavar="NAME:PATH", help=DATA_HELP)
    p.add_argument("--split", default="train", choices=SPLITS, help="which split of the data set to preview")
    p.add_argument("--max-disp", type=cli.finite_positive_float, default=None,
                   help="largest synthetic disparity in pixels; default min(width/4, 64)")
    p.add_argument("--seed", type=cli.seed, default=0, help="synthetic seed: the same seed gives the same samples")
    p.add_argument("--clean", action="store_true", help="synthetic views without the per-camera gain/bias/gamma/noise")
    p.add_argument("--round", type=cli.int_range(1, 4), default=None, metavar="N",
                   help="synthetic: the scenes of training round N (1-4) of the preset's curriculum; default: the last, "
                        "the one validated on")
    return top


def _preview(args: argparse.Namespace) -> int:
    sources = parse_data_spec(args.data)
    preset = dataset_entry(sources[0].name).preset if len(sources) == 1 else None
    if args.round is not None and preset is None:
        raise DataError(f"--round: only for one synthetic data set, not --data {args.data}")
    if preset is not None:
        need, have = args.height * args.width * SAMPLE_BYTES_PER_PIXEL, machine_memory_bytes("cpu")
        if have is not None and need > have:
            raise DataError(f"--height/--width: a synthetic sample at {args.height}x{args.width} holds at least "
                            f"{gigabytes(need)} (two RGB views and a disparity map), more than the {gigabytes(have)} "
                            "of this machine")
    overrides = {k: v for k, v in (("max_disp", args.max_disp), ("photometric", 0.0 if args.clean else None)) if v is not None}
    try:
        if preset is not None:  # the preset's scenes, with the options above applied to every stage
            stages = synthetic_stages(preset, args.height, args.width, **overrides)
            dataset = SyntheticStereo(sources[0].count, args.split, args.seed, stages=stages)
            dataset = dataset.for_round(args.round - 1) if args.round is not None else dataset
        else:
            dataset = build_dataset(sources, args.split, synthetic=SyntheticConfig(args.height, args.width), seed=args.seed)
    except ValueError as exc:
        raise DataError(f"--height/--width/--max-disp: {exc}") from None
    out = output_folder(Path(args.out))
    report = cli.Reporter(args.json)
    written = []
    for index in range(min(args.count, len(dataset))):
        sample = dataset[index]
        paths = write_preview(sample, out, f"{index:04d}")
        report.say(f"{sample.name}: {' '.join(str(p) for p in paths)}")
        written.append({"sample": sample.name, "files": [str(p) for p in paths]})
    report.result(written)
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return _preview(args)


console = cli.console(main)

if __name__ == "__main__":
    console()
