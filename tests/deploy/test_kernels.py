"""The compiled backend's own CPU kernels compute what PyTorch's operators compute, at every shape they take."""

from __future__ import annotations

import itertools
import os
import platform
import subprocess
import sys
import textwrap

import pytest
import torch
import torch.nn.functional as F
from torch import nn

import fadnet_nas
from fadnet_nas.deploy import kernel_library, kernels
from fadnet_nas.deploy.fold import inference_copy
from fadnet_nas.model.networks import warp_right_to_left

from ..helpers import ROOT

needs_kernel = pytest.mark.skipif(not kernel_library.kernel_available(), reason="no C++ compiler: the kernels fall back to torch")


def _relative(a: torch.Tensor, b: torch.Tensor) -> float:
    return ((a - b).abs().max() / b.abs().max()).item()


def _pieces(batch: int, height: int, width: int, generator: torch.Generator) -> list[torch.Tensor]:
    """Four inputs in the layouts the network hands the kernels: channels-last, NCHW, one channel, a strided view."""
    def rand(*shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=generator)

    return [rand(batch, 4, height, width).contiguous(memory_format=torch.channels_last), rand(batch, 3, height, width),
            rand(batch, 1, height, width), rand(batch, 5, height, width + 3)[..., 2:width + 2]]


