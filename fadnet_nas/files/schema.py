"""One small checker for every YAML file the toolkit reads (specs, spaces, schedules, profiles).

Each check names the file and the key in one line and, for an unknown key, suggests the closest
known one::

    fadnet-s.yaml: correlation.strid: unknown key (did you mean 'stride'?)

A :class:`Fields` is bound to a file (``source``), a key prefix and the error class to raise, so
validators read as a list of fields:

>>> fields = Fields("my.yaml", error=ValueError)
>>> fields.integer("encoder_ratio", 4, maximum=64)
4
>>> fields.integer("encoder_ratio", 0)
Traceback (most recent call last):
...
ValueError: my.yaml: encoder_ratio: must be >= 1, got 0
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from ..errors import FadnetError


class Fields:
    """Checks for the values found under one key prefix of one file."""

    def __init__(self, source: str, prefix: str = "", error: type[Exception] = FadnetError) -> None:
        self.source, self.prefix, self.error = source, prefix, error

    def at(self, key: str) -> Fields:
        """The checker of a nested mapping (``correlation`` -> keys ``correlation.*``)."""
        return Fields(self.source, f"{self.prefix}{key}.", self.error)

    def where(self, key: str = "") -> str:
        name = f"{self.prefix}{key}" if key else self.prefix.rstrip(".")
        return f"{self.source}: {name}" if name else self.source

    def fail(self, key: str, problem: str) -> Exception:
        return self.error(f"{self.where(key)}: {problem}")

    # structure ----------------------------------------------------------------------------
    def mapping(self, data: Any, allowed: Iterable[str], required: Iterable[str] = (), what: str = "a mapping") -> Mapping:
        """``data`` as a mapping whose keys are all in ``allowed`` and include ``required``."""
        if not isinstance(data, Mapping):
            raise self.error(f"{self.where()}: expected {what}, got {_describe(data)}")
        known = list(allowed)
        for key in data:
            if key not in known:
                close = difflib.get_close_matches(str(key), known, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise self.fail(str(key), f"unknown key{hint}")
        for key in required:
            if key not in data:
                raise self.fail(key, "missing")
        return data

    def present(self, data: Mapping, key: str) -> Any:
        if key not in data:
            raise self.fail(key, "missing")
        return data[key]

    # scalars ------------------------------------------------------------------------------
    def integer(self, key: str, value: Any, minimum: int | None = 1, maximum: int | None = None) -> int:
        """An integer (not a bool) in ``[minimum, maximum]``."""
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(key, f"expected an integer, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.fail(key, f"must be >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise self.fail(key, f"must be <= {maximum}, got {value}")
        return value

    def number(self, key: str, value: Any, minimum: float | None = None, maximum: float | None = None,
               positive: bool = False) -> float:
        """A finite number (int or float, not a bool); ``positive`` excludes 0."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(key, f"expected a finite number, got {value!r}")
        if positive and value <= 0:
            raise self.fail(key, f"must be > 0, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.fail(key, f"must be >= {minimum:g}, got {value!r}")
        if maximum is not None and value > maximum:
            raise self.fail(key, f"must be <= {maximum:g}, got {value!r}")
        return float(value)

    def string(self, key: str, value: Any, non_empty: bool = True) -> str:
        if not isinstance(value, str):
            raise self.fail(key, f"expected a string, got {value!r}")
        if non_empty and not value:
            raise self.fail(key, "expected a non-empty string")
        return value

    def boolean(self, key: str, value: Any) -> bool:
        if not isinstance(value, bool):
            raise self.fail(key, f"expected true or false, got {value!r}")
        return value

    def choice(self, key: str, value: Any, choices: Sequence[Any], what: str = "one of") -> Any:
        if isinstance(value, bool) or value not in choices:
            raise self.fail(key, f"expected {what} {list(choices)}, got {value!r}")
        return value

    def sequence(self, key: str, value: Any, length: int | None = None, what: str = "a list") -> list:
        """A YAML list (or tuple); ``length`` fixes its size."""
        if not isinstance(value, (list, tuple)):
            raise self.fail(key, f"expected {what}, got {value!r}")
        if length is not None and len(value) != length:
            raise self.fail(key, f"expected {length} values, got {len(value)}")
        return list(value)


def _describe(value: Any) -> str:
    return type(value).__name__ if not isinstance(value, (str, int, float)) else repr(value)
