"""The one use of a private PyTorch module: fails if PyTorch moves or changes TorchDispatchMode."""

from __future__ import annotations

import torch

from fadnet_nas.cost.dispatch import TorchDispatchMode, tensors_in


def test_dispatch_mode_sees_every_operator_with_its_tensors():
    seen = []

    class Record(TorchDispatchMode):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            result = func(*args, **(kwargs or {}))
            seen.append((func.__name__.split(".")[0], [tuple(t.shape) for t in tensors_in((args, kwargs))]))
            return result

    x, y = torch.ones(2, 3), torch.ones(3, 4)
    with Record():
        torch.relu(x @ y)
    assert [name for name, _ in seen] == ["mm", "relu"]
    assert seen[0][1] == [(2, 3), (3, 4)]


def test_tensors_in_nested_arguments():
    a, b = torch.zeros(1), torch.ones(2)
    assert [t.shape for t in tensors_in(((a, [b]), {"k": a}, 3, None))] == [a.shape, b.shape, a.shape]
