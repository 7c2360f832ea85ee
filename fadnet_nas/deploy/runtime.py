"""Backends and precisions of inference: how a trained spec runs when it is deployed or timed.

A :class:`Runtime` is a ``(backend, precision)`` pair; :func:`prepare` turns a model into a callable
``runner(left, right) -> disparity`` (float32, ``(B, 1, H, W)``) that runs it that way:

============  =============================================================================
``eager``     the PyTorch model as built (``fp32``), or a bfloat16 copy of it (``bf16``)
``compiled``  :func:`~fadnet_nas.deploy.fold.inference_copy` (BatchNorm folded, plain convs,
              channels-last) compiled by ``torch.compile`` (Inductor, with weight freezing: oneDNN
              convolutions fused with their bias, activation and residual add); on the CPU in
              ``fp32`` the narrow full-resolution layers, the decoders' level-0 head and the warp
              are first replaced by the project's own kernels (:mod:`fadnet_nas.deploy.kernels`);
              ``bf16`` casts the folded copy, which on CPUs with AMX runs the convolutions on the
              matrix units
``onnxruntime``  the folded copy exported to ONNX (:mod:`fadnet_nas.deploy.onnx`), one session
              per input size, run by ONNX Runtime (``fp32``; its CPU provider has no bf16 convolutions)
============  =============================================================================

Every runner warps the right view and computes the photometric error in float32 whatever the
precision (PyTorch's CPU ``grid_sample`` gives NaN in bfloat16). On Linux, preparing a runner
for the CPU also raises glibc's mmap threshold (:func:`tune_cpu_allocator`): without it every
full-resolution activation is a fresh ``mmap`` whose pages fault in on first touch, which took
about 13 % of FADNet-T's CPU forward here.
"""

from __future__ import annotations

import contextlib
import copy
import ctypes
import functools
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor, nn

from ..errors import UsageError
from ..model import FADNet
from .fold import inference_copy
from .kernel_library import kernel_available
from .kernels import use_thin_convs

BACKENDS = ("eager", "compiled", "onnxruntime")
PRECISIONS = ("fp32", "bf16")
DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16, "fp16": torch.float16}


@dataclass(frozen=True)
class Runtime:
    """How a model runs: a backend of :data:`BACKENDS` and a precision of :data:`PRECISIONS`."""

    backend: str = "eager"
    precision: str = "fp32"

    @property
    def label(self) -> str:
        return f"{self.backend}/{self.precision}"

    @property
    def dtype(self) -> torch.dtype:
        return DTYPES[self.precision]

    def to_dict(self) -> dict[str, str]:
        return {"backend": self.backend, "precision": self.precision}


DEFAULT_RUNTIME = Runtime()


def onnxruntime_available() -> bool:
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def compiler_problem(cxx: str | None = None) -> str | None:
    """Why the C++ compiler ``torch.compile`` would use (``cxx``, default ``$CXX``, else ``g++``: Inductor's own
    rule) cannot build its code, or None when it compiles a small library."""
    name = cxx or os.environ.get("CXX") or "g++"
    return _compiler_problem(name, shutil.which(name))


@functools.lru_cache(maxsize=8)
def _compiler_problem(name: str, path: str | None) -> str | None:
    where = f"CXX={name}" if os.environ.get("CXX") else f"{name} (the default; set CXX to choose another)"
    if path is None:
        return f"{where} is not found" + ("" if os.sep in name else " on PATH")
    with tempfile.TemporaryDirectory(prefix="fadnet-cxx-") as folder:
        source, library = Path(folder) / "probe.cpp", Path(folder) / "probe.so"
        source.write_text("extern \"C\" int fadnet_probe(int x) { return x + 1; }\n")
        try:
            result = subprocess.run([path, "-shared", "-fPIC", str(source), "-o", str(library)], capture_output=True,
                                    text=True, timeout=120)
        except (OSError, subprocess.SubprocessError) as exc:
            return f"{where} cannot be run ({exc})"
        if result.returncode != 0 or not library.is_file():
            last = (result.stderr.strip().splitlines() or [f"exit status {result.returncode}"])[-1]
            return f"{where} does not compile C++ ({last})"
    return None


def check_runtime(backend: str = "eager", precision: str = "fp32", device: torch.device | str | None = None) -> Runtime:
    """Validate a backend and precision pair for ``device``; one-line errors name the field (``backend``, ``precision``).

    ``compiled`` needs a working C++ compiler (Inductor generates and builds C++ for the CPU): without one it is
    refused here, in one line, rather than falling back to ``eager`` (a latency measured or predicted for one
    backend must not be another's).
    """
    if backend not in BACKENDS:
        raise UsageError(f"{backend!r} is not one of {', '.join(BACKENDS)}", field="backend")
    if precision not in PRECISIONS:
        raise UsageError(f"{precision!r} is not one of {', '.join(PRECISIONS)}", field="precision")
    device = torch.device(device) if device is not None else None
    if backend == "compiled":
        problem = compiler_problem()
        if problem:
            raise UsageError(f"backend compiled: torch.compile builds C++ and needs a C++ compiler, but {problem}; "
                             "install g++ or set CXX to a compiler, or choose the eager (or onnxruntime) backend",
                             field="backend")
    if backend == "onnxruntime":
        if not onnxruntime_available():
            raise UsageError("backend onnxruntime: needs the onnx extra (pip install 'fadnet-nas[onnx]')", field="backend")
        if precision != "fp32":
            raise UsageError("backend onnxruntime: its CPU provider has no bfloat16 convolutions; "
                             "use precision fp32, or the compiled backend in bf16", field="backend")
        if device is not None and device.type == "cuda":
            import onnxruntime

            if "CUDAExecutionProvider" not in onnxruntime.get_available_providers():
                raise UsageError("backend onnxruntime: this onnxruntime has no CUDAExecutionProvider "
                                 "(install onnxruntime-gpu, or run on the CPU)", field="backend")
    return Runtime(backend, precision)


