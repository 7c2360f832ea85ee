"""Files that ship inside the package (variant specs, search spaces, device profiles), by name.

They are package data, found with :mod:`importlib.resources`, so a regular ``pip install .``
finds them as an editable install does. Each kind is one :class:`BundledFiles`: the same
``names()`` / ``path(name)`` lookups, and an unknown name is a one-line error listing the known ones.
"""

from __future__ import annotations

import difflib
import importlib.resources
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..errors import FadnetError


@dataclass(frozen=True)
class BundledFiles:
    """The ``*.yaml`` files of resource package ``package`` that ``select`` accepts, by stem."""

    package: str
    kind: str  # what a file is, in messages: "variant", "search space", "device profile"
    error: type[FadnetError] = FadnetError
    select: Callable[[Path], bool] | None = None

    def folder(self) -> Path:
        """The folder holding the files (a real folder: wheels install unzipped)."""
        return Path(str(importlib.resources.files(self.package)))

    def names(self) -> list[str]:
        paths = sorted(self.folder().glob("*.yaml"))
        return [p.stem for p in paths if self.select is None or self.select(p)]

    def path(self, name: str) -> Path:
        """The file of ``name``; an unknown name raises ``error`` with the known names."""
        path = self.folder() / f"{name}.yaml"
        if "/" not in name and path.is_file() and (self.select is None or self.select(path)):
            return path
        names = self.names()
        close = difflib.get_close_matches(name, names, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise self.error(f"unknown {self.kind} {name!r}{hint}; known: {', '.join(names) or 'none'}")
