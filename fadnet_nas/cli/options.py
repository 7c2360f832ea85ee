"""The options every command shares, defined once, and the deprecated spellings they replace.

One vocabulary for all commands:

=================  ======================================================================
``--spec``         a spec file or a bundled variant name
``--height``,      input size in pixels (other sizes than multiples of 64 are padded where the
``--width``        command runs a network on images; training crops must be multiples of 64)
``--device``       ``auto`` (default: CUDA if available, else CPU), ``cpu``, ``cuda``, ``cuda:N``;
                   where latency is asked for, also a device profile (``agx`` or a ``.yaml``)
``-o``/``--out``   what the command writes: a file or a folder, as its help says
``--no-progress``  no progress bars
``--json``         the figures as one JSON object (or list) on stdout; everything else to stderr
=================  ======================================================================

Old spellings still work and print a deprecation warning on stderr: ``--size HxW`` and ``--quiet``
wherever size and progress are options, and the commands' own (``evaluate --synthetic-size``,
``profile --output``/``--output-dir``), which they declare with :func:`add_deprecated_alias`.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any, NoReturn

from ..errors import EXIT_BAD_INPUT, UsageError
from .numbers import Number, pixels


class Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows each numeric option's range and every default in --help, and keeps the description's line breaks."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = super()._get_help_string(action)
        if isinstance(action.type, Number) and text is not None:
            default = " (default: %(default)s)"
            head, tail = (text[: -len(default)], default) if text.endswith(default) else (text, "")
            text = f"{head} [{action.type.describe()}]{tail}"
        return text


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line, ``error: --option: problem``, and exit status 2,
    like every other error of a command (``--help`` still shows the usage)."""

    def error(self, message: str) -> NoReturn:
        if message.startswith("argument "):
            message = message[len("argument "):]
        self.exit(EXIT_BAD_INPUT, f"error: {' '.join(message.split())}\n")


def parser(prog: str, description: str) -> argparse.ArgumentParser:
    return Parser(prog=prog, description=description, formatter_class=Formatter)


def parse_size(text: str, option: str = "--size") -> tuple[int, int]:
    """``"384x768"`` -> ``(384, 768)``."""
    try:
        h, w = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise UsageError(f"{option}: expected HEIGHTxWIDTH such as 384x768, got {text!r}") from None
    return h, w


def _deprecated(new: str, convert: Callable[[Any], dict[str, Any]] | None = None) -> type[argparse.Action]:
    class Deprecated(argparse.Action):
        def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                     option_string: str | None = None) -> None:
            print(f"warning: {option_string} is deprecated; use {new}", file=sys.stderr)
            for key, value in (convert(values) if convert else {self.dest: values}).items():
                setattr(namespace, key, value)

    return Deprecated


def _size_from_text(option: str) -> Callable[[Any], dict[str, Any]]:
    def convert(text: Any) -> dict[str, Any]:
        h, w = parse_size(text, option)
        return {"height": h, "width": w}
    return convert


def add_common_arguments(p: argparse.ArgumentParser, *, spec: bool | str = False,
                         size: tuple[int | None, int | None] | None = None, size_help: str = "",
                         device: str | None = None, profiles: bool = False, device_help: str = "",
                         out: str | None = None, out_required: bool = False, out_default: str | None = None,
                         progress: bool = False, json_output: bool = False) -> None:
    """Add the shared options a command uses, spelled and explained the same way everywhere.

    ``spec``: True for a required ``--spec``, a string for its default. ``size``: default height
    and width (None: the command picks). ``device``: the default of ``--device``; ``profiles``:
    whether it also takes device profiles. ``out``: help of ``-o/--out``. ``progress``: add
    ``--no-progress``. ``json_output``: add ``--json``.
    """
    if spec:
        add_spec_argument(p, required=spec is True, default=None if spec is True else spec)
    if size is not None:
        height, width = size
        extra = f"; {size_help}" if size_help else ""
        p.add_argument("--height", type=pixels, default=height, help="input height in pixels" + extra)
        p.add_argument("--width", type=pixels, default=width, help="input width in pixels")
        p.add_argument("--size", action=_deprecated("--height H --width W", _size_from_text("--size")),
                       help=argparse.SUPPRESS)
    if device is not None:
        kinds = "auto (CUDA if available, else CPU), cpu, cuda or cuda:N"
        if profiles:
            kinds += ("; or a device profile to predict latency with: a built-in name (rtx2070, p40, t4, v100, tx2, "
                      "agx) or a profile .yaml file (python -m fadnet_nas.profile writes one)")
        p.add_argument("--device", default=device, help=f"{device_help or 'where to run'}: {kinds}")
    if out is not None:
        p.add_argument("-o", "--out", required=out_required, default=out_default, metavar="PATH", help=out)
    if progress:
        p.add_argument("--no-progress", action="store_true", help="no progress bars")
        p.add_argument("--quiet", dest="no_progress", nargs=0, action=_deprecated("--no-progress", lambda _: {
            "no_progress": True}), help=argparse.SUPPRESS)
    if json_output:
        p.add_argument("--json", action="store_true",
                       help="print the figures as JSON on stdout (messages go to stderr)")