@needs_kernel
@pytest.mark.parametrize(("stride", "k"), [(1, 1), (1, 3), (1, 5), (2, 3), (2, 7)])
def test_thin_conv_matches_conv2d_on_concatenated_pieces(stride, k):
    generator = torch.Generator().manual_seed(k + 10 * stride)
    for cout, (height, width), planar, activation in itertools.product(
            (1, 3, 8, 11, 16, 20), ((13, 37), (12, 40), (3, 5)), (False, True), ("none", "relu", "leaky_relu")):
        if activation != "leaky_relu" and (cout, height) != (8, 13):  # every activation once, the rest with leaky
            continue
        pieces = _pieces(2, height, width, generator)
        x = torch.cat(pieces, 1)
        weight, bias = torch.randn(cout, x.shape[1], k, k, generator=generator), torch.randn(cout, generator=generator)
        expected = F.conv2d(x, weight, bias, stride, k // 2)
        expected = {"none": expected, "relu": F.relu(expected), "leaky_relu": F.leaky_relu(expected, 0.1)}[activation]
        out = kernels.ThinConv(weight, bias, activation, planar=planar, stride=stride)(*pieces)
        assert out.shape == expected.shape
        assert out.is_contiguous() if planar else out.is_contiguous(memory_format=torch.channels_last)
        assert _relative(out, expected) < 1e-5, (cout, height, width, planar, activation)


@needs_kernel
@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="the vector widths are x86's")
def test_the_eight_lane_build_computes_what_torch_computes(monkeypatch, tmp_path):
    """The build for CPUs without AVX-512 (8-lane vectors, its own register blocks), on any x86 CPU: -mno-avx512f
    makes that build where the native one is AVX-512's (whose blocks the tests above check there)."""
    import ctypes

    library = tmp_path / "thin_conv_8.so"
    compiler, source = kernel_library._required_compiler(), kernel_library.SOURCE
    subprocess.run([compiler, *kernel_library.FLAGS, "-mno-avx512f", str(source), "-o", str(library)],
                   check=True, capture_output=True, timeout=300)
    lib = ctypes.CDLL(str(library))
    for name, (result, arguments) in kernel_library.signatures(kernel_library.SOURCE.read_text()).items():
        getattr(lib, name).restype, getattr(lib, name).argtypes = result, arguments
    monkeypatch.setattr(kernel_library, "_TRIED", True)
    monkeypatch.setattr(kernel_library, "_LIBRARY", lib)
    generator = torch.Generator().manual_seed(8)
    for (stride, k), cout in itertools.product([(1, 1), (1, 3), (2, 3), (2, 7)], (1, 2, 3, 4, 5, 6, 7, 8, 11, 16)):
        pieces = _pieces(2, 7, 203, generator)  # wider than a column chunk (12 vectors)
        x = torch.cat(pieces, 1)
        weight, bias = torch.randn(cout, x.shape[1], k, k, generator=generator), torch.randn(cout, generator=generator)
        expected = F.leaky_relu(F.conv2d(x, weight, bias, stride, k // 2), 0.1)
        for planar in (False, True):
            out = kernels.ThinConv(weight, bias, "leaky_relu", planar=planar, stride=stride)(*pieces)
            assert _relative(out, expected) < 1e-5, (stride, k, cout, planar)
    for cout in (1, 2, 3, 4, 5, 7, 8, 11, 16):
        deconv = nn.ConvTranspose2d(6, cout, 4, 2, 1, bias=False)
        x = torch.randn(2, 6, 5, 101, generator=generator)
        with torch.no_grad():
            assert _relative(kernels.ThinDeconv(deconv, "leaky_relu")(x), F.leaky_relu(deconv(x), 0.1)) < 1e-5, cout


@needs_kernel
def test_thin_deconv_matches_conv_transpose2d():
    generator = torch.Generator().manual_seed(3)
    for cin, cout, (height, width) in [(8, 8, (5, 7)), (16, 16, (9, 40)), (1, 1, (6, 17)), (3, 11, (4, 33)), (5, 7, (3, 50)),
                                       (32, 4, (2, 65))]:
        deconv = nn.ConvTranspose2d(cin, cout, 4, 2, 1, bias=False)
        for layout in (torch.channels_last, torch.contiguous_format):
            x = torch.randn(2, cin, height, width, generator=generator).contiguous(memory_format=layout)
            with torch.no_grad():
                expected = F.leaky_relu(deconv(x), 0.1)
                out = kernels.ThinDeconv(deconv, "leaky_relu")(x)
            assert out.shape == expected.shape and out.is_contiguous()
            assert _relative(out, expected) < 1e-5


@needs_kernel
@pytest.mark.parametrize("size", [(64, 128), (13, 37)])
def test_warp_error_matches_grid_sample(size):
    generator = torch.Generator().manual_seed(4)
    height, width = size
    left = torch.randn(2, 3, height, width, generator=generator).contiguous(memory_format=torch.channels_last)
    right = torch.randn(2, 3, height, width, generator=generator)
    disparity = torch.rand(2, 1, height, width, generator=generator) * (width / 2) - 3  # some sample outside the image
    warped, error = kernels.warp_error(left, right, disparity)
    expected = warp_right_to_left(right, disparity)
    assert warped.shape == right.shape and error.shape == (2, 1, height, width)
    assert _relative(warped, expected) < 1e-4
    assert _relative(error, torch.sqrt(((left - expected) ** 2).sum(1, keepdim=True) + 1e-8)) < 1e-4


@needs_kernel
@pytest.mark.parametrize("size", [(64, 128), (7, 9), (4, 5), (3, 8)])
def test_composed_head_is_the_two_layers_at_the_border_too(size):
    torch.manual_seed(5)
    pieces = _pieces(2, *size, torch.Generator().manual_seed(6))
    iconv, pred = nn.Conv2d(13, 8, 3, 1, 1), nn.Conv2d(8, 1, 3, 1, 1, bias=False)
    assert kernels.ComposedHead.beneficial(iconv, pred)
    with torch.no_grad():
        expected = pred(iconv(torch.cat(pieces, 1)))
        out = kernels.ComposedHead(iconv, pred)(*pieces)
    assert out.shape == expected.shape
    assert _relative(out, expected) < 1e-5


def test_composition_is_only_used_where_it_saves_work():
    # FADNet-T's level 0: 6 inputs to 2 channels, then 1; composed, 6 * 25 = 150 multiply-adds a pixel against 126
    assert not kernels.ComposedHead.beneficial(nn.Conv2d(6, 2, 3, 1, 1), nn.Conv2d(2, 1, 3, 1, 1, bias=False))
    assert kernels.ComposedHead.beneficial(nn.Conv2d(12, 8, 3, 1, 1), nn.Conv2d(8, 1, 3, 1, 1, bias=False))


@pytest.mark.parametrize("variant", ["fadnet-t", "fadnet-s"])
@pytest.mark.parametrize("size", [(64, 128), (128, 192)])
def test_model_with_kernels_reproduces_the_model(variant, size):
    torch.manual_seed(0)
    model = fadnet_nas.build_model(fadnet_nas.variant(variant)).eval()
    folded = inference_copy(model)
    replaced = kernels.use_thin_convs(folded)
    generator = torch.Generator().manual_seed(1)
    left, right = (torch.randn(1, 3, *size, generator=generator) for _ in range(2))
    with torch.inference_mode():
        assert _relative(folded(left, right), model(left, right)) < 1e-4
    thin = [m for m in folded.modules() if isinstance(m, (kernels.ThinConv, kernels.ThinDeconv, kernels.ComposedHead))]
    assert replaced > 0 and thin
    assert isinstance(folded.warp_error, kernels.WarpError)
    assert any(isinstance(m, kernels.ComposedHead) for m in thin) == (variant == "fadnet-s")


def test_without_the_library_the_operators_fall_back_to_torch(monkeypatch):
    monkeypatch.setattr(kernel_library, "_TRIED", True)
    monkeypatch.setattr(kernel_library, "_LIBRARY", None)
    generator = torch.Generator().manual_seed(7)
    pieces = _pieces(1, 9, 20, generator)
    weight, bias = torch.randn(5, 13, 3, 3, generator=generator), torch.randn(5, generator=generator)
    out = kernels.ThinConv(weight, bias, "relu", stride=2)(*pieces)
    assert out.is_contiguous(memory_format=torch.channels_last)
    assert _relative(out, F.relu(F.conv2d(torch.cat(pieces, 1), weight, bias, 2, 1))) < 1e-6
    deconv = nn.ConvTranspose2d(4, 3, 4, 2, 1, bias=False)
    with torch.no_grad():
        assert _relative(kernels.ThinDeconv(deconv)(pieces[0]), deconv(pieces[0])) < 1e-6
    warped, _ = kernels.warp_error(pieces[1], pieces[1], torch.ones(1, 1, 9, 20))
    assert _relative(warped, warp_right_to_left(pieces[1], torch.ones(1, 1, 9, 20))) < 1e-6


def test_a_missing_compiler_is_one_warning_and_the_fallback(tmp_path):
    # in a process of its own: the library is looked up once per process, and this one's must stay as it is
    code = textwrap.dedent("""
        import warnings
        from fadnet_nas.deploy import kernel_library
        try:
            kernel_library.build()
        except RuntimeError as error:
            print("build:", error)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            print("library:", kernel_library.library(), kernel_library.library())
        for warning in caught:
            print("warning:", warning.message)
    """)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "CXX": "no-such-compiler-here", "FADNET_NAS_CACHE": str(tmp_path)}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines() == [
        "build: no C++ compiler (no-such-compiler-here) on PATH", "library: None None",
        "warning: thin convolution kernel unavailable, using torch's convolution instead: no C++ compiler "
        "(no-such-compiler-here) on PATH"]
    assert not list(tmp_path.iterdir())  # nothing built, nothing cached


@needs_kernel
def test_the_library_is_built_once_into_the_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("FADNET_NAS_CACHE", str(tmp_path))
    first = kernel_library.build()
    assert first.parent == tmp_path / "kernels" and first.suffix == ".so"
    modified = os.stat(first).st_mtime_ns
    assert kernel_library.build() == first and os.stat(first).st_mtime_ns == modified  # reused, not rebuilt
    # beside it only its build's SHA-256 record and the build lock: no temporary file left behind
    assert sorted(p.name for p in first.parent.iterdir()) == sorted([first.name, f"{first.name}.lock", f"{first.name}.sha256"])


@needs_kernel
def test_a_large_deconvolution_output_is_reused_only_when_asked():
    deconv = nn.ConvTranspose2d(16, 16, 4, 2, 1, bias=False)
    large = torch.randn(1, 16, 288, 480)  # a 35 MB output: above glibc's mmap threshold
    with torch.inference_mode():
        reused = kernels.ThinDeconv(deconv, reuse_output=True)
        first, second = reused(large), reused(large)
        assert first.data_ptr() == second.data_ptr()
        assert _relative(second, deconv(large)) < 1e-5
        small = torch.randn(1, 16, 8, 8)
        assert reused(small).data_ptr() != reused(small).data_ptr()  # below the threshold: fresh as usual
        plain = kernels.ThinDeconv(deconv)
        assert plain(large).data_ptr() != first.data_ptr()


def test_each_kernel_signature_is_declared_once_in_the_cpp_source():
    """ctypes reads the argument types from thin_conv.cpp's prototypes: nothing mirrors them by hand."""
    import ctypes

    from fadnet_nas.deploy.kernel_library import SOURCE, Piece, signatures

    table = signatures(SOURCE.read_text())
    assert sorted(table) == ["fadnet_thin_conv", "fadnet_thin_deconv", "fadnet_warp_error"]
    result, arguments = table["fadnet_thin_conv"]
    assert result is ctypes.c_int and len(arguments) == 15 and arguments[0] is ctypes.POINTER(Piece)
    assert arguments[7] is ctypes.c_void_p and arguments[11] is ctypes.c_float  # const float* weight, float slope
    assert len(table["fadnet_thin_deconv"][1]) == 11
    assert table["fadnet_warp_error"][0] is None and len(table["fadnet_warp_error"][1]) == 13
    with pytest.raises(RuntimeError, match="no ctypes type for 'double x'"):
        signatures("int fadnet_x(double x) {")
