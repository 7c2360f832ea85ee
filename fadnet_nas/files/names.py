"""Names that become file names: one safe form for every name a user or a spec supplies."""

from __future__ import annotations

import re

from ..errors import UsageError

_UNSAFE = re.compile(r"[^A-Za-z0-9+.-]+")


def safe_name(text: str, what: str = "name") -> str:
    """``text`` as a file name of its own: no folder separators, no leading dots, nothing outside
    ``A-Za-z0-9+.-`` (runs of anything else become one ``-``).

    >>> safe_name("agx 66ms")
    'agx-66ms'
    >>> safe_name("../../x")
    'x'
    """
    name = _UNSAFE.sub("-", str(text)).strip("-.")
    name = re.sub(r"\.{2,}", ".", name)
    if not name:
        raise UsageError(f"{what}: {text!r} has no characters usable in a file name (A-Z a-z 0-9 + . -)")
    return name
