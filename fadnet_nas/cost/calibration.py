"""Calibrating a device profile on the device itself: time specs, fit, check on held-out specs.

:func:`profile_device` times a calibration set of specs (ratio pairs E:D of one base spec) with
:func:`fadnet_nas.cost.timing.measure_latency`, fits the per-layer latency model of
:mod:`fadnet_nas.cost.profiles`, then times held-out specs it did not fit on and records how well
the model predicts them. ``python -m fadnet_nas.profile`` is its command.
"""

from __future__ import annotations

import dataclasses
import datetime
import platform
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from ..deploy.runtime import DEFAULT_RUNTIME, Runtime, prepare
from ..errors import UsageError
from ..model import build_model
from ..spec import Spec
from .kernel_model import KernelLatencyModel, timed_kernels
from .profiles import DeviceProfile, LatencyPoint, calibrate, mape
from .timing import measure_latency

DEFAULT_CALIBRATION = "1:1,2:1,4:4,8:8,16:16,2:8,8:2"
#: The kernel-level model's default: 16 pairs spread over E, D in 1..12 (with the staircase in mind:
#: both sides of every 16-channel block of the full-resolution decoder) and the largest published one.
KERNEL_CALIBRATION = "1:1,2:1,1:3,3:2,4:4,6:3,2:8,8:2,8:8,12:6,5:12,12:12,1:10,10:1,3:7,7:11,16:16"
#: in-graph forwards per calibration spec whose per-kernel medians are the samples
KERNEL_REPEATS = 3
#: With fewer than 3 calibration points the balance P/B gets this prior (MACs/byte, sigma).
FALLBACK_BALANCE_PRIOR = (10.0, float(np.log(4.0)))


def parse_ratio_pairs(text: str, what: str = "calibration pairs") -> list[tuple[int, int]]:
    """``"1:1,4:4"`` -> ``[(1, 1), (4, 4)]``; anything else is a :class:`UsageError` about ``what``."""
    pairs = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        try:
            e, d = (int(v) for v in item.split(":"))
        except ValueError:
            raise UsageError(f"expected E:D pairs like 1:1,4:4, got {item!r}", field=what) from None
        if e < 1 or d < 1:
            raise UsageError(f"{item!r}: E and D must be at least 1", field=what)
        pairs.append((e, d))
    if not pairs:
        raise UsageError("no E:D pairs given", field=what)
    return pairs


def holdout_pairs(count: int, exclude: Sequence[tuple[int, int]], seed: int = 0, max_ratio: int = 16) -> list[tuple[int, int]]:
    """``count`` distinct random (E, D) pairs in [1, max_ratio]² not in ``exclude`` (seeded)."""
    rng = np.random.default_rng(seed)
    pool = [(e, d) for e in range(1, max_ratio + 1) for d in range(1, max_ratio + 1) if (e, d) not in set(exclude)]
    if count > len(pool):
        raise UsageError(f"at most {len(pool)} held-out pairs are available, asked for {count}", field="held-out pairs")
    return [pool[i] for i in rng.choice(len(pool), size=count, replace=False)]


def describe_device(device: torch.device) -> str:
    """The hardware and software a measurement ran on, as a profile records it."""
    torch_part = f"PyTorch {torch.__version__}"
    if device.type == "cuda":
        cuda = f"CUDA {torch.version.cuda}, cuDNN {torch.backends.cudnn.version()}"
        return f"{torch.cuda.get_device_name(device)}; {torch_part}, {cuda}"
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu} ({torch.get_num_threads()} threads); {torch_part}"


def measure_points(base: Spec, pairs: Sequence[tuple[int, int]], height: int, width: int, device: torch.device,
                   warmup: int = 3, repeats: int = 10, progress: bool = True, label: str = "measuring",
                   runtime: Runtime = DEFAULT_RUNTIME, kernels: list | None = None) -> list[LatencyPoint]:
    """Time ``base`` with each (E, D) in ``pairs``: one :class:`LatencyPoint` each."""
    from tqdm import tqdm

    specs = [base.replace(encoder_ratio=e, decoder_ratio=d) for e, d in pairs]  # validate all first
    description = describe_device(device)
    today = datetime.date.today().isoformat()
    # one untimed forward first: the process's first forward pays one-off library set-up
    measure_latency(build_model(specs[0]), height, width, device, warmup=1, repeats=1, runtime=runtime)
    points = []
    for spec in tqdm(specs, desc=label, unit="spec", disable=not progress, file=sys.stderr):
        model = build_model(spec)
        if kernels is not None:  # the kernel-level model's samples: every operator timed in the graph
            kernels.append(timed_kernels(prepare(model, runtime, device), height, width, device, KERNEL_REPEATS, 1,
                                         runtime.dtype))
        report = measure_latency(model, height, width, device, warmup=warmup, repeats=repeats, runtime=runtime)
        del model
        details = {"repeats": repeats, "warmup": warmup, "min_ms": round(report.min_ms, 4),
                   "p90_ms": round(report.p90_ms, 4), "threads": report.threads, "torch_device": str(device),
                   "backend": runtime.backend, "precision": runtime.precision, "torch": str(torch.__version__)}
        points.append(LatencyPoint(spec, height, width, report.median_ms,
                                   "python -m fadnet_nas.profile (median of eval-mode forwards, fadnet_nas.cost.timing)",
                                   today, description, details))
    return points


