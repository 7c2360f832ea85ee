"""Thin convolutions for the CPU: FADNet's narrow full-resolution layers, vectorised over the width.

oneDNN vectorises a convolution over its output channels; FADNet-T/S/M's decoder layers at 1/1 and
1/2 have 1 to 16 outputs, so most of each vector is empty there (see README, "Inference").
:func:`thin_conv` computes such a stride-1 convolution with the image width in the vectors instead
(``thin_conv.cpp``), and reads its input from several tensors as if they were concatenated along
the channels, so the decoder's ``cat(upconv, upflow, skip)`` is never written out.

The kernel is C++ built on first use with the C++ compiler that ``torch.compile`` also needs on the
CPU (``$CXX``, else ``g++``), with ``-O3 -march=native -fopenmp``, and cached under
``$FADNET_NAS_CACHE`` (default ``~/.cache/fadnet_nas``) by a hash of its source, the compiler and the
CPU. Without a compiler, or where the build fails, :func:`thin_conv` computes the same with
``torch.nn.functional.conv2d`` (one warning says so); :func:`kernel_available` tells which.

:class:`ThinConv` is the module the compiled backend puts in place of those layers
(:func:`use_thin_convs`); ``torch.ops.fadnet_nas.thin_conv`` is an opaque operator to ``torch.compile``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import warnings
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn

SOURCE = Path(__file__).with_name("thin_conv.cpp")
FLAGS = ("-O3", "-march=native", "-fopenmp", "-shared", "-fPIC", "-std=c++17")
ACTIVATIONS = {"none": 0, "relu": 1, "leaky_relu": 2}
#: the widest output the kernel is used for: from 24 outputs on oneDNN's own vectors are full enough
MAX_OUT_CHANNELS = 16
#: the same for RB-NetS's 7x7 stride-2 input layer: at 16 outputs oneDNN was 2x faster than the kernel
STRIDED_MAX_OUT_CHANNELS = 8


class _Piece(ctypes.Structure):
    _fields_ = [("data", ctypes.c_void_p), ("sb", ctypes.c_int64), ("sc", ctypes.c_int64), ("sy", ctypes.c_int64),
                ("sx", ctypes.c_int64), ("channels", ctypes.c_int32)]


_LOCK = threading.Lock()
_LIBRARY: ctypes.CDLL | None = None
_TRIED = False


def cache_dir() -> Path:
    root = os.environ.get("FADNET_NAS_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache",
                                                              "fadnet_nas")
    return Path(root) / "kernels"


def _cpu_identity() -> str:
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor()
    keep = [line for line in lines if line.startswith(("model name", "flags"))][:2]
    return "\n".join(keep)


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CXX", "g++"))


def build(force: bool = False) -> Path:
    """Compile ``thin_conv.cpp`` into the cache (atomically) unless it is there; return the library's path.

    Raises ``RuntimeError`` with the compiler's message when there is no compiler or the build fails.
    """
    cxx = _compiler()
    if cxx is None:
        raise RuntimeError(f"no C++ compiler ({os.environ.get('CXX', 'g++')}) on PATH")
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True).stdout
    source = SOURCE.read_bytes()
    digest = hashlib.sha256(b"\0".join([source, " ".join(FLAGS).encode(), version.encode(),
                                        _cpu_identity().encode(), platform.machine().encode()])).hexdigest()[:20]
    target = cache_dir() / f"thin_conv-{digest}.so"
    if target.exists() and not force:
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
    os.close(fd)
    try:
        result = subprocess.run([cxx, *FLAGS, str(SOURCE), "-o", tmp], capture_output=True, text=True)
        if result.returncode != 0:
            raise RuntimeError(f"{cxx} failed on {SOURCE.name}: {result.stderr.strip().splitlines()[-1:] or result.returncode}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def library() -> ctypes.CDLL | None:
    """The loaded kernel library, built on first call; None (after one warning) where it cannot be."""
    global _LIBRARY, _TRIED
    with _LOCK:
        if not _TRIED:
            _TRIED = True
            try:
                lib = ctypes.CDLL(str(build()))
                lib.fadnet_thin_conv.restype = ctypes.c_int
                lib.fadnet_thin_conv.argtypes = [ctypes.POINTER(_Piece), ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                                                 ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_int,
                                                 ctypes.c_float, ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
                lib.fadnet_warp_error.restype = None
                lib.fadnet_warp_error.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                                                  ctypes.c_void_p, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                                                  ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
                _LIBRARY = lib
            except (RuntimeError, OSError) as error:
                warnings.warn(f"thin convolution kernel unavailable, using torch's convolution instead: {error}", stacklevel=2)
        return _LIBRARY


def kernel_available() -> bool:
    return library() is not None


def _layout(out: Tensor, planar: bool) -> Tensor:
    return out.contiguous() if planar else out.contiguous(memory_format=torch.channels_last)


def _empty(like: Tensor, batch: int, cout: int, height: int, width: int, planar: bool) -> Tensor:
    if planar:
        return like.new_empty((batch, cout, height, width), dtype=torch.float32)
    return like.new_empty_strided((batch, cout, height, width), (height * width * cout, 1, width * cout, cout), dtype=torch.float32)


def _out_size(size: int, k: int, stride: int) -> int:
    return (size + 2 * (k // 2) - k) // stride + 1


def _reference(pieces: list[Tensor], weight: Tensor, bias: Tensor | None, stride: int, act: int, slope: float,
               planar: bool) -> Tensor:
    x = torch.cat([p.float() for p in pieces], 1) if len(pieces) > 1 else pieces[0].float()
    out = F.conv2d(x, weight.permute(0, 3, 1, 2), bias, stride, weight.shape[1] // 2)
    if act == 1:
        out = F.relu(out)
    elif act == 2:
        out = F.leaky_relu(out, slope)
    return _layout(out, planar)


@torch.library.custom_op("fadnet_nas::thin_conv", mutates_args=())
def thin_conv(pieces: list[Tensor], weight: Tensor, bias: Tensor | None, stride: int, act: int, slope: float,
              planar: bool) -> Tensor:
    """``act(conv2d(cat(pieces, 1), weight, bias, stride, padding k // 2))``, float32, contiguous if ``planar``, else channels-last.

    ``weight`` is laid out ``(out, k, k, in)`` (:meth:`ThinConv.from_conv` makes it); ``act`` is a
    value of :data:`ACTIVATIONS`. CPU float32 only; elsewhere, or without the kernel, it is computed
    with ``conv2d``.
    """
    lib = library()
    batch, _, height, width = pieces[0].shape
    usable = lib is not None and weight.device.type == "cpu" and all(
        p.device.type == "cpu" and p.dtype == torch.float32 and p.shape[0] == batch and p.shape[2:] == (height, width) for p in pieces)
    if not usable:
        return _reference(pieces, weight, bias, stride, act, slope, planar)
    weight = weight.contiguous()
    bias = bias.contiguous() if bias is not None else None
    cout, k = weight.shape[0], weight.shape[1]
    out = _empty(pieces[0], batch, cout, _out_size(height, k, stride), _out_size(width, k, stride), planar)
    table = (_Piece * len(pieces))(*[_Piece(p.data_ptr(), *p.stride(), p.shape[1]) for p in pieces])
    status = lib.fadnet_thin_conv(table, len(pieces), batch, height, width, k, stride, weight.data_ptr(),
                                  bias.data_ptr() if bias is not None else None, cout, act, slope, out.data_ptr(),
                                  int(planar), torch.get_num_threads())
    if status != 0:
        return _reference(pieces, weight, bias, stride, act, slope, planar)
    return out


@thin_conv.register_fake
def _thin_conv_fake(pieces: list[Tensor], weight: Tensor, bias: Tensor | None, stride: int, act: int, slope: float,
                    planar: bool) -> Tensor:
    batch, _, height, width = pieces[0].shape
    k = weight.shape[1]
    return _empty(pieces[0], batch, weight.shape[0], _out_size(height, k, stride), _out_size(width, k, stride), planar)


def _strides(t: Tensor) -> ctypes.Array:
    return (ctypes.c_int64 * t.dim())(*t.stride())


def _warp_error_reference(left: Tensor, right: Tensor, disparity: Tensor) -> tuple[Tensor, Tensor]:
    from ..model.networks import warp_right_to_left

    warped = warp_right_to_left(right.float(), disparity.float()).contiguous()
    error = torch.sqrt(torch.sum((left.float() - warped) ** 2, dim=1, keepdim=True) + 1e-8)
    return warped, error.contiguous()


@torch.library.custom_op("fadnet_nas::warp_error", mutates_args=())
def warp_error(left: Tensor, right: Tensor, disparity: Tensor) -> tuple[Tensor, Tensor]:
    """RB-NetS's warped right view and photometric error (see ``FADNet.forward``), float32, contiguous."""
    lib = library()
    batch, channels, height, width = right.shape
    if lib is None or not all(t.device.type == "cpu" and t.dtype == torch.float32 for t in (left, right, disparity)):
        return _warp_error_reference(left, right, disparity)
    warped = right.new_empty((batch, channels, height, width))
    error = right.new_empty((batch, 1, height, width))
    disparity_strides = (ctypes.c_int64 * 3)(disparity.stride(0), disparity.stride(2), disparity.stride(3))
    lib.fadnet_warp_error(left.data_ptr(), _strides(left), right.data_ptr(), _strides(right), disparity.data_ptr(),
                          disparity_strides, batch, channels, height, width, warped.data_ptr(), error.data_ptr(),
                          torch.get_num_threads())
    return warped, error


@warp_error.register_fake
def _warp_error_fake(left: Tensor, right: Tensor, disparity: Tensor) -> tuple[Tensor, Tensor]:
    batch, channels, height, width = right.shape
    return right.new_empty((batch, channels, height, width)), right.new_empty((batch, 1, height, width))


class WarpError(nn.Module):
    """``FADNet.warp_error`` for float32 CPU inference: the warp and the error in one pass (:func:`warp_error`)."""

    def forward(self, left: Tensor, right: Tensor, disparity: Tensor) -> tuple[Tensor, Tensor]:
        return torch.ops.fadnet_nas.warp_error(left, right, disparity)


class ThinConv(nn.Module):
    """An inference-only stride-1 convolution (+ activation) run by :func:`thin_conv`.

    ``module(*pieces)`` convolves the pieces' concatenation along the channels without making it.
    """

    def __init__(self, weight: Tensor, bias: Tensor | None, activation: str = "none", slope: float = 0.1,
                 planar: bool = False, stride: int = 1) -> None:
        super().__init__()
        self.stride = stride
        #: write the output NCHW-contiguous (cheapest for another ThinConv to read) instead of channels-last
        self.planar = planar
        self.register_buffer("weight", weight.detach().permute(0, 2, 3, 1).contiguous().float())
        self.register_buffer("bias", bias.detach().contiguous().float() if bias is not None else None)
        self.act = ACTIVATIONS[activation]
        self.slope = float(slope)

    @classmethod
    def from_conv(cls, conv: nn.Conv2d, activation: str = "none", slope: float = 0.1, planar: bool = False) -> ThinConv:
        if not thin_convertible(conv):
            raise ValueError(f"not a stride-1 or -2, square odd-kernel Conv2d padded by k // 2: {conv}")
        return cls(conv.weight, conv.bias, activation, slope, planar, conv.stride[0])

    def forward(self, *pieces: Tensor) -> Tensor:
        return torch.ops.fadnet_nas.thin_conv(list(pieces), self.weight, self.bias, self.stride, self.act, self.slope, self.planar)


def thin_convertible(conv: nn.Module) -> bool:
    """Whether ``conv`` is a plain Conv2d the kernel computes: stride 1 or 2, no dilation or groups, padding k // 2."""
    if type(conv) is not nn.Conv2d:
        return False
    k = conv.kernel_size
    return (k[0] == k[1] and k[0] % 2 == 1 and k[0] <= 15 and conv.stride in ((1, 1), (2, 2)) and conv.dilation == (1, 1)
            and conv.groups == 1 and conv.padding == (k[0] // 2, k[1] // 2) and conv.padding_mode == "zeros")


def use_thin_convs(folded: nn.Module, max_level: int = 1, max_out_channels: int = MAX_OUT_CHANNELS) -> int:
    """Put :class:`ThinConv` layers in place of the decoders' narrow layers at levels ``0..max_level``.

    ``folded`` is an :func:`~fadnet_nas.deploy.fold.inference_copy` (plain convolutions). In both
    decoders, ``iconvK`` (reading its three inputs as pieces) where it has at most
    ``max_out_channels`` outputs, and the one-output prediction layer. Level 0's ``iconv0`` writes a
    planar output, which only the prediction layer reads. Returns how many layers it replaced.
    """
    replaced = 0
    for decoder in (folded.cunet, folded.dispnetres):
        for level in range(max_level + 1):
            iconv = getattr(decoder, f"iconv{level}")
            if thin_convertible(iconv) and iconv.out_channels <= max_out_channels:
                thin = ThinConv.from_conv(iconv, planar=level == 0)
                thin.reads_pieces = True
                setattr(decoder, f"iconv{level}", thin)
                replaced += 1
            name = f"{decoder._pred_name}{level}"
            if thin_convertible(getattr(decoder, name)):
                setattr(decoder, name, ThinConv.from_conv(getattr(decoder, name)))
                replaced += 1
    conv1 = folded.dispnetres.conv1  # Sequential(Conv2d 7x7 stride 2, LeakyReLU) on RB-NetS's five inputs
    if thin_convertible(conv1[0]) and conv1[0].out_channels <= STRIDED_MAX_OUT_CHANNELS:
        thin = ThinConv.from_conv(conv1[0], "leaky_relu", conv1[1].negative_slope)
        thin.reads_pieces = True
        folded.dispnetres.conv1 = thin
        replaced += 1
    folded.warp_error = WarpError()
    return replaced + 1
