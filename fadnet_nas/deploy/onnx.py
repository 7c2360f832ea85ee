"""ONNX export of a spec's model, and ONNX Runtime sessions of it.

The graph is made by PyTorch's TorchScript-based exporter at **opset 17**: the first opset with
every operator the network needs in the form ONNX Runtime and TensorRT 8.5+ run (``GridSample``
arrived in opset 16; 17 is the newest TensorRT on JetPack 5 parses fully). It is the folded
inference copy (:func:`~fadnet_nas.deploy.fold.inference_copy`: BatchNorm folded into the
convolutions), with the correlation written in standard operators (pad, slice, mul, mean,
concat) and the warp as ``GridSample``, so no custom operator is needed. The input size is fixed
at export (the correlation's narrow-input rule depends on the feature width, and TensorRT builds
an engine per shape anyway): export once per deployment resolution.

Inputs ``left`` and ``right`` are ``(B, 3, H, W)`` float views normalised with ImageNet's mean and
std, H and W multiples of 64 (pad others with :class:`fadnet_nas.InputPadder`, replicate on the
bottom and right, and crop the output back); the output ``disparity`` is ``(B, 1, H, W)`` in
pixels. The model's ``metadata_props`` say all this (see :func:`metadata`).
"""

from __future__ import annotations

import io
import json
import os
import warnings
from pathlib import Path

import torch

from .. import __version__
from ..data import IMAGENET_MEAN, IMAGENET_STD
from ..errors import UsageError
from ..files import atomic_save
from ..model import FADNet
from ..spec import dumps_spec
from ..spec.size import SIZE_MULTIPLE
from .fold import inference_copy

OPSET = 17
EXPORT_PRECISIONS = ("fp32", "fp16")


def metadata(model: FADNet, height: int, width: int, batch: int, precision: str) -> dict[str, str]:
    """What an exported model records about itself (ONNX ``metadata_props``, all strings)."""
    spec = model.spec
    return {
        "fadnet_nas.version": __version__,
        "fadnet_nas.spec_name": spec.name,
        "fadnet_nas.spec_hash": spec.content_hash,
        "fadnet_nas.spec_yaml": dumps_spec(spec),
        "fadnet_nas.input_shape": json.dumps([batch, spec.input_channels, height, width]),
        "fadnet_nas.input_size_rule": (f"height and width multiples of {SIZE_MULTIPLE}; pad other sizes by replicating "
                                       "the bottom rows and right columns (fadnet_nas.InputPadder) and crop the "
                                       "disparity back"),
        "fadnet_nas.normalisation": json.dumps({"mean": IMAGENET_MEAN, "std": IMAGENET_STD, "scale": "RGB / 255",
                                                "layout": "NCHW, RGB"}),
        "fadnet_nas.output": "disparity (B, 1, H, W), float, in pixels of the input resolution",
        "fadnet_nas.precision": precision,
        "fadnet_nas.opset": str(OPSET),
        "fadnet_nas.batchnorm": "folded into the convolutions",
    }


def export_onnx(model: FADNet, path: str | os.PathLike, height: int, width: int, batch: int = 1,
                precision: str = "fp32", folded: bool = False) -> Path:
    """Write ``model`` as an ONNX file at ``path`` (atomically) and check it with ``onnx.checker``.

    ``folded``: ``model`` already is an :func:`inference_copy` with ``cunet.standard_ops`` set.
    """
    import onnx

    if precision not in EXPORT_PRECISIONS:
        raise UsageError(f"ONNX export writes {' or '.join(EXPORT_PRECISIONS)}, not {precision!r} (the opset-{OPSET} "
                         "Conv has no bfloat16; export fp32 and let the runtime choose, e.g. TensorRT's fp16 mode)",
                         field="precision")
    if height % SIZE_MULTIPLE or width % SIZE_MULTIPLE:
        raise UsageError(f"the exported size must be a multiple of {SIZE_MULTIPLE}, got {height}x{width}", field="size")
    if not folded:
        model = inference_copy(model)
        model.cunet.standard_ops = True
    dtype = torch.float16 if precision == "fp16" else torch.float32
    model = model.to(dtype).set_memory_format(torch.contiguous_format)
    channels = model.spec.input_channels
    example = (torch.randn(batch, channels, height, width, dtype=dtype), torch.randn(batch, channels, height, width, dtype=dtype))
    path = Path(path)
    # exported into memory, so the only file written is the target's (atomically, checked): no scratch file in
    # the system's temporary folder, whose disk may fill up apart from the target's
    buffer = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # the exporter's notes on constant folding and tracing
        torch.onnx.export(model, example, buffer, opset_version=OPSET, dynamo=False,
                          input_names=["left", "right"], output_names=["disparity"], do_constant_folding=True)
    proto = onnx.load_from_string(buffer.getvalue())
    for key, value in metadata(model, height, width, batch, precision).items():
        proto.metadata_props.add(key=key, value=value)
    proto.producer_name = "fadnet_nas"
    onnx.checker.check_model(proto)
    data = proto.SerializeToString()
    atomic_save(path, lambda handle: handle.write(data))
    return path


def ort_session(path: str | os.PathLike, device: torch.device | str = "cpu", threads: int | None = None):  # noqa: ANN201
    """An ONNX Runtime session of ``path`` with every graph optimisation, on ``device``'s provider."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.intra_op_num_threads = threads or torch.get_num_threads()
    options.log_severity_level = 3
    # no busy-waiting between runs: a spinning pool steals the cores from whatever runs next in the process
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    providers = ["CUDAExecutionProvider"] if torch.device(device).type == "cuda" else []
    return ort.InferenceSession(str(path), options, providers=[*providers, "CPUExecutionProvider"])