def profile_device(name: str, base: Spec, calibration: Sequence[tuple[int, int]], holdout: Sequence[tuple[int, int]],
                   height: int, width: int, device: torch.device, warmup: int = 3, repeats: int = 10,
                   balance: float | None = None, created_by: str = "", progress: bool = True,
                   runtime: Runtime = DEFAULT_RUNTIME, kernel_level: bool = True,
                   balance_given: str = "given") -> DeviceProfile:
    """Measure, fit on ``calibration``, evaluate on ``holdout``: a complete measured profile.

    ``balance``: a fixed balance P/B instead of a fitted one, recorded with the source ``balance_given``.

    ``kernel_level`` (eager backends only: the compiled and ONNX Runtime graphs hide their kernels from
    PyTorch's dispatcher) also times every kernel of the calibration forwards and predicts with the
    kernel-level model of :mod:`.kernel_model`; the roofline is fitted on the same points either way.
    """
    if kernel_level and runtime.backend != "eager":
        raise UsageError(f"latency model kernel: the {runtime.backend} backend runs kernels PyTorch's dispatcher "
                         "cannot see; use the roofline model with it", field="latency model")
    recordings: list | None = [] if kernel_level else None
    points = measure_points(base, calibration, height, width, device, warmup, repeats, progress, "calibration", runtime,
                            recordings)
    prior = FALLBACK_BALANCE_PRIOR if balance is None and len(points) < 3 else None
    source = balance_given if balance is not None else (
        f"fitted, prior {prior[0]:g} MAC/byte (sigma ln 4): fewer than 3 points" if prior else "fitted")
    profile = calibrate(name, describe_device(device), points, balance=balance, balance_prior=prior,
                        balance_source=source, created_by=created_by)
    kernel_model = KernelLatencyModel.calibrate(recordings, [p.latency_ms for p in points], (height, width)) \
        if kernel_level else None
    if kernel_model is not None:  # its in-sample errors replace the roofline's
        fit_errors = tuple(kernel_model.predict_ms(r) / p.latency_ms - 1.0 for r, p in zip(recordings, points))
        profile = dataclasses.replace(profile, fit_errors=fit_errors, loo_errors=())
    profile = dataclasses.replace(profile, backend=runtime.backend, precision=runtime.precision, model=kernel_model)
    held = measure_points(base, holdout, height, width, device, warmup, repeats, progress, "held-out", runtime) \
        if holdout else []
    rows = []
    for point in held:
        predicted = profile.predict_spec_ms(point.spec, height, width)
        rows.append({"encoder_ratio": point.spec.encoder_ratio, "decoder_ratio": point.spec.decoder_ratio,
                     "height": height, "width": width, "measured_ms": round(point.latency_ms, 4),
                     "predicted_ms": round(predicted, 4), "error": round(predicted / point.latency_ms - 1.0, 6),
                     "source": point.source, "date": point.date, "details": point.details})
    return dataclasses.replace(profile, holdout=tuple(rows), created_by=created_by)


def format_report(profile: DeviceProfile) -> str:
    """The text ``python -m fadnet_nas.profile`` prints: the model, every point, the errors."""
    m = profile.roofline
    lines = [f"profile '{profile.name}': {profile.description}",
             f"model    P {m.macs_per_s / 1e9:.1f} GMAC/s, B {m.bytes_per_s / 1e9:.2f} GB/s "
             f"(balance {m.balance_macs_per_byte:.2f} MAC/byte, {m.balance_source}), "
             f"overhead {m.overhead_ms_per_layer * 1e3:.2f} us/layer"]
    k = profile.model
    if isinstance(k, KernelLatencyModel):
        lines[-1] = lines[-1].replace("model    ", "roofline ")
        lines.append(f"model    kernel-level at {k.size[0]}x{k.size[1]}: "
                     f"{len(k.predictor.groups)} kernel groups, {len(k.predictor.kinds)} kinds; scale {k.scale:.3f}, "
                     f"overhead {k.overhead_ms_per_op * 1e3:.1f} us/op ({profile.backend}/{profile.precision})")
    for point, fit_error, loo in zip(profile.points, profile.fit_errors, list(profile.loo_errors) or [None] * len(profile.points)):
        loo_text = f", leave-one-out {100 * loo:+.1f} %" if loo is not None else ""
        predicted = point.latency_ms * (1 + fit_error)
        lines.append(f"  fit  E={point.spec.encoder_ratio:<2} D={point.spec.decoder_ratio:<2} measured {point.latency_ms:9.2f} ms"
                     f"  predicted {predicted:9.2f} ms ({100 * fit_error:+.1f} %{loo_text})")
    if profile.loo_errors:
        lines.append(f"leave-one-out MAPE {profile.loo_mape:.1f} % on {len(profile.points)} calibration points")
    for row in profile.holdout:
        lines.append(f"  held E={row['encoder_ratio']:<2} D={row['decoder_ratio']:<2} measured {row['measured_ms']:9.2f} ms"
                     f"  predicted {row['predicted_ms']:9.2f} ms ({100 * row['error']:+.1f} %)")
    if profile.holdout:
        lines.append(f"held-out MAPE {mape([r['error'] for r in profile.holdout]):.1f} % on {len(profile.holdout)} specs")
    return "\n".join(lines)
