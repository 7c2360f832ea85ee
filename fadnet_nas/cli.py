"""What every ``python -m fadnet_nas.<verb>`` shares: options defined once, errors as one line.

Exit status: 0 ok, 1 failure while running, 2 bad usage or bad input (argparse's own usage
errors are 2 as well). A :class:`~fadnet_nas.errors.FadnetError` becomes ``error: <message>``
on stderr with no traceback.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Sequence

import torch

from .errors import FadnetError
from .spec import Spec
from .variants import resolve_spec

EXIT_OK, EXIT_FAILURE, EXIT_BAD_INPUT = 0, 1, 2


class Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows defaults in --help and keeps the description's line breaks."""


def parser(prog: str, description: str) -> argparse.ArgumentParser:
    return argparse.ArgumentParser(prog=prog, description=description, formatter_class=Formatter)


def add_spec_argument(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument(
        "--spec", required=required, metavar="FILE",
        help="spec YAML file (e.g. spaces/fadnet-s.yaml) or the name of a bundled variant (fadnet-t, fadnet-s, fadnet-m, fadnet++)",
    )


def add_size_arguments(p: argparse.ArgumentParser, height: int = 576, width: int = 960) -> None:
    p.add_argument("--height", type=int, default=height, help="input height in pixels (a multiple of 64 is run as is; other sizes are padded)")
    p.add_argument("--width", type=int, default=width, help="input width in pixels")


def add_device_argument(p: argparse.ArgumentParser, default: str = "cpu", help_extra: str = "") -> None:
    p.add_argument("--device", default=default, help="torch device to run on: cpu, cuda or cuda:N" + help_extra)


def spec_from_args(value: str) -> Spec:
    return resolve_spec(value)


def torch_device(value: str) -> torch.device:
    """A local torch device from ``--device``; unavailable CUDA is a bad-input error."""
    try:
        device = torch.device(value)
    except RuntimeError:
        raise FadnetError(f"--device: {value!r} is not a torch device (cpu, cuda, cuda:N)") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise FadnetError(f"--device: {value} requested but CUDA is not available on this machine")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise FadnetError(f"--device: {value} does not exist ({torch.cuda.device_count()} CUDA device(s))")
    elif device.type != "cpu":
        raise FadnetError(f"--device: {value!r} is not supported (cpu, cuda, cuda:N)")
    return device


def check_size(height: int, width: int) -> None:
    if height < 1 or width < 1:
        raise FadnetError(f"--height/--width: must be positive, got {height}x{width}")


def run(main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None) -> int:
    """Run a CLI ``main``; user errors print one line and return 2, Ctrl-C returns 130."""
    try:
        return main(argv)
    except FadnetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
