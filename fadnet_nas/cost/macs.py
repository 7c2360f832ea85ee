"""Counting a spec's compute: fvcore FLOPs (the search's cheap proxy), with a fallback.

Figures are **multiply-accumulates (MACs)**, fvcore's convention: one multiply-add of a
convolution counts 1. ``torch.utils.flop_counter.FlopCounterMode`` counts the same
multiply-add as 2 FLOPs, so :func:`flop_counter_macs` halves its total. Both counters are
given a formula for the point-wise correlation (``fadnet_nas::correlation``): one MAC per
channel for every valid (pixel, displacement) pair. fvcore also counts batch norm and
grid_sample (which FlopCounterMode has no formula for); element-wise ops are left out by both.

fvcore traces the model with TorchScript, which PyTorch has deprecated; when that fails,
:func:`count_macs` falls back to FlopCounterMode and says so with a warning.
"""

from __future__ import annotations

import math
import warnings
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode, register_flop_formula

from ..model.correlation import correlation_macs

_CORRELATION_OP = "fadnet_nas::correlation"


@dataclass(frozen=True)
class ComputeReport:
    """MACs of one eval-mode forward at one input size, per operator."""

    macs: int
    by_operator: dict[str, int]
    counter: str  # "fvcore" or "FlopCounterMode"
    activations: int | None = None  # fvcore's activation count: conv outputs, in elements
    unsupported: dict[str, int] = field(default_factory=dict)

    @property
    def gmacs(self) -> float:
        return self.macs / 1e9


@register_flop_formula(torch.ops.fadnet_nas.correlation)
def _correlation_flops(left_shape: tuple[int, ...], right_shape: tuple[int, ...], displacements: int, *args: object,
                       out_shape: tuple[int, ...] | None = None, **kwargs: object) -> int:
    return 2 * correlation_macs(tuple(left_shape), int(displacements))


def _fvcore_correlation_handle(inputs: list[Any], outputs: list[Any]) -> Counter:
    from fvcore.nn.jit_handles import get_shape

    shape = tuple(get_shape(inputs[0]))
    displacements = int(inputs[2].toIValue())
    return Counter({"correlation": correlation_macs(shape, displacements)})


def _example_inputs(model: nn.Module, height: int, width: int, device: torch.device | str) -> tuple[torch.Tensor, torch.Tensor]:
    channels = getattr(getattr(model, "spec", None), "input_channels", 3)
    generator = torch.Generator().manual_seed(0)
    left = torch.randn(1, channels, height, width, generator=generator).to(device)
    right = torch.randn(1, channels, height, width, generator=generator).to(device)
    return left, right


def fvcore_macs(model: nn.Module, height: int, width: int, device: torch.device | str = "cpu") -> ComputeReport:
    """Count with fvcore (TorchScript trace) at a ``height x width`` batch-1 input."""
    from fvcore.nn import ActivationCountAnalysis, FlopCountAnalysis

    was_training = model.training
    model.eval()
    inputs = _example_inputs(model, height, width, device)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # TorchScript deprecation and tracer warnings
            analysis = FlopCountAnalysis(model, inputs).set_op_handle(_CORRELATION_OP, _fvcore_correlation_handle)
            analysis.unsupported_ops_warnings(False).uncalled_modules_warnings(False)
            total = int(analysis.total())
            by_operator = {k: int(v) for k, v in analysis.by_operator().items()}
            unsupported = dict(analysis.unsupported_ops())
            acts = ActivationCountAnalysis(model, inputs)
            acts.unsupported_ops_warnings(False).uncalled_modules_warnings(False)
            activations = int(acts.total())
    finally:
        model.train(was_training)
    return ComputeReport(total, by_operator, "fvcore", activations, unsupported)


def flop_counter_macs(model: nn.Module, height: int, width: int, device: torch.device | str = "cpu") -> ComputeReport:
    """Count with ``torch.utils.flop_counter.FlopCounterMode``, halved to MACs."""
    was_training = model.training
    model.eval()
    inputs = _example_inputs(model, height, width, device)
    try:
        with FlopCounterMode(display=False) as counter, torch.inference_mode():
            model(*inputs)
    finally:
        model.train(was_training)
    by_operator = {str(op).split(".")[-1]: int(v) // 2 for op, v in counter.get_flop_counts()["Global"].items()}
    return ComputeReport(int(counter.get_total_flops()) // 2, by_operator, "FlopCounterMode")


#: fvcore's names of the operators that have MACs, for the count from shapes
_FVCORE_NAMES = {"conv2d": "conv", "convolution": "conv", "conv_transpose2d": "conv", "batch_norm": "batch_norm",
                 "grid_sampler": "grid_sampler", "correlation": "correlation"}


def shape_macs(spec: Any, height: int, width: int) -> ComputeReport:
    """The MACs of ``spec``'s forward at ``height x width`` (multiples of 64) from shapes alone (the meta device,
    :mod:`.layers`: fvcore's conventions, the same total), for sizes whose tensors could not be allocated here.
    Its activations are the elements convolutions write, as fvcore counts them."""
    from .layers import spec_costs

    by_operator: Counter = Counter()
    activations = 0
    for layer in spec_costs(spec, height, width).layers:
        if layer.macs:
            by_operator[_FVCORE_NAMES.get(layer.op, layer.op)] += layer.macs
        if _FVCORE_NAMES.get(layer.op) == "conv":
            activations += math.prod(layer.out_shape)
    return ComputeReport(sum(by_operator.values()), dict(by_operator), "shapes (meta device)", activations)


def count_macs(model: nn.Module, height: int, width: int, device: torch.device | str = "cpu") -> ComputeReport:
    """fvcore MACs, or FlopCounterMode's (with a warning) where fvcore cannot trace the model.

    >>> import fadnet_nas
    >>> model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    >>> round(count_macs(model, 576, 960).gmacs, 2)  # doctest: +SKIP
    1.61
    """
    try:
        return fvcore_macs(model, height, width, device)
    except Exception as exc:  # fvcore's tracer raises many kinds; any of them means "fall back"
        warnings.warn(
            f"fvcore could not count this model ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
            "using torch.utils.flop_counter.FlopCounterMode instead (no batch-norm or grid-sample terms)",
            RuntimeWarning,
            stacklevel=2,
        )
        return flop_counter_macs(model, height, width, device)
