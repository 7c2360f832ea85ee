"""PyTorch's operator-level interception, which the per-layer cost recorder is built on.

``TorchDispatchMode`` (a ``with`` block that sees every ATen operator with its arguments and
results) is documented in PyTorch's "extending PyTorch" guide but is only importable from the
private ``torch.utils._python_dispatch``; this module is the one place that imports it, and
``tests/cost/test_dispatch.py`` fails if PyTorch moves or changes it.
"""

from __future__ import annotations

from typing import Any

import torch
from torch.utils._python_dispatch import TorchDispatchMode  # no public import path in torch 2.x

__all__ = ["TorchDispatchMode", "tensors_in"]


def tensors_in(values: Any) -> list[torch.Tensor]:
    """Every tensor inside nested tuples, lists and dicts (an operator's arguments or results)."""
    if isinstance(values, torch.Tensor):
        return [values]
    if isinstance(values, (list, tuple)):
        return [t for v in values for t in tensors_in(v)]
    if isinstance(values, dict):
        return [t for v in values.values() for t in tensors_in(v)]
    return []
