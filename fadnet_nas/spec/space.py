"""Search spaces: which spec fields a search may vary, and over which values.

A space file (``spaces/*.yaml``) names a base spec and, for each searched field, an integer
range or a list of choices::

    name: ratio-pairs
    base: fadnet++.yaml
    params:
      encoder_ratio: {low: 1, high: 16}
      decoder_ratio: {choices: [1, 2, 4, 8, 16]}
      precision: {choices: [fp32, bf16]}    # optional: the arithmetic a candidate runs in

``precision`` is not a spec field but how the candidate is deployed: the search measures its
latency and makes its accuracy estimate in that precision (see :mod:`fadnet_nas.deploy.runtime`),
so one front can hold a bf16 FADNet-M beside an fp32 FADNet-S.

A spec may name a space (``space: ratio-pairs.yaml``); its ratios must then lie inside it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import SpecError
from ..files import Fields, read_yaml
from ..files.resources import BundledFiles

RATIO_PARAMS = ("encoder_ratio", "decoder_ratio")
#: The non-spec dimension a space may search, and the values it may take.
PRECISION_PARAM = "precision"
PRECISION_CHOICES = ("fp32", "bf16")
#: The space the search and supernet commands use when given none: the ratio pairs over FADNet++ with a
#: normalised correlation (``spaces/ratio-pairs-ncc.yaml``), whose supernet learns to match within the main
#: job's minutes; ``ratio-pairs`` is the same space over the released correlation.
DEFAULT_SPACE = "ratio-pairs-ncc"
#: The largest encoder or decoder ratio a spec or a space may name: 4x the largest published one.
MAX_RATIO = 64


@dataclass(frozen=True)
class IntDomain:
    """The integer values one searched field may take: a range (with step) or choices."""

    low: int | None = None
    high: int | None = None
    step: int = 1
    choices: tuple[int, ...] | None = None

    def values(self) -> tuple[int, ...]:
        if self.choices is not None:
            return self.choices
        assert self.low is not None and self.high is not None
        return tuple(range(self.low, self.high + 1, self.step))

    def __contains__(self, value: object) -> bool:
        return value in self.values()

    def describe(self) -> str:
        if self.choices is not None:
            return f"one of {list(self.choices)}"
        step = f" in steps of {self.step}" if self.step != 1 else ""
        return f"in [{self.low}, {self.high}]{step}"


@dataclass(frozen=True)
class SearchSpace:
    """A named set of searched fields over a base spec file."""

    name: str
    base: Path
    params: Mapping[str, IntDomain]
    source: str = "<space>"
    #: the precisions searched (``precision: {choices: [...]}``), or None: the command's --precision
    precisions: tuple[str, ...] | None = None

    def up_to(self, limits: Mapping[str, int]) -> SearchSpace:
        """This space with each field of ``limits`` cut to its values <= the limit (what a supernet of those widths
        can score); a field left with no value is a :class:`SpecError`.

        >>> space = SearchSpace("s", Path("b.yaml"), {"encoder_ratio": IntDomain(1, 16), "decoder_ratio": IntDomain(choices=(1, 4, 8))})
        >>> space.up_to({"encoder_ratio": 3, "decoder_ratio": 5}).params["decoder_ratio"].values()
        (1, 4)
        """
        params = dict(self.params)
        for key, limit in limits.items():
            if key not in params:
                continue
            values = tuple(v for v in params[key].values() if v <= limit)
            if not values:
                raise SpecError(f"{self.source}: params.{key}: no value {params[key].describe()} is <= {limit}")
            domain = params[key]
            params[key] = IntDomain(choices=values) if domain.choices is not None else IntDomain(
                domain.low, values[-1], domain.step)
        return dataclasses.replace(self, params=params)

    def ratio_problem(self, encoder_ratio: int, decoder_ratio: int) -> str | None:
        """Why these ratios fall outside the space, or ``None`` if they are inside."""
        for key, value in zip(RATIO_PARAMS, (encoder_ratio, decoder_ratio)):
            domain = self.params.get(key)
            if domain is not None and value not in domain:
                return f"{key}: {value} is outside space {self.name!r} ({domain.describe()})"
        return None


def _domain(fields: Fields, key: str, raw: Any) -> IntDomain:
    domain = fields.at(key)
    if not isinstance(raw, Mapping):
        raise fields.fail(key, "expected {low, high[, step]} or {choices: [...]}")
    domain.mapping(raw, ("low", "high", "step", "choices"))
    if "choices" in raw:
        if set(raw) != {"choices"}:
            raise fields.fail(key, "give either choices or low/high, not both")
        choices = raw["choices"]
        if not isinstance(choices, list) or not choices:
            raise domain.fail("choices", "expected a non-empty list of integers")
        return IntDomain(choices=tuple(sorted({domain.integer("choices", c, maximum=MAX_RATIO) for c in choices})))
    if "low" not in raw or "high" not in raw:
        raise fields.fail(key, "needs both low and high")
    low = domain.integer("low", raw["low"], maximum=MAX_RATIO)
    high = domain.integer("high", raw["high"], maximum=MAX_RATIO)
    step = domain.integer("step", raw.get("step", 1), maximum=MAX_RATIO)
    if low > high:
        raise fields.fail(key, f"low {low} is greater than high {high}")
    return IntDomain(low=low, high=high, step=step)


def is_space_file(path: Path) -> bool:
    """Whether a bundled YAML file is a search space (it has ``params``) rather than a spec."""
    data = read_yaml(path, "space")
    return isinstance(data, Mapping) and "params" in data


#: The bundled search spaces (``spaces/*.yaml`` files with ``params``).
SPACES = BundledFiles("fadnet_nas.spaces", "search space", SpecError, select=is_space_file)


def list_spaces() -> list[str]:
    """Names of the bundled search spaces."""
    return SPACES.names()


def resolve_space_path(name: str, base_dir: Path | None = None) -> Path:
    """A space named in a spec or on the command line: a file (relative to ``base_dir`` first),
    else a bundled space file of that file name or name."""
    candidates = [Path(name)]
    if base_dir is not None:
        candidates.insert(0, base_dir / name)
    candidates.append(SPACES.folder() / name)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    if Path(name).suffix not in (".yaml", ".yml") and name in list_spaces():
        return SPACES.path(name)
    return candidates[0]


def load_space(path: str | Path) -> SearchSpace:
    """Load and validate a search-space file (see the module docstring for the format)."""
    path = Path(path)
    data = read_yaml(path, "space")
    fields = Fields(str(path), error=SpecError)
    fields.mapping(data, ("name", "base", "params"), what="a mapping with name, base and params")
    name = data.get("name", path.stem)
    base = data.get("base")
    if not isinstance(base, str):
        raise fields.fail("base", "expected the file name of a base spec")
    params = data.get("params")
    if not isinstance(params, Mapping) or not params:
        raise fields.fail("params", "expected a mapping of searched fields")
    domains = {}
    precisions = None
    for key, raw in params.items():
        if key == PRECISION_PARAM:
            precisions = _precisions(fields.at("params"), raw)
            continue
        if key not in RATIO_PARAMS:
            raise fields.at("params").fail(str(key), "not a searchable field (searchable: "
                                                     f"{[*RATIO_PARAMS, PRECISION_PARAM]})")
        domains[key] = _domain(fields.at("params"), key, raw)
    return SearchSpace(name=str(name), base=path.parent / base, params=domains, source=str(path), precisions=precisions)


def _precisions(fields: Fields, raw: Any) -> tuple[str, ...]:
    if not isinstance(raw, Mapping) or set(raw) != {"choices"} or not isinstance(raw["choices"], list) or not raw["choices"]:
        raise fields.fail(PRECISION_PARAM, f"expected {{choices: [...]}} with some of {list(PRECISION_CHOICES)}")
    for value in raw["choices"]:
        if value not in PRECISION_CHOICES:
            raise fields.at(PRECISION_PARAM).fail("choices", f"{value!r} is not one of {list(PRECISION_CHOICES)}")
    return tuple(p for p in PRECISION_CHOICES if p in raw["choices"])


def search_space(name: str) -> SearchSpace:
    """The bundled search space called ``name`` (e.g. ``ratio-pairs``)."""
    return load_space(SPACES.path(name))
