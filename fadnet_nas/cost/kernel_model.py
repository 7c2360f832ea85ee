"""A kernel-level latency model: time the operators a forward is made of, fit one predictor per kernel type.

The per-layer roofline of :mod:`.profiles` prices a whole device with three numbers; it cannot see
that oneDNN runs a 16-channel full-resolution convolution at a tenth of the rate of a 512-channel
one, nor the staircases of its channel blocking. This model times **kernels**, in the graph, as they
run (nn-Meter's approach, adapted to a network whose structure is fixed and whose widths vary):

1. **Recording.** A forward runs under a ``TorchDispatchMode`` that sees every ATen operator
   (:func:`record_kernels`). Each becomes a :class:`Kernel`: a *kind* (``conv``, ``deconv`` or the
   operator's name: ``cat``, ``add``, ``leaky_relu_``, ``grid_sampler_2d`` …), a *group* (the
   shape that stays fixed when E and D change: kernel size, stride, output size for convolutions;
   output size for the rest) and *features* (input and output channels of a convolution, element
   counts otherwise). On the ``meta`` device this is shape arithmetic (how a spec is predicted); on a
   real device each operator is also timed, synchronised on CUDA (how a device is calibrated).
2. **Calibration.** The kernels of a set of specs spread over (E, D) are timed in situ (so caches,
   layouts and fusion are those of a real forward), the median over ``repeats`` forwards per
   operator. Each specs' whole forward is also timed.
3. **One predictor per kernel type and group** (:class:`KernelPredictor`): a convolution's time as
   ``a·cin·cout + b·cin + c·cout + d`` (MACs, input and output traffic, launch), other kernels as
   ``a·elements + d``; least squares on relative error (numpy). Groups with too few distinct samples
   fall back to one fit per kind over every group (MACs and elements as features).
4. **Prediction** of a spec: the sum of its kernels' predictions, times a scale, plus a per-operator
   overhead (Python and dispatch between kernels), both fitted on the calibration specs'
   whole-forward times: the whole-model measurements check and correct the kernel sum, they never
   replace it.

No library does this for PyTorch CPU kernels (nn-Meter targets TFLite/OpenVINO kernels and needs
scikit-learn); numpy's least squares over a few hundred in-situ samples per kind is enough here.
"""

from __future__ import annotations

import statistics
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any, ClassVar

import numpy as np
import torch

from ..errors import ProfileError
from ..files import Fields
from ..spec.spec import MAX_INPUT_SIZE
from .dispatch import TorchDispatchMode, op_name, returns_an_input, tensors_in

CONV_KINDS = ("conv", "deconv")
#: the channel block of the convolution predictor's staircase term
BLOCK = 16
#: operators that move no data (views, shape queries): counted for the per-operator overhead only
_FREE = ("detach", "alias", "lift_fresh", "view", "_unsafe_view", "as_strided", "slice", "select", "t", "expand",
         "permute", "unsqueeze", "squeeze", "transpose", "split", "chunk", "unbind", "sym_size", "sym_stride")


@dataclass(frozen=True)
class Kernel:
    """One operator of a forward: its kind, the group its shape puts it in, its features, its time."""

    kind: str
    group: tuple
    features: tuple[float, ...]
    seconds: float | None = None


def _kernel(func: Any, name: str, args: tuple, kwargs: dict, inputs: list[torch.Tensor],
            outputs: list[torch.Tensor]) -> Kernel | None:
    if name in _FREE or getattr(func, "is_view", False) or not outputs:
        return None
    out = outputs[0]
    if name in ("convolution", "conv2d", "conv_transpose2d"):
        # aten.conv2d(x, w, b, stride, …), aten.conv_transpose2d(x, w, b, stride, …), aten.convolution(…, transposed, …)
        weight = args[1]
        stride = args[3] if len(args) > 3 else kwargs.get("stride", (1, 1))
        stride = stride if isinstance(stride, (list, tuple)) else (stride, stride)
        transposed = name == "conv_transpose2d" or (name == "convolution" and bool(args[6]))
        cin, cout = (weight.shape[0], weight.shape[1]) if transposed else (weight.shape[1], weight.shape[0])
        group = ("deconv" if transposed else "conv", int(weight.shape[2]), int(stride[0]), *map(int, out.shape[2:]), str(out.dtype))
        return Kernel(group[0], group, (float(cin), float(cout)))
    elements = float(sum(t.numel() for t in inputs) + sum(t.numel() for t in outputs))
    group = (name, *map(int, out.shape[2:4]), str(out.dtype)) if out.dim() == 4 else (name, str(out.dtype))
    return Kernel(name, group, (elements,))


