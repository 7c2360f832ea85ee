"""The exponential moving average of a network's weights and BN statistics, updated after every step.

:class:`WeightAverage` is :class:`torch.optim.swa_utils.AveragedModel` with
``get_ema_multi_avg_fn(decay)`` and ``use_buffers=True`` (the same state_dict, so checkpoints
load either way, and the same arithmetic, so the averaged weights are bit for bit those of
``AveragedModel``), with a faster update: ``AveragedModel`` walks both module trees and groups
the tensors by device and dtype at every call, which took longer than the averaging itself
(FADNet-T: about 25 ms a step against 1.5 ms for the ``lerp``). Here the module slots are
found once; each update reads the tensors now in them, so a layout change that replaces a
parameter's tensor is followed.

With ``warmup``, update ``n`` (0-based) uses the decay ``min(decay, (1 + n) / (10 + n))``
(TensorFlow's ``ExponentialMovingAverage`` with ``num_updates``): the average then spans about the
last ninth of the steps so far until that reaches ``1 / (1 - decay)`` steps. Without it, the average
of step ``t`` still holds the random initial weights with weight ``decay ** t`` (0.99: 37 % at step
100, 5 % at step 300), and an early validation scores mostly the network the run started from.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn


def _slots(model: nn.Module) -> list[tuple[dict, str]]:
    """(owning dict, name) of every parameter, then every buffer, in ``parameters()``/``buffers()`` order."""
    seen: set[int] = set()
    params, buffers = [], []
    for module in model.modules():
        for kind, out in (("_parameters", params), ("_buffers", buffers)):
            table = getattr(module, kind)
            for name, tensor in table.items():
                if tensor is not None and id(tensor) not in seen:
                    seen.add(id(tensor))
                    out.append((table, name))
    return params + buffers


class WeightAverage(AveragedModel):
    """A moving average of ``model`` (its weights and BN statistics) with decay ``decay`` per update (see the module)."""

    def __init__(self, model: nn.Module, decay: float, warmup: bool = False) -> None:
        super().__init__(model, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=True)
        self.decay = float(decay)
        self.warmup = bool(warmup)
        self._own = _slots(self.module)
        self._source: tuple[int, list[tuple[dict, str]]] | None = None

    @torch.no_grad()
    def update_parameters(self, model: nn.Module) -> None:
        """Average ``model``'s current weights in (the first call copies them), as ``AveragedModel`` does."""
        if self._source is None or self._source[0] != id(model):
            self._source = (id(model), _slots(model))
        mine = [table[name] for table, name in self._own]
        theirs = [table[name] for table, name in self._source[1]]
        if len(mine) != len(theirs):
            raise ValueError(f"the averaged model has {len(mine)} tensors, the trained one {len(theirs)}")
        updates = int(self.n_averaged)
        decay = min(self.decay, (1 + updates) / (10 + updates)) if self.warmup else self.decay
        if updates == 0:
            torch._foreach_copy_(mine, theirs)
        else:  # under no_grad, in place on the tensors themselves (no detached views to make)
            floats = [i for i, t in enumerate(mine) if t.is_floating_point()]
            if floats:
                torch._foreach_lerp_([mine[i] for i in floats], [theirs[i] for i in floats], 1.0 - decay)
            _average_integers([t for t in mine if not t.is_floating_point()],
                              [t for t in theirs if not t.is_floating_point()], decay)
        self.n_averaged += 1


def _average_integers(mine: list[torch.Tensor], theirs: list[torch.Tensor], decay: float) -> None:
    """``a.copy_(a * decay + b * (1 - decay))`` for each pair, as ``get_ema_multi_avg_fn`` does for integer buffers
    (BN's ``num_batches_tracked``), with the same values, in a few operations on all of them joined: FADNet-T's
    average (50 counters) 2.10 against 2.22 ms an update one tensor at a time (``benchmarks/bench_step_parts.py``)."""
    if not mine:
        return
    joined = torch.cat([t.reshape(-1) for t in mine])
    averaged = joined * decay + torch.cat([t.reshape(-1) for t in theirs]) * (1.0 - decay)
    pieces = averaged.split([t.numel() for t in mine])
    torch._foreach_copy_(mine, [piece.view(t.shape) for piece, t in zip(pieces, mine)])
