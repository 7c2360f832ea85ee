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

__all__ = ["TorchDispatchMode", "op_name", "returns_an_input", "tensors_in"]


def op_name(func: Any) -> str:
    """``aten.conv2d.default`` -> ``"conv2d"``."""
    return func.__name__.split(".")[0] if hasattr(func, "__name__") else str(func)


def returns_an_input(name: str, inputs: list[torch.Tensor], outputs: list[torch.Tensor]) -> bool:
    """Whether a (not in-place) operator handed back one of its inputs: ``contiguous()`` on a tensor
    already in that layout, a no-op ``to()``; no kernel ran."""
    return bool(outputs) and not name.endswith("_") and any(o is i for o in outputs for i in inputs)


def tensors_in(values: Any) -> list[torch.Tensor]:
    """Every tensor inside nested tuples, lists and dicts (an operator's arguments or results)."""
    if isinstance(values, torch.Tensor):
        return [values]
    if isinstance(values, (list, tuple)):
        return [t for v in values for t in tensors_in(v)]
    if isinstance(values, dict):
        return [t for v in values.values() for t in tensors_in(v)]
    return []
