"""What the benchmarks share: writing their results where ``--json`` says."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def write_json(path: Path | None, results: Any) -> None:
    """Write ``results`` as indented JSON to ``path`` (its folder made first); nothing when ``path`` is None."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results, indent=2, default=list) + "\n")
    print(f"wrote {path}")