class _KernelRecorder(TorchDispatchMode):
    def __init__(self, timed: bool, device: torch.device) -> None:
        super().__init__()
        self.timed, self.device = timed, device
        self.kernels: list[Kernel] = []
        self.free_ops = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # noqa: ANN001, ANN204
        kwargs = kwargs or {}
        if self.timed and self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        start = time.perf_counter()
        result = func(*args, **kwargs)
        if self.timed and self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        seconds = time.perf_counter() - start
        outputs, inputs, name = tensors_in(result), tensors_in((args, kwargs)), op_name(func)
        kernel = None if returns_an_input(name, inputs, outputs) else _kernel(func, name, args, kwargs, inputs, outputs)
        if kernel is None:
            self.free_ops += 1
        else:
            self.kernels.append(replace(kernel, seconds=seconds) if self.timed else kernel)
        return result


@dataclass
class Recording:
    """The kernels of one forward (with times when it ran on a real device) and its operator count."""

    kernels: list[Kernel]
    free_ops: int

    @property
    def n_ops(self) -> int:
        return len(self.kernels) + self.free_ops


def record_kernels(model: torch.nn.Module, left: torch.Tensor, right: torch.Tensor, timed: bool = False) -> Recording:
    """Run ``model(left, right)`` once under the recorder (eval mode, no autograd)."""
    with torch.inference_mode(), _KernelRecorder(timed, left.device) as recorder:
        model(left, right)
    return Recording(recorder.kernels, recorder.free_ops)


def spec_kernels(model_or_runner: torch.nn.Module, height: int, width: int, dtype: torch.dtype = torch.float32) -> Recording:
    """The kernels of a forward at ``height x width`` on the ``meta`` device: shapes only, no time."""
    channels = getattr(getattr(model_or_runner, "spec", None), "input_channels", 3)
    left = torch.empty(1, channels, height, width, device="meta", dtype=dtype)
    right = torch.empty(1, channels, height, width, device="meta", dtype=dtype)
    with torch.inference_mode():
        model_or_runner(left, right)  # per-module caches, as warm-up fills them before timing
    return record_kernels(model_or_runner, left, right)


def timed_kernels(runner: torch.nn.Module, height: int, width: int, device: torch.device, repeats: int = 3,
                  warmup: int = 1, dtype: torch.dtype = torch.float32) -> Recording:
    """The kernels of a real forward with each one's median time over ``repeats`` recorded forwards."""
    channels = getattr(getattr(runner, "spec", None), "input_channels", 3)
    left = torch.randn(1, channels, height, width, device=device).to(dtype)
    right = torch.randn(1, channels, height, width, device=device).to(dtype)
    with torch.inference_mode():
        for _ in range(warmup):
            runner(left, right)
    runs = [record_kernels(runner, left, right, timed=True) for _ in range(max(repeats, 1))]
    first = runs[0]
    if any(len(r.kernels) != len(first.kernels) for r in runs):
        raise RuntimeError("the forward ran different operators from one call to the next")
    kernels = [Kernel(k.kind, k.group, k.features, statistics.median(r.kernels[i].seconds for r in runs))
               for i, k in enumerate(first.kernels)]
    return Recording(kernels, first.free_ops)


