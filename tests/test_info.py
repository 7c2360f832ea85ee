"""``python -m fadnet_nas.info`` as a user runs it."""

from __future__ import annotations

import json

import torch

from .helpers import run_cli


def test_info_prints_spec_parameters_and_macs():
    result = run_cli("fadnet_nas.info", "--spec", "spaces/fadnet-t.yaml", "--height", "128", "--width", "256")
    assert result.returncode == 0, result.stderr
    assert "name: fadnet-t" in result.stdout
    assert "parameters   1.65 M (1,645,984)" in result.stdout
    assert "GMAC at 128x256 [fvcore; multiply-accumulates" in result.stdout
    assert "latency" not in result.stdout


def test_info_json_with_measured_latency_and_padding():
    result = run_cli("fadnet_nas.info", "--spec", "fadnet-t", "--height", "100", "--width", "200",
                     "--latency", "--repeats", "2", "--warmup", "1", "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["parameters"] == 1645984 and info["run_input"] == [128, 256] and info["input"] == [100, 200]
    assert info["gmacs"] > 0 and info["mac_counter"] == "fvcore"
    latency = info["latency"]
    assert latency["source"] == "measured" and latency["device"] == "cpu" and latency["repeats"] == 2
    assert 0 < latency["min_ms"] <= latency["median_ms"] <= latency["p90_ms"]


def test_info_rejects_an_unavailable_device_in_one_line():
    if torch.cuda.is_available():
        return
    result = run_cli("fadnet_nas.info", "--spec", "fadnet-t", "--height", "64", "--width", "64", "--latency", "--device", "cuda")
    assert result.returncode == 2
    assert result.stderr.strip() == "error: --device: cuda requested but CUDA is not available on this machine"


def test_info_help_documents_defaults():
    result = run_cli("fadnet_nas.info", "--help")
    text = " ".join(result.stdout.split())  # (the ranges shown beside the defaults move the line breaks)
    assert result.returncode == 0 and "[an integer in [1, 1048576]] (default: 576)" in text and "--latency" in text
