"""The options every command shares (and those two commands share), defined once, and the deprecated spellings
they replace.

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
``profile --output``/``--output-dir``), which they declare with :func:`add_deprecated_alias`, and ``search``'s
``--supernet-random``, ``--supernet-val-samples`` and ``--supernet-max`` (now spelled as ``supernet`` spells them,
:func:`add_supernet_arguments`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any, NoReturn

from ..errors import EXIT_BAD_INPUT, UsageError
from .numbers import Number, finite_positive_float, fraction, nonneg_float, nonneg_int, pixels, positive_int, seed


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


def add_deprecated_alias(p: argparse.ArgumentParser | argparse._ArgumentGroup, old: str, new: str, dest: str,
                         type: Callable[[str], Any] | None = None, value: Any = None) -> None:
    """Accept the old spelling ``old`` of option ``new`` (same ``dest``, its values checked by ``type``), with a
    warning, hidden from --help.

    With ``value``, ``old`` is a flag that takes no argument and sets ``dest`` to ``value``.
    """
    if value is None:
        p.add_argument(old, dest=dest, type=type, action=_deprecated(new), help=argparse.SUPPRESS)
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


#: the supernet's settings, as ``supernet`` spells them; ``search`` spells each ``--supernet-<name>``
SUPERNET_SETTINGS = ("schedule", "steps", "seed", "random-subnets", "distill", "warmup", "upper", "input-scaling", "amp",
                     "grad-clip", "score-samples", "max-ratios", "device", "root")
#: earlier spellings of ``search``'s supernet options, still accepted with a warning: old -> setting
SUPERNET_OLD_SPELLINGS = {"--supernet-random": "random-subnets", "--supernet-val-samples": "score-samples",
                          "--supernet-max": "max-ratios"}


def add_supernet_arguments(p: argparse.ArgumentParser, prefix: str = "", *,
                           cover: argparse._MutuallyExclusiveGroup | None = None, root_default: str | None = None) -> None:
    """The options of ``supernet`` (``prefix=""``) and ``search`` (``prefix="supernet-"``) that say how a supernet is
    trained and scored: one definition, each :data:`SUPERNET_SETTINGS` spelled ``--<prefix><name>``.

    ``cover``: the group ``--<prefix>max-ratios`` joins (``supernet``: it or ``--budget-ms``). ``root_default``: where
    supernets are kept unless told (None: ``OUT/supernets``, the command's ``-o/--out``). The deprecated spellings of
    :data:`SUPERNET_OLD_SPELLINGS` with this prefix are accepted too, with a warning, and named in the new options' help.
    """
    from ..search.accuracy import SCORE_SAMPLES
    from ..supernet.store import AMP_CHOICES, SupernetSettings
    from ..supernet.training import UPPERS, Sandwich

    def flag(name: str) -> str:
        return f"--{prefix}{name}"

    def formerly(name: str) -> str:
        old = [o for o, setting in SUPERNET_OLD_SPELLINGS.items() if setting == name and o.startswith(f"--{prefix}")]
        return f"; deprecated spelling: {', '.join(old)}" if prefix and old else ""

    from ..training.schedule import SUPERNET_LR

    p.add_argument(flag("schedule"), default=SupernetSettings.schedule,
                   help=f"schedule YAML file or built-in of a new supernet (default {SupernetSettings.schedule}: the "
                        f"synthetic one at a supernet's rate, {SUPERNET_LR:g})")
    p.add_argument(flag("steps"), type=positive_int, default=SupernetSettings.steps,
                   help="optimizer steps of a new supernet in all, its schedule scaled to them")
    p.add_argument(flag("seed"), type=seed, default=SupernetSettings.seed,
                   help="seed of a new supernet's data, data order, subnet draws and initial weights (another seed: "
                        "another draw of the same training)")
    p.add_argument(flag("random-subnets"), type=nonneg_int, default=Sandwich.random_subnets,
                   help="random subnets per step besides the largest and smallest" + formerly("random-subnets"))
    p.add_argument(flag("distill"), type=nonneg_float, default=Sandwich.distill,
                   help="weight of in-place distillation from the largest subnet's prediction (0: off)")
    p.add_argument(flag("warmup"), type=fraction, default=Sandwich.warmup, metavar="FRACTION",
                   help="fraction of the steps, from the start, that train the largest subnet alone")
    p.add_argument(flag("upper"), choices=UPPERS, default=Sandwich.upper,
                   help="the largest subnet of each step: the supernet's full width, or a maximal covered pair")
    p.add_argument(flag("input-scaling"), type=nonneg_float, default=SupernetSettings.input_scaling, metavar="P",
                   help="scale each narrower input slice by (widest width / active width) ** P (0: plain slices)")
    p.add_argument(flag("amp"), choices=tuple(AMP_CHOICES), default="auto",
                   help="mixed precision of the supernet's training: auto (fp16 on CUDA; bf16 on a CPU with bf16 "
                        "arithmetic of its own, AVX-512 BF16 or AMX; else fp32), on (also bf16 on any CPU), off")
    p.add_argument(flag("grad-clip"), type=finite_positive_float, default=SupernetSettings.grad_clip, metavar="NORM",
                   help="clip each sandwich step's summed gradients to this total norm (default: none)")
    p.add_argument(flag("score-samples"), type=positive_int, default=None, metavar="N",
                   help=f"validation pairs each subnet's score is the EPE over (default {SCORE_SAMPLES}; made once, kept in "
                        "memory, about 1 MB a pair)" + formerly("score-samples"))
    (cover or p).add_argument(flag("max-ratios"), default=None, metavar="E,D",
                              help="cover every pair of the space up to E,D" + ("" if cover else " (default: the pairs "
                                   "whose latency could meet the budget)") + formerly("max-ratios"))
    p.add_argument(flag("device"), default="auto",
                   help="where the supernet trains and scores: auto (CUDA if available, under torchrun each process's "
                        "local GPU; else CPU), cpu, cuda or cuda:N")
    p.add_argument(flag("root"), default=root_default, metavar="DIR",
                   help="where trained supernets are kept and looked for" + ("" if root_default else
                                                                              " (default: OUT/supernets, OUT the -o/--out)"))
    types = {a.dest: a.type for a in p._actions}
    for old, setting in SUPERNET_OLD_SPELLINGS.items():
        if old.startswith(f"--{prefix}") and prefix:
            dest = f"{prefix}{setting}".replace("-", "_")
            add_deprecated_alias(p, old, flag(setting), dest, types[dest])
