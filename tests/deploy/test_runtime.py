"""Runners of every backend and precision give the model's disparity, at any size, through the padder."""

from __future__ import annotations

import pytest
import torch

import fadnet_nas
from fadnet_nas.cli import run
from fadnet_nas.deploy import Runtime, check_runtime, kernel_library, kernels, prepare
from fadnet_nas.errors import UsageError
from fadnet_nas.info import main as info_main
from fadnet_nas.model.padding import run_padded


def _relative(a: torch.Tensor, b: torch.Tensor) -> float:
    return ((a - b).abs().max() / b.abs().max()).item()


@pytest.mark.parametrize("size", [(128, 256), (100, 230)])  # the second is padded to 128x256
def test_onnxruntime_runner_reproduces_the_model(tiny_t, pair, size):
    left, right = pair(*size)
    runner = prepare(tiny_t, Runtime("onnxruntime", "fp32"))
    with torch.inference_mode():
        out, reference = run_padded(runner, left, right), run_padded(tiny_t, left, right)
    assert out.shape == (1, 1, *size) and out.dtype == torch.float32
    assert _relative(out, reference) < 1e-4


def test_compiled_runner_reproduces_the_model(tiny_t, pair):
    left, right = pair(64, 128)
    runner = prepare(tiny_t, Runtime("compiled", "fp32"))
    if kernel_library.kernel_available():  # on the CPU, in fp32, the narrow layers and the warp are the project's kernels
        compiled = runner.inner._orig_mod
        assert any(isinstance(m, kernels.ThinConv) for m in compiled.modules())
        assert isinstance(compiled.warp_error, kernels.WarpError)
    with torch.inference_mode():
        assert _relative(runner(left, right), tiny_t(left, right)) < 1e-4
        runner.train()  # a runner has no train mode: timing code calls train() on what it timed
        assert runner(left, right).shape == (1, 1, 64, 128)


def test_eager_bf16_runner_is_close_and_returns_fp32(tiny_t, pair):
    left, right = pair(128, 256)
    runner = prepare(tiny_t, Runtime("eager", "bf16"))
    with torch.inference_mode():
        out, reference = runner(left, right), tiny_t(left, right)
    assert out.dtype == torch.float32 and torch.isfinite(out).all()
    assert (out - reference).abs().mean() < 0.05 * reference.abs().mean()
    assert next(tiny_t.parameters()).dtype == torch.float32  # the model itself is untouched


def test_runtime_errors_are_one_line_usage_errors():
    with pytest.raises(UsageError, match="no bfloat16 convolutions"):
        check_runtime("onnxruntime", "bf16")
    with pytest.raises(UsageError, match="^backend: 'tensorrt' is not one of") as error:  # the library's word
        check_runtime("tensorrt", "fp32")
    assert error.value.field == "backend"


def test_info_measures_latency_with_a_backend(capsys):
    code = run(info_main, ["--spec", "fadnet-t", "--height", "64", "--width", "128", "--device", "cpu", "--latency",
                           "--backend", "onnxruntime", "--repeats", "2", "--warmup", "1", "--json"])
    assert code == 0
    import json

    latency = json.loads(capsys.readouterr().out)["latency"]
    assert latency["backend"] == "onnxruntime" and latency["precision"] == "fp32" and latency["median_ms"] > 0


def test_info_refuses_a_profile_measured_with_another_runtime(capsys):
    code = run(info_main, ["--spec", "fadnet-t", "--device", "agx", "--latency", "--precision", "bf16"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1
    assert "agx" in err[0] and "measured with backend eager, precision fp32" in err[0]


def test_a_profile_records_its_runtime_and_serves_only_it(tmp_path, capsys):
    from fadnet_nas.cost import load_profile
    from fadnet_nas.profile import main as profile_main

    out = tmp_path / "cpu-bf16.yaml"
    code = run(profile_main, ["--device", "cpu", "--name", "cpu-bf16", "-o", str(out), "--height", "64", "--width", "128",
                              "--calibration", "1:1,2:1,1:2", "--holdout", "1", "--repeats", "2", "--warmup", "1",
                              "--precision", "bf16", "--no-progress"])
    assert code == 0
    profile = load_profile(out)
    assert (profile.backend, profile.precision) == ("eager", "bf16")
    assert all(p.details["precision"] == "bf16" and p.details["torch"] == torch.__version__ for p in profile.points)
    capsys.readouterr()
    spec = fadnet_nas.variant("fadnet-t")
    assert run(info_main, ["--spec", "fadnet-t", "--device", str(out), "--latency", "--height", "64", "--width", "128",
                           "--precision", "bf16", "--json"]) == 0
    assert run(info_main, ["--spec", "fadnet-t", "--device", str(out), "--latency"]) != 0
    assert str(out) in capsys.readouterr().err
    assert profile.predict_ms(spec, 64, 128) > 0
