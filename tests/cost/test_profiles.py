"""Device latency profiles: per-layer costs, the fitted model, built-in profiles, the CLIs."""

from __future__ import annotations

import json

import pytest
import yaml

import fadnet_nas
from fadnet_nas.cost.layers import spec_costs
from fadnet_nas.cost.macs import fvcore_macs
from fadnet_nas.cost.paper_profiles import published_profile
from fadnet_nas.cost.profiles import (
    LatencyPoint,
    RooflineModel,
    calibrate,
    device_profile,
    fit,
    list_profiles,
    load_profile,
)
from fadnet_nas.errors import ProfileError
from fadnet_nas.spec.published import PUBLISHED, PUBLISHED_DEVICES

from ..helpers import run_cli

DEVICES = list(PUBLISHED_DEVICES)


@pytest.mark.parametrize("ratios", [(2, 1), (3, 5)])
def test_per_layer_macs_sum_to_fvcore(ratios):
    spec = fadnet_nas.variant("fadnet-t").replace(encoder_ratio=ratios[0], decoder_ratio=ratios[1])
    costs = spec_costs(spec, 128, 256)
    reference = fvcore_macs(fadnet_nas.build_model(spec), 128, 256).macs
    assert abs(costs.macs - reference) / reference < 0.02
    assert {layer.half for layer in costs.layers} == {"encoder", "decoder", "other"}
    assert all(layer.elements > 0 for layer in costs.layers)


def test_encoder_and_decoder_ratios_shift_latency_differently():
    base = fadnet_nas.variant("fadnet-t").replace(encoder_ratio=2, decoder_ratio=2)
    more_d = base.replace(decoder_ratio=8)
    more_e = base.replace(encoder_ratio=8)
    c_base, c_d, c_e = (spec_costs(s, 576, 960) for s in (base, more_d, more_e))
    # raising D adds decoder cost only (the encoder's layers are the same)
    assert c_d.macs_by_half()["encoder"] == c_base.macs_by_half()["encoder"]
    assert c_d.bytes_by_half()["encoder"] == c_base.bytes_by_half()["encoder"]
    assert c_d.macs_by_half()["decoder"] > c_base.macs_by_half()["decoder"]
    assert c_e.macs_by_half()["encoder"] > c_base.macs_by_half()["encoder"]
    profile = device_profile("agx")
    t_base, t_d, t_e = (profile.predict_ms(s, 576, 960) for s in (base, more_d, more_e))
    parts_base, parts_d = (profile.roofline.breakdown_ms(c) for c in (c_base, c_d))
    assert parts_d["encoder"] == pytest.approx(parts_base["encoder"])
    assert t_d > t_base and t_e > t_base
    assert abs((t_d - t_base) - (t_e - t_base)) > 0.05 * (t_e - t_base)


@pytest.mark.parametrize("device", DEVICES)
def test_builtin_profiles_predict_the_published_runtimes(device):
    profile = device_profile(device)
    assert device in list_profiles() and profile.name == device
    assert len(profile.loo_errors) == 4 and profile.loo_mape < 25
    bound = max(abs(e) for e in profile.loo_errors)
    for name, published in PUBLISHED.items():
        milliseconds = published.runtimes_ms[device]
        point = next(p for p in profile.points if p.spec.name == name)
        assert point.latency_ms == pytest.approx(milliseconds) and "Tables 9-10" in point.source
        error = abs(profile.predict_ms(fadnet_nas.variant(name), 576, 960) / milliseconds - 1)
        assert error <= bound + 1e-6 and error < 0.25


@pytest.mark.parametrize("device", DEVICES)
def test_refitting_the_published_points_reproduces_the_shipped_profile(device):
    shipped, refit = device_profile(device), published_profile(device)
    for key in ("macs_per_s", "bytes_per_s", "overhead_ms_per_layer"):
        assert getattr(refit.roofline, key) == pytest.approx(getattr(shipped.roofline, key), rel=1e-9)
    assert refit.loo_errors == pytest.approx(shipped.loo_errors, abs=1e-6)


def _synthetic_points(model: RooflineModel) -> list[LatencyPoint]:
    base = fadnet_nas.variant("fadnet-t")
    points = []
    for e, d in [(1, 1), (2, 6), (6, 2), (4, 4), (8, 8), (12, 3)]:
        spec = base.replace(encoder_ratio=e, decoder_ratio=d)
        points.append(LatencyPoint(spec, 128, 256, model.predict_costs_ms(spec_costs(spec, 128, 256)), "synthetic"))
    return points


