"""Search spaces: which spec fields a search may vary, and over which values.

A space file (``spaces/*.yaml``) names a base spec and, for each searched field, an integer
range or a list of choices::

    name: ratio-pairs
    base: fadnet++.yaml
    params:
      encoder_ratio: {low: 1, high: 16}
      decoder_ratio: {choices: [1, 2, 4, 8, 16]}

A spec may name a space (``space: ratio-pairs.yaml``); its ratios must then lie inside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from .errors import SpecError
from .yamlio import read_yaml

RATIO_PARAMS = ("encoder_ratio", "decoder_ratio")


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

    def ratio_problem(self, encoder_ratio: int, decoder_ratio: int) -> str | None:
        """Why these ratios fall outside the space, or ``None`` if they are inside."""
        for key, value in zip(RATIO_PARAMS, (encoder_ratio, decoder_ratio)):
            domain = self.params.get(key)
            if domain is not None and value not in domain:
                return f"{key}: {value} is outside space {self.name!r} ({domain.describe()})"
        return None


def _domain(source: str, key: str, raw: Any) -> IntDomain:
    where = f"{source}: params.{key}"
    if not isinstance(raw, Mapping):
        raise SpecError(f"{where}: expected {{low, high[, step]}} or {{choices: [...]}}")
    unknown = set(raw) - {"low", "high", "step", "choices"}
    if unknown:
        raise SpecError(f"{where}.{sorted(unknown)[0]}: unknown key")

    def as_int(name: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise SpecError(f"{where}.{name}: expected a positive integer, got {value!r}")
        return value

    if "choices" in raw:
        if set(raw) != {"choices"}:
            raise SpecError(f"{where}: give either choices or low/high, not both")
        choices = raw["choices"]
        if not isinstance(choices, list) or not choices:
            raise SpecError(f"{where}.choices: expected a non-empty list of integers")
        return IntDomain(choices=tuple(sorted({as_int("choices", c) for c in choices})))
    if "low" not in raw or "high" not in raw:
        raise SpecError(f"{where}: needs both low and high")
    low, high = as_int("low", raw["low"]), as_int("high", raw["high"])
    step = as_int("step", raw.get("step", 1))
    if low > high:
        raise SpecError(f"{where}: low {low} is greater than high {high}")
    return IntDomain(low=low, high=high, step=step)


def load_space(path: str | Path) -> SearchSpace:
    """Load and validate a search-space file (see the module docstring for the format)."""
    path = Path(path)
    data = read_yaml(path, "space")
    source = str(path)
    if not isinstance(data, Mapping):
        raise SpecError(f"{source}: expected a mapping with name, base and params")
    unknown = set(data) - {"name", "base", "params"}
    if unknown:
        raise SpecError(f"{source}: {sorted(unknown)[0]}: unknown key")
    name = data.get("name", path.stem)
    base = data.get("base")
    if not isinstance(base, str):
        raise SpecError(f"{source}: base: expected the file name of a base spec")
    params = data.get("params")
    if not isinstance(params, Mapping) or not params:
        raise SpecError(f"{source}: params: expected a mapping of searched fields")
    domains = {}
    for key, raw in params.items():
        if key not in RATIO_PARAMS:
            raise SpecError(f"{source}: params.{key}: not a searchable field (searchable: {list(RATIO_PARAMS)})")
        domains[key] = _domain(source, key, raw)
    return SearchSpace(name=str(name), base=path.parent / base, params=domains, source=source)
