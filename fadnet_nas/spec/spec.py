"""The declarative FADNet++ spec: the single source of truth for a network.

A spec is a YAML file and the equivalent frozen dataclass :class:`Spec`. Every entry point
(info, train, search, evaluate, predict) builds its network from one through
:func:`fadnet_nas.build_model`. Loading validates everything and raises :class:`SpecError`
with one line that names the file and the key.

Layer widths are ``base channels x ratio``: encoder layers use the encoder ratio E, decoder
layers the decoder ratio D. With the FADNet++ defaults the first conv has ``2*E`` channels,
which the paper writes ``bE = 2E``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..errors import SpecError
from ..files import Fields, atomic_write_text, read_yaml
from .size import SIZE_MULTIPLE
from .space import MAX_RATIO, load_space, resolve_space_path

#: Base channels of the encoder levels 1/2, 1/4, 1/8, 1/16, 1/32, 1/64 (times E).
DEFAULT_ENCODER_CHANNELS = (2, 4, 8, 16, 32, 64)
#: Base channels of the decoder levels 1/32, 1/16, 1/8, 1/4, 1/2, 1/1 (times D).
DEFAULT_DECODER_CHANNELS = (32, 16, 8, 4, 2, 2)
#: Base channels of ``conv_redir``, the left-feature branch concatenated with the correlation.
DEFAULT_REDIR_CHANNELS = 2
#: Correlation levels (feature stride) the encoder offers for point-wise correlation.
CORRELATION_STRIDES = (4, 8, 16)
#: The released models provision the conv after the correlation for this max disparity.
PROVISIONED_MAX_DISP = 400
#: ``correlation.normalize`` values: the released correlation, or features standardised over channels first.
CORRELATION_NORMALIZATIONS = ("none", "channels")
BLOCK_KINDS = ("residual", "plain")
NUM_LEVELS = 6
#: Upper bounds of the values that size memory, far above any published variant (and MAX_RATIO).
MAX_BASE_CHANNELS = 1024
MAX_INPUT_CHANNELS = 64
MAX_DISP = 1024
MAX_INPUT_SIZE = 8192


@dataclass(frozen=True)
class CorrelationSpec:
    """Where the point-wise correlation sits and how many displacements it computes.

    ``stride`` is the feature level (4, 8 or 16 for 1/4, 1/8, 1/16). ``range`` and
    ``provisioned_range`` left as ``None`` are derived from ``max_disp``; see
    :meth:`Spec.correlation_range` and :meth:`Spec.provisioned_range`.

    ``normalize`` is ``None`` (or ``"none"``) for the released correlation, the mean over channels of
    the two views' feature products, or ``"channels"``: each pixel's features are first made zero-mean
    and unit-RMS over their channels, so the correlation is a Pearson correlation over channels in
    [-1, 1] (:func:`fadnet_nas.model.correlation.standardise_channels`). Released weights are trained
    without it; a network trained from scratch matches hundreds of steps earlier with it
    (``benchmarks/README.md``, "matching from the first hundred steps").
    """

    stride: int = 8
    range: int | None = None
    provisioned_range: int | None = None
    normalize: str | None = None

    def __post_init__(self) -> None:
        if self.normalize == "none":  # the released correlation, spelt out
            object.__setattr__(self, "normalize", None)


@dataclass(frozen=True)
class Spec:
    """A complete FADNet++-family network.

    >>> spec = Spec(name="mine", encoder_ratio=3, decoder_ratio=2)
    >>> spec.correlation_range
    40
    """

    name: str = "fadnet"
    encoder_ratio: int = 16
    decoder_ratio: int = 16
    encoder_channels: tuple[int, ...] = DEFAULT_ENCODER_CHANNELS
    decoder_channels: tuple[int, ...] = DEFAULT_DECODER_CHANNELS
    redir_channels: int = DEFAULT_REDIR_CHANNELS
    correlation: CorrelationSpec = field(default_factory=CorrelationSpec)
    max_disp: int = 192
    block: str = "residual"
    input_channels: int = 3
    min_input_width: int = 512
    space: str | None = None

    def __post_init__(self) -> None:
        # Lists from YAML or user code become tuples so that specs are hashable and comparable.
        object.__setattr__(self, "encoder_channels", tuple(self.encoder_channels))
        object.__setattr__(self, "decoder_channels", tuple(self.decoder_channels))
        if isinstance(self.correlation, Mapping):
            object.__setattr__(self, "correlation", CorrelationSpec(**self.correlation))

    # Derived quantities -------------------------------------------------------------------
    @property
    def correlation_range(self) -> int:
        """Number of displacements; default ``max_disp // stride + 16`` (40 at 1/8, 192)."""
        if self.correlation.range is not None:
            return self.correlation.range
        return self.max_disp // self.correlation.stride + 16

    @property
    def provisioned_range(self) -> int:
        """Input displacements the post-correlation conv is provisioned for.

        Default ``400 // stride + 16`` (66 at 1/8, as in the released models), or the
        correlation range if that is larger.
        """
        if self.correlation.provisioned_range is not None:
            return self.correlation.provisioned_range
        return max(PROVISIONED_MAX_DISP // self.correlation.stride + 16, self.correlation_range)

    @property
    def correlation_level(self) -> int:
        """Encoder level index of the correlation: 2 for 1/4, 3 for 1/8, 4 for 1/16."""
        return self.correlation.stride.bit_length() - 1

    def encoder_width(self, level: int) -> int:
        """Channels of encoder level ``level`` (1 = 1/2 … 6 = 1/64)."""
        return self.encoder_channels[level - 1] * self.encoder_ratio

    def decoder_width(self, level: int) -> int:
        """Channels of decoder level ``level`` (5 = 1/32 … 0 = 1/1)."""
        return self.decoder_channels[5 - level] * self.decoder_ratio

    @property
    def redir_width(self) -> int:
        return self.redir_channels * self.encoder_ratio

    # Identity -----------------------------------------------------------------------------
    def network_dict(self) -> dict[str, Any]:
        """Everything that determines the network, with derived values filled in."""
        return {
            "encoder_ratio": self.encoder_ratio,
            "decoder_ratio": self.decoder_ratio,
            "encoder_channels": list(self.encoder_channels),
            "decoder_channels": list(self.decoder_channels),
            "redir_channels": self.redir_channels,
            "correlation": {
                "stride": self.correlation.stride,
                "range": self.correlation_range,
                "provisioned_range": self.provisioned_range,
                # only when set: the released correlation's networks keep the hashes they had before the key
                **({"normalize": self.correlation.normalize} if self.correlation.normalize is not None else {}),
            },
            "max_disp": self.max_disp,
            "block": self.block,
            "input_channels": self.input_channels,
        }

    @property
    def content_hash(self) -> str:
        """Stable hash of the network (not of its name): same network, same hash."""
        blob = json.dumps(self.network_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def replace(self, **changes: Any) -> Spec:
        """A copy with ``changes`` applied and validated, e.g. ``replace(encoder_ratio=3)``."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise SpecError(f"{self.name}: unknown spec key {sorted(unknown)[0]!r}")
        if isinstance(changes.get("correlation"), Mapping):
            changes["correlation"] = dataclasses.replace(self.correlation, **changes["correlation"])
        new = dataclasses.replace(self, **changes)
        validate(new, source=f"spec {self.name!r}")
        return new

    def to_dict(self) -> dict[str, Any]:
        """The spec as plain data, derived values left out (they stay derived)."""
        data: dict[str, Any] = {
            "name": self.name,
            "encoder_ratio": self.encoder_ratio,
            "decoder_ratio": self.decoder_ratio,
            "encoder_channels": list(self.encoder_channels),
            "decoder_channels": list(self.decoder_channels),
            "redir_channels": self.redir_channels,
            "correlation": {
                k: v for k, v in dataclasses.asdict(self.correlation).items() if v is not None
            },
            "max_disp": self.max_disp,
            "block": self.block,
            "input_channels": self.input_channels,
            "min_input_width": self.min_input_width,
        }
        if self.space is not None:
            data["space"] = self.space
        return data


# Loading and validation -----------------------------------------------------------------

_TOP_KEYS = [f.name for f in dataclasses.fields(Spec)]
_CORR_KEYS = [f.name for f in dataclasses.fields(CorrelationSpec)]


def spec_from_dict(data: Any, source: str = "<spec>", base_dir: Path | None = None) -> Spec:
    """Build and validate a :class:`Spec` from parsed YAML; ``source`` names it in errors."""
    fields = Fields(source, error=SpecError)
    values = dict(fields.mapping(data, _TOP_KEYS, what="a mapping of spec keys"))
    corr = values.get("correlation") or {}
    fields.at("correlation").mapping(corr, _CORR_KEYS)
    values["correlation"] = CorrelationSpec(**corr)
    for key in ("encoder_channels", "decoder_channels"):
        if key in values:
            fields.sequence(key, values[key], what=f"a list of {NUM_LEVELS} integers")
    if "name" in values:
        fields.string("name", values["name"])
    spec = Spec(**values)
    validate(spec, source=source, base_dir=base_dir)
    return spec


def validate(spec: Spec, source: str = "<spec>", base_dir: Path | None = None) -> None:
    """Raise :class:`SpecError` naming ``source`` and the key if ``spec`` is not buildable.

    Values that size memory have upper bounds (:data:`MAX_RATIO` and the ``MAX_*`` constants), so
    a typo such as ``encoder_ratio: 100000`` is a one-line error, not an exhausted machine.
    """
    fields = Fields(source, error=SpecError)
    fields.string("name", spec.name)
    fields.integer("encoder_ratio", spec.encoder_ratio, maximum=MAX_RATIO)
    fields.integer("decoder_ratio", spec.decoder_ratio, maximum=MAX_RATIO)
    for key in ("encoder_channels", "decoder_channels"):
        values = fields.sequence(key, getattr(spec, key), length=NUM_LEVELS)
        for i, value in enumerate(values):
            fields.integer(f"{key}[{i}]", value, maximum=MAX_BASE_CHANNELS)
    fields.integer("redir_channels", spec.redir_channels, maximum=MAX_BASE_CHANNELS)
    fields.integer("max_disp", spec.max_disp, maximum=MAX_DISP)
    fields.integer("input_channels", spec.input_channels, maximum=MAX_INPUT_CHANNELS)
    fields.integer("min_input_width", spec.min_input_width, minimum=SIZE_MULTIPLE, maximum=MAX_INPUT_SIZE)
    if spec.min_input_width % SIZE_MULTIPLE:
        raise fields.fail("min_input_width", f"must be a multiple of {SIZE_MULTIPLE}, got {spec.min_input_width}")
    fields.choice("block", spec.block, BLOCK_KINDS)
    corr, corr_fields = spec.correlation, fields.at("correlation")
    if isinstance(corr.stride, bool) or corr.stride not in CORRELATION_STRIDES:
        raise corr_fields.fail("stride", "the encoder offers correlation at 1/4, 1/8 or 1/16 "
                                         f"(stride 4, 8 or 16), got {corr.stride!r}")
    if corr.normalize is not None:
        corr_fields.choice("normalize", corr.normalize, CORRELATION_NORMALIZATIONS)
    if corr.range is not None:
        corr_fields.integer("range", corr.range, maximum=MAX_DISP)
    if corr.provisioned_range is not None:
        corr_fields.integer("provisioned_range", corr.provisioned_range, maximum=MAX_DISP)
    feature_width = spec.min_input_width // corr.stride
    if spec.correlation_range > feature_width:
        raise corr_fields.fail("range", f"{spec.correlation_range} displacements do not fit the "
                                        f"{feature_width} feature columns at 1/{corr.stride} of the smallest "
                                        f"supported input (min_input_width {spec.min_input_width})")
    if spec.correlation_range > spec.provisioned_range:
        raise corr_fields.fail("range", f"{spec.correlation_range} exceeds correlation.provisioned_range "
                                        f"{spec.provisioned_range}")
    if spec.space is not None:
        fields.string("space", spec.space)
        space = load_space(resolve_space_path(spec.space, base_dir))
        problem = space.ratio_problem(spec.encoder_ratio, spec.decoder_ratio)
        if problem:
            raise SpecError(f"{source}: {problem}")


def load_spec(path: str | os.PathLike[str]) -> Spec:
    """Load and validate a spec file.

    >>> spec = load_spec("spaces/fadnet-s.yaml")  # doctest: +SKIP
    """
    path = Path(path)
    return spec_from_dict(read_yaml(path, "spec"), source=str(path), base_dir=path.parent)


def dumps_spec(spec: Spec) -> str:
    """The spec as YAML text, with the derived correlation values noted in a comment."""
    header = (
        f"# FADNet++ spec {spec.name!r}; content hash {spec.content_hash}\n"
        f"# correlation: {spec.correlation_range} displacements at 1/{spec.correlation.stride}, "
        f"post-correlation conv provisioned for {spec.provisioned_range}\n"
    )
    return header + yaml.safe_dump(spec.to_dict(), sort_keys=False, default_flow_style=None)


def dump_spec(spec: Spec, path: str | os.PathLike[str]) -> None:
    """Write ``spec`` as YAML, atomically."""
    atomic_write_text(path, dumps_spec(spec))
