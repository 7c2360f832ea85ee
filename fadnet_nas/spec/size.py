"""The one size rule: a FADNet++ runs on inputs whose height and width are multiples of 64.

The encoder has six stride-2 stages, so every level down to 1/64 needs whole pixels. Inference
pads other sizes (:class:`fadnet_nas.model.InputPadder`, :func:`padded_size`); training crops and
synthetic data must already obey the rule (:func:`check_size`).
"""

from __future__ import annotations

from ..errors import UsageError

#: Six stride-2 stages: H and W must be multiples of 2**6.
SIZE_MULTIPLE = 64


def padded_size(height: int, width: int, multiple: int = SIZE_MULTIPLE) -> tuple[int, int]:
    """The smallest size >= ``height x width`` that obeys the rule.

    >>> padded_size(540, 960)
    (576, 960)
    """
    return height + (-height) % multiple, width + (-width) % multiple


def check_size(height: int, width: int, what: str = "size", exact: bool = False) -> tuple[int, int]:
    """``(height, width)`` if positive (and, with ``exact``, multiples of 64), else a :class:`UsageError` about ``what``."""
    if isinstance(height, bool) or isinstance(width, bool) or height < 1 or width < 1:
        raise UsageError(f"must be positive, got {height}x{width}", field=what)
    if exact and (height % SIZE_MULTIPLE or width % SIZE_MULTIPLE):
        raise UsageError(f"height and width must be multiples of {SIZE_MULTIPLE}, got {height}x{width}", field=what)
    return height, width
