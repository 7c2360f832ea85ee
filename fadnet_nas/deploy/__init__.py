"""Deployment: inference backends and precisions (:mod:`.runtime`), the folded inference copy
(:mod:`.fold`), the compiled backend's own CPU kernels (:mod:`.kernels`; their library built and cached by
:mod:`.kernel_library` and :mod:`.kernel_cache`) and ONNX export (:mod:`.onnx`); ``python -m fadnet_nas.deploy`` is the command."""

from .fold import inference_copy
from .runtime import BACKENDS, DEFAULT_RUNTIME, PRECISIONS, Runner, Runtime, check_runtime, prepare, tune_cpu_allocator

__all__ = ["BACKENDS", "DEFAULT_RUNTIME", "PRECISIONS", "Runner", "Runtime", "check_runtime", "inference_copy", "prepare",
           "tune_cpu_allocator"]
