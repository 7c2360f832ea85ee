"""Named variants: the spec files in ``spaces/``, looked up by name.

Variants are data, not code: ``fadnet_nas.variant("fadnet-s")`` reads ``spaces/fadnet-s.yaml``.
Adding a variant is adding a file.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from .errors import SpecError
from .spec import Spec, load_spec

_SPACES = Path(__file__).resolve().parent.parent / "spaces"


def spaces_dir() -> Path:
    """The folder holding the bundled spec and space files."""
    return _SPACES


def variant_names() -> list[str]:
    """Names of the bundled variant specs (every ``spaces/*.yaml`` that is a spec)."""
    names = []
    for path in sorted(spaces_dir().glob("*.yaml")):
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
        if isinstance(data, dict) and "params" not in data:  # space files have params
            names.append(path.stem)
    return names


def variant(name: str) -> Spec:
    """The bundled spec called ``name``.

    >>> variant("fadnet-t").encoder_ratio
    2
    """
    path = spaces_dir() / f"{name}.yaml"
    if not path.is_file():
        raise SpecError(f"unknown variant {name!r}; known: {', '.join(variant_names())}")
    return load_spec(path)


def resolve_spec(name_or_path: str) -> Spec:
    """A spec from a file path or, if no such file exists, a variant name."""
    path = Path(name_or_path)
    if path.is_file() or path.suffix in (".yaml", ".yml"):
        return load_spec(path)
    return variant(name_or_path)
