"""The compiled backend's own CPU kernels: FADNet's narrow layers, vectorised over the image width.

oneDNN vectorises a convolution over its output channels; FADNet-T/S/M's decoder layers at 1/1 and
1/2 have 1 to 16 outputs, so most of each vector is empty there (see README, "CPU kernels of the
compiled backend"). The kernels here (C++ in ``thin_conv.cpp``) put 16 neighbouring output pixels of
one channel in a vector instead:

- :func:`thin_conv` (:class:`ThinConv`): a stride-1 or -2 convolution that reads its input from several
  tensors as if they were concatenated along the channels, so the decoder's ``cat(upconv, upflow, skip)``
  is never written out;
- :func:`thin_deconv` (:class:`ThinDeconv`): the decoders' 4x4 stride-2 transposed convolution;
- :class:`ComposedHead`: a decoder's level-0 ``pred0(iconv0(...))`` as one 5x5 convolution, exact at the border;
- :func:`warp_error` (:class:`WarpError`): RB-NetS's warped right view and photometric error in one pass.

:func:`use_thin_convs` puts them into a folded inference copy. The C++ library is built on first use and
cached (:mod:`.kernel_library`); without a compiler, or where the build fails, every operator computes the same
with torch's own (one warning says so): :func:`~.kernel_library.kernel_available` tells which. To
``torch.compile`` the operators (``torch.ops.fadnet_nas.*``) are opaque calls.

The library is plain C++ (no torch headers) rather than a ``torch.utils.cpp_extension`` build with
``TORCH_LIBRARY`` schemas because the torch headers make a build of it about ten times slower, and the build
happens on a user's first run of the compiled backend.
"""

from __future__ import annotations

import ctypes

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .kernel_library import Piece, library

ACTIVATIONS = {"none": 0, "relu": 1, "leaky_relu": 2}
#: the widest iconv the kernel takes, where it measured faster; a 32-output layer (65 -> 32 at 144x240)
#: took 8.0 ms here against oneDNN's 6.6 ms (4.0 more for its concatenation), not tried in a whole model
MAX_OUT_CHANNELS = 16
#: the same for the extractor's 7x7 stride-2 input layer (3 channels in): at 16 outputs oneDNN was faster
STRIDED_MAX_OUT_CHANNELS = 8
#: and RB-NetS's, which the kernel reads as its five pieces instead of an 11-channel concatenation: at 16
#: outputs (FADNet-M) 251 ms against 270 with oneDNN and the concatenation, same process
PIECES_STRIDED_MAX_OUT_CHANNELS = 16
#: and for the decoders' 4x4 stride-2 transposed convolutions
DECONV_MAX_OUT_CHANNELS = 16


def _layout(out: Tensor, planar: bool) -> Tensor:
    return out.contiguous() if planar else out.contiguous(memory_format=torch.channels_last)


def _empty(like: Tensor, batch: int, cout: int, height: int, width: int, planar: bool) -> Tensor:
    if planar:
        return like.new_empty((batch, cout, height, width), dtype=torch.float32)
    return like.new_empty_strided((batch, cout, height, width), (height * width * cout, 1, width * cout, cout), dtype=torch.float32)


