"""The declarative spec and what names specs: search spaces, bundled variants, published facts.

- :mod:`.spec`      — :class:`Spec` (frozen, validated), YAML loading and writing;
- :mod:`.size`      — the one size rule (multiples of 64);
- :mod:`.space`     — search spaces and the bundled ones (``list_spaces``, ``search_space``);
- :mod:`.variants`  — the bundled variants (``list_variants``, ``variant``, ``resolve_spec``);
- :mod:`.published` — the paper's figures for the published ladder, one record per variant.
"""

from .published import PUBLISHED, PublishedVariant
from .size import SIZE_MULTIPLE, check_size, padded_size
from .space import IntDomain, SearchSpace, list_spaces, load_space, search_space
from .spec import CorrelationSpec, Spec, dump_spec, dumps_spec, load_spec, spec_from_dict
from .variants import list_variants, resolve_spec, variant

__all__ = [
    "PUBLISHED", "SIZE_MULTIPLE", "CorrelationSpec", "IntDomain", "PublishedVariant", "SearchSpace", "Spec",
    "check_size", "dump_spec", "dumps_spec", "list_spaces", "list_variants", "load_space", "load_spec",
    "padded_size", "resolve_spec", "search_space", "spec_from_dict", "variant",
]
