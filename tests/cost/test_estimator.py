"""``--device`` is resolved in one function; the three latency estimators share one call."""

from __future__ import annotations

import pytest

import fadnet_nas
from fadnet_nas.cost import FlopBound, MeasuredLatency, PredictedLatency, latency_estimator, resolve_device
from fadnet_nas.cost.profiles import device_profile, list_profiles
from fadnet_nas.errors import UsageError


def test_builtin_names_are_profiles_and_torch_devices_are_local():
    agx = resolve_device("agx")
    assert agx.is_profile and agx.label == "profile:agx" and agx.torch_device is None
    cpu = resolve_device("cpu")
    assert not cpu.is_profile and cpu.label == "cpu" and str(cpu.torch_device) == "cpu"
    assert resolve_device("auto").torch_device is not None


def test_a_file_named_like_a_device_does_not_take_over(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cpu").write_text("not a profile")
    (tmp_path / "agx").write_text("not a profile either")
    assert str(resolve_device("cpu").torch_device) == "cpu"
    assert resolve_device("agx").profile == device_profile("agx")


def test_a_yaml_path_is_a_profile_file(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text(device_profile("agx").dumps())
    target = resolve_device(str(path))
    assert target.is_profile and target.profile.path == path


@pytest.mark.parametrize("value, message", [
    ("tpu", "is not a torch device"),
    ("nope", "nor a device profile (built-in: " + ", ".join(list_profiles())),
])
def test_unknown_devices_are_one_line_usage_errors(value, message):
    with pytest.raises(UsageError, match="^device: ") as info:
        resolve_device(value)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_profiles_are_refused_where_only_a_local_device_makes_sense():
    with pytest.raises(UsageError, match="proxy device: 'agx' is not a torch device"):
        resolve_device("agx", profiles=False, what="proxy device")


def test_the_estimators_answer_the_same_call():
    spec = fadnet_nas.variant("fadnet-t").replace(encoder_ratio=1, decoder_ratio=1)
    agx, cpu = resolve_device("agx"), resolve_device("cpu")
    assert isinstance(latency_estimator(agx), PredictedLatency)
    assert isinstance(latency_estimator(cpu), MeasuredLatency)
    predicted = latency_estimator(agx).estimate(spec, 64, 128)
    measured = MeasuredLatency(cpu, warmup=0, repeats=1).estimate(spec, 64, 128)
    bound = FlopBound(agx).estimate(spec, 64, 128)
    assert predicted.source == "predicted" and measured.source == "measured" and bound.source == "flop-bound"
    assert measured.spread_ms is not None and measured.latency_ms > 0
    assert 0 < bound.latency_ms <= predicted.latency_ms  # a profile never predicts below its own peak rate
    # sizes that are not multiples of 64 are priced padded
    assert latency_estimator(agx).estimate(spec, 60, 100).latency_ms == pytest.approx(predicted.latency_ms)