def _out_size(size: int, k: int, stride: int) -> int:
    return (size + 2 * (k // 2) - k) // stride + 1


def _activate(out: Tensor, act: int, slope: float) -> Tensor:
    if act == 1:
        return F.relu(out)
    return F.leaky_relu(out, slope) if act == 2 else out


def _joined(pieces: list[Tensor]) -> Tensor:
    """The pieces' concatenation, which the torch fallbacks compute on."""
    return torch.cat([p.float() for p in pieces], 1) if len(pieces) > 1 else pieces[0].float()


def _usable(lib: ctypes.CDLL | None, pieces: list[Tensor], weight: Tensor) -> bool:
    """Whether the kernel takes these: a loaded library, CPU float32 pieces of one batch and size."""
    batch, _, height, width = pieces[0].shape
    return lib is not None and weight.device.type == "cpu" and all(
        p.device.type == "cpu" and p.dtype == torch.float32 and p.shape[0] == batch and p.shape[2:] == (height, width) for p in pieces)


def _table(pieces: list[Tensor]) -> ctypes.Array:
    return (Piece * len(pieces))(*[Piece(p.data_ptr(), *p.stride(), p.shape[1]) for p in pieces])


def _reference(pieces: list[Tensor], weight: Tensor, bias: Tensor | None, stride: int, act: int, slope: float,
               planar: bool) -> Tensor:
    out = F.conv2d(_joined(pieces), weight.permute(0, 3, 1, 2), bias, stride, weight.shape[1] // 2)
    return _layout(_activate(out, act, slope), planar)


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
    if not _usable(lib, pieces, weight):
        return _reference(pieces, weight, bias, stride, act, slope, planar)
    weight = weight.contiguous()
    bias = bias.contiguous() if bias is not None else None
    cout, k = weight.shape[0], weight.shape[1]
    out = _empty(pieces[0], batch, cout, _out_size(height, k, stride), _out_size(width, k, stride), planar)
    status = lib.fadnet_thin_conv(_table(pieces), len(pieces), batch, height, width, k, stride, weight.data_ptr(),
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


#: output maps kept between calls (see ThinDeconv's reuse_output), by (weight address, shape)
_REUSED: dict[tuple[int, tuple[int, ...]], Tensor] = {}
#: the size from which an output is kept: glibc serves larger blocks with fresh pages on every call (its mmap
#: threshold is 32 MiB at most), and first-touching FADNet-M's 35 MB maps took 10 ms of a 16 ms layer here
REUSE_BYTES = 32 << 20


def _output(like: Tensor, shape: tuple[int, ...], weight: Tensor, reuse: bool) -> Tensor:
    if not reuse or 4 * int(torch.Size(shape).numel()) < REUSE_BYTES:
        return like.new_empty(shape, dtype=torch.float32)
    key = (weight.data_ptr(), shape)
    if key not in _REUSED:
        _REUSED[key] = like.new_empty(shape, dtype=torch.float32)
    return _REUSED[key]


@torch.library.custom_op("fadnet_nas::thin_deconv", mutates_args=())
def thin_deconv(pieces: list[Tensor], weight: Tensor, act: int, slope: float, reuse_output: bool) -> Tensor:
    """``act(conv_transpose2d(cat(pieces, 1), weight, stride 2, padding 1))`` for a 4x4 ``weight`` (in, out, 4, 4):
    FADNet's ``upconv`` and ``upflow`` layers. Float32, contiguous. With ``reuse_output``, an output of 32 MiB or
    more is the same tensor at every call with this weight and shape (see :class:`ThinDeconv`)."""
    lib = library()
    batch, _, height, width = pieces[0].shape
    cout = weight.shape[1]
    if _usable(lib, pieces, weight):
        out = _output(pieces[0], (batch, cout, 2 * height, 2 * width), weight, reuse_output)
        weight = weight.contiguous()
        if lib.fadnet_thin_deconv(_table(pieces), len(pieces), batch, height, width, weight.data_ptr(), cout, act, slope, out.data_ptr(),
                                  torch.get_num_threads()) == 0:
            return out
    return _activate(F.conv_transpose2d(_joined(pieces), weight, None, 2, 1), act, slope).contiguous()


@thin_deconv.register_fake
def _thin_deconv_fake(pieces: list[Tensor], weight: Tensor, act: int, slope: float, reuse_output: bool) -> Tensor:
    batch, _, height, width = pieces[0].shape
    return pieces[0].new_empty((batch, weight.shape[1], 2 * height, 2 * width), dtype=torch.float32)


class ThinDeconv(nn.Module):
    """An inference-only ``ConvTranspose2d(k=4, stride=2, padding=1, no bias)`` (+ activation) run by :func:`thin_deconv`.

    With ``reuse_output`` a large output (32 MiB or more) is one tensor overwritten at every call: only for a
    layer whose output is consumed within the forward that computes it (:func:`use_thin_convs` sets it for the
    decoders' layers), and not for a model run from several threads at once.
    """

    def __init__(self, deconv: nn.ConvTranspose2d, activation: str = "none", slope: float = 0.1,
                 reuse_output: bool = False) -> None:
        super().__init__()
        self.reuse_output = reuse_output
        if not thin_deconvertible(deconv):
            raise ValueError(f"not a bias-free 4x4 stride-2 padding-1 ConvTranspose2d: {deconv}")
        self.register_buffer("weight", deconv.weight.detach().contiguous().float())
        self.act = ACTIVATIONS[activation]
        self.slope = float(slope)

    def forward(self, *pieces: Tensor) -> Tensor:
        return torch.ops.fadnet_nas.thin_deconv(list(pieces), self.weight, self.act, self.slope, self.reuse_output)


def thin_deconvertible(deconv: nn.Module) -> bool:
    """Whether ``deconv`` is the decoders' 4x4, stride-2, padding-1 transposed convolution without bias."""
    return (type(deconv) is nn.ConvTranspose2d and deconv.kernel_size == (4, 4) and deconv.stride == (2, 2)
            and deconv.padding == (1, 1) and deconv.output_padding == (0, 0) and deconv.dilation == (1, 1)
            and deconv.groups == 1 and deconv.bias is None)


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


class ComposedHead(nn.Module):
    """A decoder's level-0 ``pred0(iconv0(cat(pieces)))`` as one 5x5 convolution, exact at the border too.

    ``iconv0`` (3x3, with bias) and the prediction layer (3x3, no bias) have no activation between
    them, so away from the image border they compose into one 5x5 convolution from the pieces to
    the disparity: for FADNet-S 300 multiply-adds a pixel instead of 936, and the 8-channel
    full-resolution map between them is never written. On the one-pixel border ring the
    intermediate map's zero padding makes the composition differ; those rows and columns are
    computed the two-layer way from three-pixel strips. Outputs the planar one-channel map.
    """

    reads_pieces = True

    def __init__(self, iconv: nn.Conv2d, pred: nn.Conv2d) -> None:
        super().__init__()
        self.iconv = ThinConv.from_conv(iconv, planar=True)
        self.pred = ThinConv.from_conv(pred)
        # the same two layers on transposed images (for the left and right columns): kernels transposed
        self.iconv_t = ThinConv(iconv.weight.transpose(2, 3), iconv.bias, planar=True)
        self.pred_t = ThinConv(pred.weight.transpose(2, 3), None)
        w1, w2 = iconv.weight.detach().double(), pred.weight.detach().double()  # (mid, in, 3, 3), (1, mid, 3, 3)
        composed = w1.new_zeros(1, w1.shape[1], 5, 5)
        for qy in range(3):
            for qx in range(3):
                composed[:, :, qy:qy + 3, qx:qx + 3] += torch.einsum("m,mikl->ikl", w2[0, :, qy, qx], w1)[None]
        bias = (w2[0].sum((1, 2)) * iconv.bias.detach().double()).sum().reshape(1) if iconv.bias is not None else None
        self.composed = ThinConv(composed.float(), bias.float() if bias is not None else None)

    @staticmethod
    def beneficial(iconv: nn.Conv2d, pred: nn.Conv2d) -> bool:
        """Whether the 5x5 composition takes fewer multiply-adds than the two layers."""
        two = iconv.in_channels * iconv.out_channels * 9 + pred.in_channels * 9
        return iconv.kernel_size == (3, 3) and pred.kernel_size == (3, 3) and pred.out_channels == 1 and iconv.in_channels * 25 < two

    def forward(self, *pieces: Tensor) -> Tensor:
        batch, _, height, width = pieces[0].shape
        if height < 4 or width < 4:
            return self.pred(self.iconv(*pieces))
        inner = self.composed(*pieces)
        # the border rows, and the border columns as rows of the transposed image, the two-layer way from
        # three-pixel strips (top and bottom in one batch, left and right in another); of the intermediate
        # map only the rows next to the image edge are right, and only they are used
        rows = [torch.cat((p[:, :, :3], p[:, :, -3:]), 0) for p in pieces]
        cols = [torch.cat((p[:, :, :, :3], p[:, :, :, -3:]), 0).transpose(2, 3) for p in pieces]
        mid_rows, mid_cols = self.iconv(*rows), self.iconv_t(*cols)
        out_rows = self.pred(torch.cat((mid_rows[:batch, :, :2], mid_rows[batch:, :, 1:]), 0))
        out_cols = self.pred_t(torch.cat((mid_cols[:batch, :, :2], mid_cols[batch:, :, 1:]), 0))
        top, bottom = out_rows[:batch, :, :1], out_rows[batch:, :, 1:]
        left, right = out_cols[:batch, :, :1].transpose(2, 3), out_cols[batch:, :, 1:].transpose(2, 3)
        middle = torch.cat((left[:, :, 1:-1], inner[:, :, 1:-1, 1:-1], right[:, :, 1:-1]), 3)
        return torch.cat((top, middle, bottom), 2)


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
        iconv, pred_name = decoder.iconv0, f"{decoder._pred_name}0"
        pred = getattr(decoder, pred_name)
        if thin_convertible(iconv) and thin_convertible(pred) and ComposedHead.beneficial(iconv, pred):
            decoder.iconv0 = ComposedHead(iconv, pred)
            setattr(decoder, pred_name, nn.Identity())
            replaced += 2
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
            if getattr(getattr(decoder, f"iconv{level}"), "reads_pieces", False):
                # the layers that feed an iconv of ours: their planar outputs are what it reads fastest
                upconv = getattr(decoder, f"upconv{level}")  # Sequential(ConvTranspose2d, LeakyReLU)
                if thin_deconvertible(upconv[0]) and upconv[0].out_channels <= DECONV_MAX_OUT_CHANNELS:
                    setattr(decoder, f"upconv{level}", ThinDeconv(upconv[0], "leaky_relu", upconv[1].negative_slope, reuse_output=True))
                    replaced += 1
                upflow = f"upflow{level + 1}to{level}"
                if thin_deconvertible(getattr(decoder, upflow)):
                    setattr(decoder, upflow, ThinDeconv(getattr(decoder, upflow)))
                    replaced += 1
    conv1 = folded.dispnetres.conv1  # Sequential(Conv2d 7x7 stride 2, LeakyReLU) on RB-NetS's five inputs
    if thin_convertible(conv1[0]) and conv1[0].out_channels <= PIECES_STRIDED_MAX_OUT_CHANNELS:
        thin = ThinConv.from_conv(conv1[0], "leaky_relu", conv1[1].negative_slope)
        thin.reads_pieces = True
        folded.dispnetres.conv1 = thin
        replaced += 1
    first = folded.extract_network.conv1  # Sequential(Conv2d 7x7 stride 2, LeakyReLU) on each view
    if thin_convertible(first[0]) and first[0].out_channels <= STRIDED_MAX_OUT_CHANNELS:
        folded.extract_network.conv1 = ThinConv.from_conv(first[0], "leaky_relu", first[1].negative_slope)
        replaced += 1
    # also keeps the views in the layout they come in (NCHW), which these kernels read fastest
    folded.warp_error = WarpError()
    # the correlation as standard operators, which Inductor fuses into one loop (1 ms less on FADNet-S than the
    # custom operator's Python loop over displacements)
    folded.cunet.standard_ops = True
    return replaced + 1