def _design(kind: str, features: np.ndarray, pooled: bool) -> np.ndarray:
    """Columns of the least-squares fit (``pooled``: one fit over every group of the kind)."""
    if kind in CONV_KINDS:
        cin, cout = features[:, 0], features[:, 1]
        if pooled:  # the group's shape is not a constant any more: MACs and traffic need it
            size = features[:, 2] * features[:, 3] * features[:, 4] ** 2
            return np.stack([cin * cout * size, (cin + cout) * features[:, 2] * features[:, 3], np.ones_like(cin)], 1)
        # oneDNN computes channels in blocks of 16 (AVX-512 fp32): time climbs in steps, not along a line
        cin_b, cout_b = np.ceil(cin / BLOCK) * BLOCK, np.ceil(cout / BLOCK) * BLOCK
        return np.stack([cin_b * cout_b, cin * cout, cin, cout, np.ones_like(cin)], 1)
    return np.stack([features[:, 0], np.ones_like(features[:, 0])], 1)


def _fit(design: np.ndarray, seconds: np.ndarray) -> np.ndarray:
    """Least squares on relative error: every sample counts by its percentage, whatever its size."""
    weights = 1.0 / np.maximum(seconds, 1e-9)
    coef, *_ = np.linalg.lstsq(design * weights[:, None], seconds * weights, rcond=None)
    return coef


def _pooled_features(kernel: Kernel) -> tuple[float, ...]:
    if kernel.kind in CONV_KINDS:
        _, k, _, h, w, _ = kernel.group
        return (*kernel.features, float(h), float(w), float(k))
    return kernel.features


@dataclass
class KernelPredictor:
    """Per-group and per-kind least-squares predictors of kernel time (seconds)."""

    groups: dict[tuple, list[float]] = field(default_factory=dict)  # group -> coefficients
    kinds: dict[str, list[float]] = field(default_factory=dict)  # kind -> pooled coefficients
    floors: dict[tuple, float] = field(default_factory=dict)  # group -> fastest time seen (a lower clamp)
    min_samples: int = 4

    @classmethod
    def fit(cls, kernels: Sequence[Kernel], min_samples: int = 4) -> KernelPredictor:
        by_group: dict[tuple, list[Kernel]] = defaultdict(list)
        by_kind: dict[str, list[Kernel]] = defaultdict(list)
        for k in kernels:
            by_group[k.group].append(k)
            by_kind[k.kind].append(k)
        predictor = cls(min_samples=min_samples)
        for group, items in by_group.items():
            features = np.array([k.features for k in items], dtype=float)
            seconds = np.array([k.seconds for k in items], dtype=float)
            predictor.floors[group] = float(seconds.min()) * 0.5
            columns = _design(items[0].kind, features, pooled=False).shape[1]
            if len({tuple(f) for f in features}) >= max(min_samples, columns):
                predictor.groups[group] = _fit(_design(items[0].kind, features, False), seconds).tolist()
        for kind, items in by_kind.items():
            features = np.array([_pooled_features(k) for k in items], dtype=float)
            seconds = np.array([k.seconds for k in items], dtype=float)
            predictor.kinds[kind] = _fit(_design(kind, features, True), seconds).tolist()
        return predictor

    def predict(self, kernel: Kernel) -> float:
        """Seconds for ``kernel``: its group's fit, else its kind's, else 0 (an unseen kind: the overhead prices it)."""
        if kernel.group in self.groups:
            value = float(_design(kernel.kind, np.array([kernel.features], dtype=float), False)[0] @ self.groups[kernel.group])
        elif kernel.kind in self.kinds:
            value = float(_design(kernel.kind, np.array([_pooled_features(kernel)], dtype=float), True)[0]
                          @ self.kinds[kernel.kind])
        else:
            return 0.0
        return max(value, self.floors.get(kernel.group, 0.0))

    def predict_sum(self, recording: Recording) -> float:
        return sum(self.predict(k) for k in recording.kernels)

    def to_dict(self) -> dict[str, Any]:
        return {"min_samples": self.min_samples,
                "groups": [{"group": list(g), "coef": [float(c) for c in coef], "floor_s": self.floors.get(g, 0.0)}
                           for g, coef in self.groups.items()],
                "floors": [{"group": list(g), "floor_s": f} for g, f in self.floors.items() if g not in self.groups],
                "kinds": {kind: [float(c) for c in coef] for kind, coef in self.kinds.items()}}

    @classmethod
    def from_dict(cls, data: Any, fields: Fields | None = None) -> KernelPredictor:
        """The predictor ``to_dict`` wrote, every field checked (errors name the file and the field: ``fields``)."""
        fields = fields or Fields("<kernel predictor>", error=ProfileError)
        fields.mapping(data, ("min_samples", "groups", "floors", "kinds"), required=("kinds",))
        predictor = cls(min_samples=fields.integer("min_samples", data.get("min_samples", 4)))
        for i, row in enumerate(fields.sequence("groups", data.get("groups") or [])):
            at = fields.at(f"groups[{i}]")
            at.mapping(row, ("group", "coef", "floor_s"), required=("group", "coef"))
            group = _group(at, row["group"])
            predictor.groups[group] = _coefficients(at, "coef", row["coef"], _columns(group[0], pooled=False))
            predictor.floors[group] = at.number("floor_s", row.get("floor_s", 0.0), minimum=0.0)
        for i, row in enumerate(fields.sequence("floors", data.get("floors") or [])):
            at = fields.at(f"floors[{i}]")
            at.mapping(row, ("group", "floor_s"), required=("group", "floor_s"))
            predictor.floors[_group(at, row["group"])] = at.number("floor_s", row["floor_s"], minimum=0.0)
        kinds = data["kinds"]
        if not isinstance(kinds, dict):
            raise fields.fail("kinds", f"expected a mapping of kernel kind: coefficients, got a {type(kinds).__name__}")
        for kind, coef in kinds.items():
            predictor.kinds[str(kind)] = _coefficients(fields.at("kinds"), str(kind), coef, _columns(str(kind), pooled=True))
        return predictor


