"""Measuring inference latency on a local device, with a documented protocol.

Protocol: batch 1, eval mode, ``torch.inference_mode()``, random normalised inputs at the
target resolution; ``warmup`` untimed forwards (cuDNN autotuning and allocator growth happen
there), then ``repeats`` timed forwards, each bracketed by ``torch.cuda.synchronize`` on GPU.
The median is the figure; the spread (min, 10th and 90th percentile) is kept with it.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import torch
from torch import nn

if TYPE_CHECKING:
    from ..deploy.runtime import Runtime


@dataclass(frozen=True)
class LatencyReport:
    """Timing of one model at one resolution on one device (milliseconds)."""

    median_ms: float
    min_ms: float
    p10_ms: float
    p90_ms: float
    repeats: int
    warmup: int
    device: str
    height: int
    width: int
    threads: int
    backend: str = "eager"
    precision: str = "fp32"

    def to_dict(self) -> dict:
        return asdict(self)


def _synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _percentile(sorted_values: list[float], q: float) -> float:
    index = min(len(sorted_values) - 1, max(0, round(q * (len(sorted_values) - 1))))
    return sorted_values[index]


def measure_latency(model: nn.Module, height: int, width: int, device: torch.device | str = "cpu",
                    warmup: int = 3, repeats: int = 10, runtime: Runtime | None = None) -> LatencyReport:
    """Median eval-mode forward time of ``model`` at ``height x width`` on ``device``.

    ``runtime`` (default eager fp32) is the backend and precision it runs with
    (:func:`fadnet_nas.deploy.prepare`); the first forward of a compiled or ONNX Runtime model,
    which compiles or exports it, is never timed.

    >>> import fadnet_nas
    >>> model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    >>> measure_latency(model, 128, 256, repeats=3).median_ms > 0  # doctest: +SKIP
    True
    """
    if repeats < 1:
        raise ValueError("repeats must be >= 1")
    from ..deploy.runtime import DEFAULT_RUNTIME, prepare

    device = torch.device(device)
    runtime = runtime or DEFAULT_RUNTIME
    was_training = model.training
    model.eval().to(device)
    channels = getattr(getattr(model, "spec", None), "input_channels", 3)
    runner = prepare(model, runtime, device) if hasattr(model, "spec") else model
    if runtime.backend != "eager":
        warmup = max(warmup, 1)
    left = torch.randn(1, channels, height, width, device=device)
    right = torch.randn(1, channels, height, width, device=device)
    times = []
    try:
        with torch.inference_mode():
            for _ in range(warmup):
                runner(left, right)
            _synchronize(device)
            for _ in range(repeats):
                start = time.perf_counter()
                runner(left, right)
                _synchronize(device)
                times.append((time.perf_counter() - start) * 1e3)
    finally:
        model.train(was_training)
    ordered = sorted(times)
    return LatencyReport(
        median_ms=statistics.median(ordered), min_ms=ordered[0], p10_ms=_percentile(ordered, 0.1),
        p90_ms=_percentile(ordered, 0.9), repeats=repeats, warmup=warmup, device=str(device),
        height=height, width=width, threads=torch.get_num_threads(), backend=runtime.backend, precision=runtime.precision,
    )


def measure_peak_macs_per_s(device: torch.device | str = "cpu", size: int | None = None, repeats: int = 10,
                            dtype: torch.dtype = torch.float32) -> float:
    """The fastest fp32 matrix-multiply rate seen on ``device`` (multiply-accumulates per second).

    Used as the ceiling of a FLOP-based latency *lower bound* (MACs / peak): a convolution runs
    no faster than the device's best GEMM. On CUDA the GEMM is timed with TF32 allowed whenever
    cuDNN may use TF32 for convolutions (PyTorch's default), so the ceiling covers that too.

    >>> measure_peak_macs_per_s("cpu", size=256, repeats=2) > 0
    True
    """
    device = torch.device(device)
    n = size or (4096 if device.type == "cuda" else 1024)
    a = torch.randn(n, n, device=device, dtype=dtype)
    b = torch.randn(n, n, device=device, dtype=dtype)
    previous = torch.backends.cuda.matmul.allow_tf32
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32
    try:
        with torch.inference_mode():
            for _ in range(2):
                a @ b
            _synchronize(device)
            best = float("inf")
            for _ in range(max(repeats, 1)):
                start = time.perf_counter()
                a @ b
                _synchronize(device)
                best = min(best, time.perf_counter() - start)
    finally:
        torch.backends.cuda.matmul.allow_tf32 = previous
    return n ** 3 / best
