"""Per-layer costs of a spec at one resolution: MACs, bytes moved, and which half a layer is in.

The latency model of a device profile (:mod:`fadnet_nas.cost.profiles`) sums a cost per layer, so
it needs every operator an eval-mode forward runs, not one number per network. We get them
by running the forward on PyTorch's ``meta`` device (shapes only, no data: a FADNet++
forward at 576x960 takes a fraction of a second) under a ``TorchDispatchMode`` that records
each operator with its input and output shapes, while forward hooks keep track of the
module it runs in.

- **MACs** follow fvcore's conventions (the project's unit, see :mod:`fadnet_nas.cost.macs`):
  convolutions ``batch * prod(weight) * prod(out spatial)`` (transposed: input spatial),
  the correlation by its own formula, eval-mode batch norm 2 per element, ``grid_sample``
  4 per output element; element-wise operators count 0 MACs (they are memory-bound, and
  the bytes term prices them). The sum agrees with :func:`fadnet_nas.cost.macs.fvcore_macs`.
- **Bytes** are every tensor an operator reads (inputs, including weights) plus every tensor
  it writes, times ``bytes_per_element`` (4 for fp32): the traffic an operator would cause
  if nothing stayed in cache between operators, the usual roofline assumption.
- **Half**: ``encoder`` (the feature extractor, the correlation and the encoder blocks of
  RB-NetC and RB-NetS, whose widths scale with E), ``decoder`` (upconv / upflow / iconv /
  predict layers and the concatenations and residual sums between them, widths scale with
  D) or ``other`` (glue between the networks: warping, the photometric error, layout).
- Views (transpose, slice, detach …) and no-op ``contiguous`` calls are not layers. The
  forward runs twice and only the second is recorded, so one-off work (the cached weight of
  the stride-1 transposed convolutions) is left out, as it is after warm-up when timing.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache

import torch

from ..model import build_model
from ..model.correlation import correlation_macs
from ..spec import Spec
from .dispatch import TorchDispatchMode, op_name, returns_an_input, tensors_in

HALVES = ("encoder", "decoder", "other")
_DECODER_PART = re.compile(r"^(upconv\d|iconv\d|pred_flow\d|pred_res\d|upflow\dto\d)$")
_NETWORKS_WITH_DECODER = ("cunet", "dispnetres")


@dataclass(frozen=True)
class LayerCost:
    """One operator of the forward: where it runs, what it computes and moves."""

    module: str  # dotted module path ("" for the top level)
    op: str  # e.g. "conv2d", "batch_norm", "relu_"
    half: str  # "encoder", "decoder" or "other"
    macs: int
    elements: int  # elements read + written (weights included)
    out_shape: tuple[int, ...]

    def bytes(self, bytes_per_element: float = 4.0) -> float:
        return self.elements * bytes_per_element


@dataclass(frozen=True)
class SpecCosts:
    """Every layer of one eval-mode forward of a spec at ``height x width`` (batch 1)."""

    height: int
    width: int
    layers: tuple[LayerCost, ...]

    @property
    def macs(self) -> int:
        return sum(layer.macs for layer in self.layers)

    def macs_by_half(self) -> dict[str, int]:
        totals = Counter({half: 0 for half in HALVES})
        for layer in self.layers:
            totals[layer.half] += layer.macs
        return dict(totals)

    def bytes_by_half(self, bytes_per_element: float = 4.0) -> dict[str, float]:
        totals = {half: 0.0 for half in HALVES}
        for layer in self.layers:
            totals[layer.half] += layer.bytes(bytes_per_element)
        return totals

    def arrays(self) -> tuple[list[float], list[float]]:
        """(MACs, elements) per layer, in order: what the latency model consumes."""
        return [float(layer.macs) for layer in self.layers], [float(layer.elements) for layer in self.layers]


def _numel(shape: Iterable[int]) -> int:
    n = 1
    for s in shape:
        n *= int(s)
    return n


def _op_macs(op: str, args: tuple, kwargs: dict, out: list[torch.Tensor]) -> int:
    if op in ("conv2d", "convolution", "conv_transpose2d"):
        x, w = args[0], args[1]
        transposed = op == "conv_transpose2d" or (op == "convolution" and bool(args[6]))
        spatial = x.shape[2:] if transposed else out[0].shape[2:]
        return int(x.shape[0]) * _numel(w.shape) * _numel(spatial)
    if op == "correlation":
        return correlation_macs(tuple(args[0].shape), int(args[2]))
    if op == "batch_norm":
        training = args[5] if len(args) > 5 else kwargs.get("training", False)
        affine = args[1] is not None
        return 0 if training else _numel(args[0].shape) * (2 if affine else 1)
    if op == "grid_sampler":
        return 4 * _numel(out[0].shape)
    return 0


class _Recorder(TorchDispatchMode):
    def __init__(self, module_of: _ModuleTracker) -> None:
        super().__init__()
        self.module_of = module_of
        self.layers: list[LayerCost] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # noqa: ANN001, ANN204
        kwargs = kwargs or {}
        result = func(*args, **kwargs)
        if getattr(func, "is_view", False):
            return result
        inputs, outputs = tensors_in((args, kwargs)), tensors_in(result)
        name = op_name(func)
        if not outputs or returns_an_input(name, inputs, outputs):
            return result
        module, half = self.module_of.current()
        elements = sum(t.numel() for t in inputs) + sum(t.numel() for t in outputs)
        self.layers.append(LayerCost(module, name, half, _op_macs(name, args, kwargs, outputs),
                                     int(elements), tuple(outputs[0].shape)))
        return result


class _ModuleTracker:
    """Which module is running, and whether RB-NetC / RB-NetS have started decoding."""

    def __init__(self, model: torch.nn.Module) -> None:
        self.stack: list[str] = []
        self.decoding: set[str] = set()
        self.handles = []
        for name, module in model.named_modules():
            if name:
                self.handles.append(module.register_forward_pre_hook(self._enter(name)))
                self.handles.append(module.register_forward_hook(self._leave))

    def _enter(self, name: str):  # noqa: ANN202
        def hook(module, args):  # noqa: ANN001, ANN202
            self.stack.append(name)
            parts = name.split(".")
            if len(parts) >= 2 and parts[0] in _NETWORKS_WITH_DECODER and _DECODER_PART.match(parts[1]):
                self.decoding.add(parts[0])
        return hook

    def _leave(self, module, args, output):  # noqa: ANN001, ANN202
        self.stack.pop()

    def current(self) -> tuple[str, str]:
        name = self.stack[-1] if self.stack else ""
        parts = name.split(".") if name else []
        if not parts:
            return name, "other"
        if parts[0] in _NETWORKS_WITH_DECODER:
            if len(parts) >= 2:
                return name, "decoder" if _DECODER_PART.match(parts[1]) else "encoder"
            # glue inside RB-NetC / RB-NetS: the correlation and its concat come before the
            # decoder runs; concatenations and residual sums after it belong to the decoder
            return name, "decoder" if parts[0] in self.decoding else "encoder"
        if parts[0] == "extract_network":
            return name, "encoder"
        return name, "other"

    def reset(self) -> None:
        self.stack.clear()
        self.decoding.clear()

    def remove(self) -> None:
        for handle in self.handles:
            handle.remove()


def spec_costs(spec: Spec, height: int, width: int) -> SpecCosts:
    """Per-layer costs of ``spec``'s eval-mode forward at ``height x width`` (multiples of 64).

    >>> import fadnet_nas
    >>> costs = spec_costs(fadnet_nas.variant("fadnet-t"), 128, 256)
    >>> costs.macs_by_half()["decoder"] > 0
    True
    """
    return _cached_costs(spec, int(height), int(width))


@lru_cache(maxsize=256)
def _cached_costs(spec: Spec, height: int, width: int) -> SpecCosts:
    with torch.device("meta"):
        model = build_model(spec)
    model.eval()
    channels = spec.input_channels
    left = torch.empty(1, channels, height, width, device="meta")
    right = torch.empty(1, channels, height, width, device="meta")
    tracker = _ModuleTracker(model)
    try:
        with torch.inference_mode():
            model(left, right)  # fills per-module caches, as warm-up does before timing
            tracker.reset()
            with _Recorder(tracker) as recorder:
                model(left, right)
    finally:
        tracker.remove()
    return SpecCosts(height, width, tuple(recorder.layers))