def add_spec_argument(p: argparse.ArgumentParser | argparse._ArgumentGroup, required: bool = False,
                      default: str | None = None) -> None:
    """``--spec``, alone or in a group of alternatives (``train --spec S | --front FOLDER``)."""
    p.add_argument("--spec", required=required, default=default, metavar="FILE",
                   help="spec YAML file (e.g. spaces/fadnet-s.yaml) or the name of a bundled variant "
                        "(fadnet-t, fadnet-s, fadnet-m, fadnet++)")


def add_deprecated_alias(p: argparse.ArgumentParser, old: str, new: str, dest: str, value: Any = None) -> None:
    """Accept the old spelling ``old`` of option ``new`` (same ``dest``), with a warning, hidden from --help.

    With ``value``, ``old`` is a flag that takes no argument and sets ``dest`` to ``value``.
    """
    if value is None:
        p.add_argument(old, dest=dest, action=_deprecated(new), help=argparse.SUPPRESS)
    else:
        p.add_argument(old, dest=dest, nargs=0, action=_deprecated(new, lambda _: {dest: value}), help=argparse.SUPPRESS)


def parse_tiers(value: str) -> list[float]:
    """``"25,40,66"`` -> ``[25.0, 40.0, 66.0]`` (positive, finite milliseconds)."""
    try:
        tiers = [float(v) for v in value.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated milliseconds, got {value!r}") from None
    if not tiers or any(not 0 < t < float("inf") for t in tiers):
        raise argparse.ArgumentTypeError(f"expected positive milliseconds, got {value!r}")
    return tiers


def add_export_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``search`` and ``export`` that say how a study's front is exported."""
    p.add_argument("--names", metavar="PREFIX", default=None,
                   help="prefix of the exported variants (PREFIX-t, -s, -m, -++); default: derived from device and budget")
    p.add_argument("--tiers", type=parse_tiers, default=None, metavar="MS,MS,...",
                   help="export one variant per latency tier (most accurate within each) instead of four spread points")


class Reporter:
    """Where a command's output goes: text on stdout, or with ``--json`` JSON on stdout and text on stderr."""

    def __init__(self, json_mode: bool = False) -> None:
        self.json_mode = json_mode

    def say(self, text: str = "") -> None:
        print(text, file=sys.stderr if self.json_mode else sys.stdout, flush=True)

    def report(self, lines: list[str], data: Any) -> None:
        """Say ``lines``, then give ``data`` as the JSON result."""
        for line in lines:
            self.say(line)
        self.result(data)

    def result(self, data: Any) -> None:
        """Print ``data`` as JSON (only with ``--json``)."""
        if self.json_mode:
            print(json.dumps(data, indent=2, default=_jsonable), flush=True)


def _jsonable(value: Any) -> Any:
    if hasattr(value, "to_dict"):
        return value.to_dict()
    return str(value)


def add_runtime_arguments(p: argparse.ArgumentParser, what: str = "the network runs") -> None:
    """``--backend`` and ``--precision``: how ``what`` (see :mod:`fadnet_nas.deploy.runtime`)."""
    from ..deploy.runtime import BACKENDS, PRECISIONS

    p.add_argument("--backend", choices=BACKENDS, default="eager",
                   help=f"how {what}: PyTorch eager, torch.compile of the BatchNorm-folded model, or ONNX Runtime")
    p.add_argument("--precision", choices=PRECISIONS, default="fp32",
                   help=f"arithmetic {what} in (bf16 uses the CPU's AMX/AVX-512 bf16 units where it has them)")
