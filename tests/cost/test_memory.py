"""Sizes and specs inside their bounds whose tensors cannot fit are refused, with the estimate, before anything is
built; a profile's prediction needs shapes only and still works there (issue 28)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

import fadnet_nas
from fadnet_nas import cli, info
from fadnet_nas.cli import VERBS
from fadnet_nas.cost.memory import forward_bytes, machine_memory_bytes, memory_problem

HUGE = ["--height", "99968", "--width", "99968"]
#: a spec inside the bounds whose widest convolution's weights alone are about 150 GB
WIDE = fadnet_nas.variant("fadnet-t").replace(name="wide", encoder_ratio=64, decoder_ratio=64,
                                             encoder_channels=(2, 4, 8, 16, 32, 1024))


def test_the_estimate_is_a_lower_bound_from_shapes():
    small = forward_bytes(fadnet_nas.variant("fadnet-t"), 576, 960)
    assert 576 * 960 * 3 * 2 * 4 < small < 2**30
    assert forward_bytes(fadnet_nas.variant("fadnet-t"), 576, 960, batch=8) > 8 * 576 * 960 * 3 * 2 * 4
    assert forward_bytes(fadnet_nas.variant("fadnet-t"), 99968, 99968) > 2 * 3 * 99968**2 * 4  # the inputs alone
    assert forward_bytes(WIDE, 64, 64) > 1e11  # the weights alone
    assert machine_memory_bytes("cpu") > 2**30
    assert memory_problem(fadnet_nas.variant("fadnet-t"), 64, 128) is None


@pytest.fixture
def files(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # whatever a command writes by default stays in the test's folder
    spec = fadnet_nas.variant("fadnet-t").replace(name="tiny", encoder_ratio=1, decoder_ratio=1)
    fadnet_nas.dump_spec(spec, tmp_path / "tiny.yaml")
    fadnet_nas.dump_spec(WIDE, tmp_path / "wide.yaml")
    fadnet_nas.save_checkpoint(tmp_path / "w.pth", fadnet_nas.build_model(spec))
    for side in ("l", "r"):
        cv2.imwrite(str(tmp_path / f"{side}.png"), np.full((64, 128, 3), 80, np.uint8))
    return tmp_path


@pytest.mark.parametrize("verb, argv, option", [
    ("deploy", ["--spec", "fadnet-t", "-o", "{tmp}/m.onnx", *HUGE], "--height/--width/--batch: exporting of fadnet-t"),
    ("deploy", ["--spec", "fadnet-t", "-o", "{tmp}/m.onnx", "--batch", "100000"], "--height/--width/--batch: exporting"),
    ("deploy", ["--spec", "{tmp}/wide.yaml", "-o", "{tmp}/m.onnx", "--height", "64", "--width", "128"],
     "--height/--width/--batch: exporting of wide at 64x128 needs at least"),
    ("predict", ["--spec", "{tmp}/tiny.yaml", "--weights", "{tmp}/w.pth", "{tmp}/l.png", "{tmp}/r.png", "-o", "{tmp}/d.png",
                 "--max-pixels", "0", *HUGE, "--device", "cpu"], "{tmp}/l.png: running the network of tiny"),
    ("train", ["--spec", "fadnet-t", "-o", "{tmp}/run", *HUGE, "--device", "cpu"], "--height/--width/--batch-size: training"),
    ("evaluate", ["--spec", "{tmp}/tiny.yaml", "--weights", "{tmp}/w.pth", *HUGE, "--device", "cpu"],
     "--height/--width: scoring of tiny at 99968x99968"),
    ("info", ["--spec", "fadnet-t", "--latency", "--device", "cpu", *HUGE], "--height/--width: measuring the latency"),
    ("data", ["preview", "-o", "{tmp}/p", *HUGE], "--height/--width: a synthetic sample at 99968x99968 holds at least"),
])
def test_what_cannot_fit_is_refused_with_the_estimate_before_it_is_built(files, verb, argv, option, capsys):
    main = __import__(VERBS[verb][0], fromlist=["main"]).main
    status = cli.run(main, [a.format(tmp=files) for a in argv])
    out, err = capsys.readouterr()
    assert status == 2 and out == "" and err.count("\n") == 1, err
    assert err.startswith(f"error: {option.format(tmp=files)}") and " GB" in err and "more than the" in err, err
    assert sorted(p.name for p in files.iterdir()) == ["l.png", "r.png", "tiny.yaml", "w.pth", "wide.yaml"]


def test_a_profile_predicts_sizes_no_machine_could_run(capsys):
    """A profile's prediction needs shapes only: info --device agx works at sizes far beyond memory."""
    status = cli.run(info.main, ["--spec", "fadnet-t", "--device", "agx", "--latency", "--json", *HUGE])
    out, err = capsys.readouterr()
    assert status == 0, err
    result = json.loads(out)
    assert result["run_input"] == [99968, 99968] and result["latency"]["latency_ms"] > 1e4
    assert result["mac_counter"] == "shapes (meta device)" and result["gmacs"] > 1e4


def test_the_count_from_shapes_is_fvcore_s():
    from fadnet_nas.cost import count_macs
    from fadnet_nas.cost.macs import shape_macs

    spec = fadnet_nas.variant("fadnet-t")
    fvcore = count_macs(fadnet_nas.build_model(spec), 128, 256)
    shapes = shape_macs(spec, 128, 256)
    assert shapes.macs == fvcore.macs and shapes.activations == fvcore.activations
    assert shapes.by_operator == fvcore.by_operator
