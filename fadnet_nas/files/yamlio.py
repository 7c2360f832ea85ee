"""Reading the toolkit's YAML files (specs, spaces, schedules, profiles) with one-line errors."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from ..errors import FadnetError, SpecError


def read_yaml(path: Path, what: str, error: type[FadnetError] = SpecError) -> Any:
    """Parsed YAML of ``path``; ``what`` ("spec", "space", …) names the file kind in errors,
    which are raised as ``error``."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{path}: no such {what} file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{path}: cannot read: {exc}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise error(f"{path}: invalid YAML{where}: {problem}") from None