_ALLOCATOR_TUNED = False


def tune_cpu_allocator() -> bool:
    """Keep freed activations in glibc's heap instead of returning them to the OS (Linux only).

    Raises ``M_MMAP_THRESHOLD`` to its 32 MiB maximum and ``M_TRIM_THRESHOLD`` to 1 GiB, as the
    environment variables ``MALLOC_MMAP_THRESHOLD_``/``MALLOC_TRIM_THRESHOLD_`` would. Idempotent;
    returns whether the settings are in force.
    """
    global _ALLOCATOR_TUNED
    if _ALLOCATOR_TUNED or not sys.platform.startswith("linux"):
        return _ALLOCATOR_TUNED
    try:
        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3
        _ALLOCATOR_TUNED = bool(libc.mallopt(m_mmap_threshold, 32 * 1024 * 1024)) and bool(
            libc.mallopt(m_trim_threshold, 1 << 30))
    except (OSError, AttributeError):  # not glibc
        _ALLOCATOR_TUNED = False
    return _ALLOCATOR_TUNED


def _freezing():  # noqa: ANN202 - a config-patch context manager
    import torch._inductor.config as inductor_config

    return inductor_config.patch(freezing=True)


class Runner(nn.Module):
    """``runner(left, right)``: the eval-mode float32 disparity of ``model`` run as ``runtime`` says.

    It stays in eval mode whatever ``train()`` is called with (latency timing calls it), and keeps
    the spec as ``runner.spec`` so that it can stand in for the model.
    """

    def __init__(self, model: FADNet, runtime: Runtime, device: torch.device) -> None:
        super().__init__()
        self.spec = model.spec
        self.runtime = runtime
        self.device = device
        self.dtype = runtime.dtype
        self._sessions: dict[tuple[int, int, int], object] = {}
        if runtime.backend == "eager":
            inner = model.eval() if runtime.precision == "fp32" else copy.deepcopy(model).eval().to(self.dtype)
            self.inner: nn.Module | None = inner.to(device)
        elif runtime.backend == "compiled":
            folded = inference_copy(model, self.dtype).to(device)
            if device.type == "cpu" and runtime.precision == "fp32" and kernel_available():
                use_thin_convs(folded)  # the narrow full-resolution layers and the warp as our own CPU kernels
            # freezing (weights as constants: oneDNN prepacking, fused conv + bias + activation) is set around
            # every call, not passed as torch.compile(options=...): compilation happens at the first call
            # (and at a new input size), and the options dict was measured not to reach it there
            self.inner = torch.compile(folded, dynamic=False)
        else:
            self.folded = inference_copy(model).to("cpu")
            self.folded.cunet.standard_ops = True
            self.inner = None
            self._workdir = tempfile.TemporaryDirectory(prefix="fadnet-ort-")

    def train(self, mode: bool = True) -> Runner:  # always eval: a deployed model has no train mode
        return self

    def _session(self, batch: int, height: int, width: int):  # noqa: ANN202 - onnxruntime.InferenceSession
        key = (batch, height, width)
        if key not in self._sessions:
            from .onnx import export_onnx, ort_session

            path = Path(self._workdir.name) / f"model-{batch}x{height}x{width}.onnx"
            export_onnx(self.folded, path, height, width, batch=batch, folded=True)
            self._sessions[key] = ort_session(path, self.device)
        return self._sessions[key]

    def forward(self, left: Tensor, right: Tensor) -> Tensor:
        if self.inner is None:
            session = self._session(left.shape[0], left.shape[2], left.shape[3])
            feed = {"left": left.float().contiguous().cpu().numpy(), "right": right.float().contiguous().cpu().numpy()}
            return torch.from_numpy(session.run(None, feed)[0]).to(left.device)
        with _freezing() if self.runtime.backend == "compiled" else contextlib.nullcontext():
            return self.inner(left.to(self.dtype), right.to(self.dtype)).float()


def prepare(model: FADNet, runtime: Runtime = DEFAULT_RUNTIME, device: torch.device | str = "cpu") -> Runner:
    """A :class:`Runner` of ``model`` (which it may share: eager fp32 runs ``model`` itself).

    >>> import fadnet_nas, torch
    >>> model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    >>> runner = prepare(model, Runtime("eager", "fp32"))
    >>> runner(torch.zeros(1, 3, 64, 128), torch.zeros(1, 3, 64, 128)).shape
    torch.Size([1, 1, 64, 128])
    """
    device = torch.device(device)
    check_runtime(runtime.backend, runtime.precision, device)
    if device.type == "cpu":
        tune_cpu_allocator()
    # copies made under inference_mode would be inference tensors, which cannot track versions
    with torch.inference_mode(False), torch.no_grad():
        return Runner(model, runtime, device)
