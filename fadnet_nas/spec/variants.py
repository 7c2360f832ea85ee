"""Named variants: the bundled spec files (``spaces/*.yaml`` that are specs), looked up by name.

Variants are data, not code: ``fadnet_nas.variant("fadnet-s")`` reads the bundled
``fadnet-s.yaml``. Adding a variant is adding a file; its published figures, if it has any, are
one record in :mod:`fadnet_nas.spec.published`.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import SpecError
from ..files.resources import BundledFiles
from .space import SPACES, is_space_file
from .spec import Spec, load_spec

#: The bundled variant specs: every bundled YAML file that is not a search space.
VARIANTS = BundledFiles(SPACES.package, "variant", SpecError, select=lambda path: not is_space_file(path))


def list_variants() -> list[str]:
    """Names of the bundled variant specs.

    >>> "fadnet-s" in list_variants()
    True
    """
    return VARIANTS.names()


def variant(name: str) -> Spec:
    """The bundled spec called ``name``.

    >>> variant("fadnet-t").encoder_ratio
    2
    """
    return load_spec(VARIANTS.path(name))


def resolve_spec(name_or_path: str) -> Spec:
    """A spec from a file path or, if no such file exists, a variant name (what ``--spec`` takes)."""
    path = Path(name_or_path)
    if path.is_file() or path.suffix in (".yaml", ".yml"):
        return load_spec(path)
    return variant(name_or_path)