def test_fit_recovers_known_parameters():
    truth = RooflineModel(macs_per_s=2e11, bytes_per_s=2.5e10, overhead_ms_per_layer=0.01)
    points = _synthetic_points(truth)
    fixed = fit(points, balance=truth.balance_macs_per_byte)
    assert fixed.macs_per_s == pytest.approx(truth.macs_per_s, rel=1e-6)
    assert fixed.overhead_ms_per_layer == pytest.approx(truth.overhead_ms_per_layer, rel=1e-6)
    free = fit(points)  # balance from the log grid: recovered to its resolution
    assert free.balance_macs_per_byte == pytest.approx(truth.balance_macs_per_byte, rel=0.02)
    assert free.macs_per_s == pytest.approx(truth.macs_per_s, rel=0.05)
    assert free.overhead_ms_per_layer == pytest.approx(truth.overhead_ms_per_layer, rel=0.05)


def test_profile_yaml_round_trip(tmp_path):
    truth = RooflineModel(macs_per_s=2e11, bytes_per_s=2.5e10, overhead_ms_per_layer=0.01)
    profile = calibrate("synthetic", "made up", _synthetic_points(truth)[:4], balance=8.0, created_by="test")
    path = tmp_path / "p.yaml"
    profile.dump(path)
    loaded = load_profile(path)
    assert loaded.model == profile.model and loaded.points == profile.points and loaded.path == path
    assert loaded.loo_errors == pytest.approx(profile.loo_errors, abs=1e-6)
    assert loaded.predict_ms(fadnet_nas.variant("fadnet-t"), 128, 256) == pytest.approx(
        profile.predict_ms(fadnet_nas.variant("fadnet-t"), 128, 256))


def test_info_with_a_bad_profile_is_one_line_naming_file_and_key(tmp_path):
    data = yaml.safe_load((device_profile("agx").path).read_text())
    data["model"]["macs_per_s"] = -1
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    result = run_cli("fadnet_nas.info", "--spec", "fadnet-t", "--device", str(bad), "--latency")
    assert result.returncode == 2
    assert result.stderr.strip() == f"error: {bad}: model.macs_per_s: must be > 0, got -1"


def test_info_predicts_with_a_builtin_profile():
    result = run_cli("fadnet_nas.info", "--spec", "fadnet-t", "--device", "agx", "--latency", "--json")
    assert result.returncode == 0, result.stderr
    latency = json.loads(result.stdout)["latency"]
    assert latency["source"] == "predicted" and latency["profile"] == "agx" and latency["calibration_points"] == 4
    assert latency["latency_ms"] == pytest.approx(43.0, rel=0.25)
    text = run_cli("fadnet_nas.info", "--spec", "fadnet-t", "--device", "agx", "--latency").stdout
    assert "predicted by profile 'agx' (" in text and "LOO error" in text


def test_profile_cli_measures_and_writes_a_loadable_profile(tmp_path):
    out = tmp_path / "cpu.yaml"
    result = run_cli("fadnet_nas.profile", "--device", "cpu", "--name", "tiny-cpu", "-o", str(out), "--height", "64",
                     "--width", "128", "--calibration", "1:1,2:2", "--holdout", "2", "--repeats", "1",
                     "--warmup", "0", "--no-progress")
    assert result.returncode == 0, result.stderr
    assert "held-out MAPE" in result.stdout
    profile = load_profile(out)
    assert profile.name == "tiny-cpu" and len(profile.points) == 2 and len(profile.holdout) == 2
    assert profile.points[0].details["repeats"] == 1 and profile.points[0].height == 64
    assert profile.predict_ms(fadnet_nas.variant("fadnet-t"), 64, 128) > 0
    info = run_cli("fadnet_nas.info", "--spec", "fadnet-t", "--device", str(out), "--latency", "--height", "64",
                   "--width", "128", "--json")
    assert info.returncode == 0, info.stderr
    assert json.loads(info.stdout)["latency"]["profile"] == "tiny-cpu"


@pytest.mark.parametrize("change, message", [
    (lambda d: d["accuracy"].update(loo_errors="abc"), "accuracy.loo_errors: expected a list of numbers, got 'abc'"),
    (lambda d: d["points"][0].update(details="fast"), "points[0].details: expected a mapping, got 'fast'"),
    (lambda d: d["points"][0].update(height="tall"), "points[0].height: expected an integer, got 'tall'"),
    (lambda d: d["model"].update(macs_per_s=float("nan")), "model.macs_per_s: expected a finite number"),
    (lambda d: d["model"].update(bogus=1), "model.bogus: unknown key"),
])
def test_profile_fields_of_the_wrong_type_are_one_line(tmp_path, change, message):
    data = yaml.safe_load((device_profile("agx").path).read_text())
    change(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ProfileError) as info:
        load_profile(path)
    assert str(info.value) == f"{path}: {message}" or str(info.value).startswith(f"{path}: {message}")
