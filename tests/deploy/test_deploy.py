"""``python -m fadnet_nas.deploy``: an ONNX file onnx.checker accepts, with metadata, that ONNX Runtime runs like PyTorch."""

from __future__ import annotations

import json

import onnx
import pytest
import torch
import yaml

from fadnet_nas.deploy.onnx import OPSET, export_onnx, ort_session
from fadnet_nas.model.padding import InputPadder
from fadnet_nas.spec import spec_from_dict

from ..helpers import run_cli


def _ort(path, left, right):
    out = ort_session(path).run(None, {"left": left.numpy(), "right": right.numpy()})[0]
    return torch.from_numpy(out)


@pytest.mark.parametrize("size", [(128, 256), (150, 300)])  # 150x300 runs padded to 192x320 by the project's padder
def test_onnx_runtime_reproduces_pytorch(tmp_path, tiny_t, pair, size):
    left, right = pair(*size)
    padder = InputPadder(left.shape)
    left_p, right_p = padder.pad(left, right)
    path = export_onnx(tiny_t, tmp_path / "m.onnx", *padder.padded_shape)
    with torch.no_grad():
        reference = padder.unpad(tiny_t(left_p, right_p))
    out = padder.unpad(_ort(path, left_p, right_p))
    assert out.shape == (1, 1, *size)
    assert ((out - reference).abs().max() / reference.abs().max()).item() < 1e-4


def test_the_graph_is_standard_and_describes_itself(tmp_path, tiny_t):
    path = export_onnx(tiny_t, tmp_path / "m.onnx", 64, 128)
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    ops = {node.op_type for node in model.graph.node}
    assert "GridSample" in ops and "BatchNormalization" not in ops and "ConvTranspose" in ops
    assert all(node.domain in ("", "ai.onnx") for node in model.graph.node)  # no custom operator
    assert model.opset_import[0].version == OPSET
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["fadnet_nas.spec_hash"] == tiny_t.spec.content_hash
    assert json.loads(meta["fadnet_nas.input_shape"]) == [1, 3, 64, 128]
    assert json.loads(meta["fadnet_nas.normalisation"])["mean"] == [0.485, 0.456, 0.406]
    assert "multiples of 64" in meta["fadnet_nas.input_size_rule"]
    assert spec_from_dict(yaml.safe_load(meta["fadnet_nas.spec_yaml"])).content_hash == tiny_t.spec.content_hash


def test_deploy_command_exports_and_verifies(tmp_path):
    out = tmp_path / "t.onnx"
    result = run_cli("fadnet_nas.deploy", "--spec", "fadnet-t", "--height", "64", "--width", "128", "-o", str(out), "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["opset"] == OPSET and report["max_rel_diff_vs_pytorch"] < 1e-4 and out.is_file()


def test_deploy_command_fp16(tmp_path):
    out = tmp_path / "t16.onnx"
    result = run_cli("fadnet_nas.deploy", "--spec", "fadnet-t", "--height", "64", "--width", "128", "-o", str(out),
                     "--precision", "fp16", "--json")
    assert result.returncode == 0, result.stderr
    model = onnx.load(str(out))
    assert model.graph.input[0].type.tensor_type.elem_type == onnx.TensorProto.FLOAT16


@pytest.mark.parametrize("args, needle", [
    (["--height", "100", "--width", "128"], "--height/--width"),
    (["--weights", "missing.pth"], "missing.pth"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, args, needle):
    out = tmp_path / "bad.onnx"
    result = run_cli("fadnet_nas.deploy", "--spec", "fadnet-t", "-o", str(out), *args)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], result.stderr
    assert not out.exists() and not list(tmp_path.iterdir())



def test_the_parity_check_fails_on_nan_weights(tmp_path, capsys):
    import fadnet_nas
    import fadnet_nas.cli
    from fadnet_nas.deploy.__main__ import main as deploy_main

    model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    with torch.no_grad():
        next(p for p in model.parameters() if p.dim() == 4).fill_(float("nan"))
    fadnet_nas.save_checkpoint(tmp_path / "nan.pth", model)
    out = tmp_path / "nan.onnx"
    code = fadnet_nas.cli.run(deploy_main, ["--spec", "fadnet-t", "--weights", str(tmp_path / "nan.pth"), "--height", "64",
                                            "--width", "128", "-o", str(out)])
    captured = capsys.readouterr()
    assert code == 1, captured.out + captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {out}: the model's output is not finite"), captured.err
    assert "OUTSIDE" not in captured.out


def test_a_normalised_correlation_exports_and_runs_like_pytorch(tmp_path, pair):
    import fadnet_nas

    torch.manual_seed(0)
    spec = fadnet_nas.variant("fadnet-t").replace(name="t-ncc", correlation={"normalize": "channels"})
    model = fadnet_nas.build_model(spec).eval()
    left, right = pair(64, 128)
    path = export_onnx(model, tmp_path / "m.onnx", 64, 128)
    with torch.no_grad():
        reference = model(left, right)
    assert ((_ort(path, left, right) - reference).abs().max() / reference.abs().max()).item() < 1e-4