def _columns(kind: str, pooled: bool) -> int:
    """How many coefficients a predictor of ``kind`` has (the columns of :func:`_design`)."""
    return (3 if pooled else 5) if kind in CONV_KINDS else 2


def _group(fields: Fields, value: Any) -> tuple:
    values = fields.sequence("group", value, what="a list: the kernel kind, then its fixed shape")
    if not values or not isinstance(values[0], str) or any(
            isinstance(v, bool) or not isinstance(v, (int, str)) for v in values):
        raise fields.fail("group", f"expected the kernel kind then integers and a dtype name, got {value!r}")
    if values[0] in CONV_KINDS and (len(values) != 6 or not all(isinstance(v, int) for v in values[1:5])):
        raise fields.fail("group", f"a {values[0]} group is [kind, kernel, stride, height, width, dtype], got {value!r}")
    return tuple(values)


def _coefficients(fields: Fields, key: str, value: Any, count: int) -> list[float]:
    values = fields.sequence(key, value, length=count, what=f"a list of {count} coefficients")
    return [fields.number(f"{key}[{i}]", v) for i, v in enumerate(values)]


@dataclass
class KernelLatencyModel:
    """``latency = scale · Σ predicted kernel times + overhead · n_ops`` (milliseconds; see the module docstring).

    A :class:`~fadnet_nas.cost.profiles.LatencyModel`: a device profile predicts with it where it has one.
    """

    file_key: ClassVar[str] = "kernel_model"

    predictor: KernelPredictor
    scale: float = 1.0
    overhead_ms_per_op: float = 0.0
    #: the resolution it was calibrated at (other sizes fall back to its per-kind fits)
    size: tuple[int, int] | None = None

    @classmethod
    def calibrate(cls, recordings: Sequence[Recording], whole_ms: Sequence[float],
                  size: tuple[int, int] | None = None) -> KernelLatencyModel:
        """Fit the predictor on every recording's kernels, then scale and overhead on the whole-forward times
        (recorded at ``size``)."""
        predictor = KernelPredictor.fit([k for r in recordings for k in r.kernels])
        sums = np.array([predictor.predict_sum(r) * 1e3 for r in recordings])
        ops = np.array([r.n_ops for r in recordings], dtype=float)
        y = np.array(whole_ms, dtype=float)
        weights = 1.0 / y
        design = np.stack([sums, ops], 1) * weights[:, None]
        (scale, overhead), *_ = np.linalg.lstsq(design, y * weights, rcond=None)
        if overhead < 0 or scale <= 0:  # keep it physical: no negative per-op cost
            overhead = 0.0
            scale = float(np.sum(sums * y * weights**2) / np.sum((sums * weights) ** 2))
        return cls(predictor, float(scale), float(overhead), size)

    def predict_ms(self, recording: Recording) -> float:
        return self.scale * self.predictor.predict_sum(recording) * 1e3 + self.overhead_ms_per_op * recording.n_ops

    def predict_spec_ms(self, spec: Any, height: int, width: int, precision: str = "fp32", costs: Any = None) -> float:
        """Predicted latency of ``spec``: its kernels, recorded on the meta device (``costs`` are not needed)."""
        return self.predict_ms(spec_kernels_of(spec, height, width, precision))

    def to_dict(self) -> dict[str, Any]:
        data = {"kind": "kernel-level", "scale": self.scale, "overhead_ms_per_op": self.overhead_ms_per_op,
                "predictor": self.predictor.to_dict()}
        if self.size is not None:
            data["height"], data["width"] = self.size
        return data

    @classmethod
    def from_dict(cls, data: Any, fields: Fields | None = None) -> KernelLatencyModel:
        """The model ``to_dict`` wrote, every field checked: a scale > 0, an overhead >= 0, finite coefficients of
        the documented count, a ``kinds`` mapping with the convolutions (errors name the file and the field).

        The convolution kinds are required here, of a model that prices whole forwards, not of every
        :class:`KernelPredictor`: a predictor fitted on some kernels alone is a valid one."""
        fields = fields or Fields("<kernel model>", error=ProfileError)
        fields.mapping(data, ("kind", "scale", "overhead_ms_per_op", "predictor", "height", "width"),
                       required=("scale", "overhead_ms_per_op", "predictor"))
        if data.get("kind", "kernel-level") != "kernel-level":
            raise fields.fail("kind", f"expected 'kernel-level', got {data['kind']!r}")
        size = (fields.integer("height", fields.present(data, "height"), maximum=MAX_INPUT_SIZE),
                fields.integer("width", fields.present(data, "width"), maximum=MAX_INPUT_SIZE))
        predictor = KernelPredictor.from_dict(data["predictor"], fields.at("predictor"))
        missing = [kind for kind in CONV_KINDS if kind not in predictor.kinds]
        if missing:  # every forward of the network runs both: a model without them cannot price one
            raise fields.at("predictor").fail("kinds", f"has no predictor of {', '.join(map(repr, missing))} kernels, "
                                                       "which every FADNet++ forward runs")
        return cls(predictor, fields.number("scale", data["scale"], positive=True),
                   fields.number("overhead_ms_per_op", data["overhead_ms_per_op"], minimum=0.0), size)


def spec_kernels_of(spec: Any, height: int, width: int, precision: str = "fp32") -> Recording:
    """The kernels ``spec``'s eval forward runs at ``height x width`` in ``precision`` (meta device, cached)."""
    return _spec_kernels_cached(spec, int(height), int(width), precision)


@lru_cache(maxsize=256)
def _spec_kernels_cached(spec: Any, height: int, width: int, precision: str) -> Recording:
    from ..deploy.runtime import Runner, Runtime
    from ..model import build_model

    with torch.device("meta"):
        model = build_model(spec)
    # the runner a calibration times (its input casts are operators too), here on shapes only
    runner = Runner(model.eval(), Runtime("eager", precision), torch.device("meta"))
    return spec_kernels(runner, height, width)
