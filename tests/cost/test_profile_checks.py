"""A device profile is checked when it is loaded: a kernel-level model with NaN, negative or missing coefficients,
a ``kinds`` given as a list or short coefficient lists is one line naming the file and the field, and
``info --latency --json`` never prints NaN (issue 28)."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

import fadnet_nas
from fadnet_nas import cli, info
from fadnet_nas.cost import load_profile
from fadnet_nas.cost.kernel_model import KernelLatencyModel, Recording, spec_kernels_of
from fadnet_nas.cost.profiles import device_profile
from fadnet_nas.errors import ProfileError

BASE = fadnet_nas.variant("fadnet-s")


@pytest.fixture(scope="module")
def kernel_profile_text(tmp_path_factory):
    """A kernel-level profile fitted on made-up kernel times (shapes from the meta device: nothing runs)."""
    recordings, whole_ms = [], []
    for spec in (BASE, BASE.replace(encoder_ratio=1, decoder_ratio=1)):  # fadnet-s's recording is then cached for info
        meta = spec_kernels_of(spec, 64, 128)
        kernels = [dataclasses.replace(k, seconds=1e-6 * (1.0 + sum(k.features) / 64)) for k in meta.kernels]
        recordings.append(Recording(kernels, meta.free_ops))
        whole_ms.append(sum(k.seconds for k in kernels) * 1e3 * 1.1)
    profile = dataclasses.replace(device_profile("agx"), name="made-up", model=KernelLatencyModel.calibrate(
        recordings, whole_ms, (64, 128)))
    return profile.dumps()


@pytest.fixture
def kernel_profile(tmp_path, kernel_profile_text):
    path = tmp_path / "kernel.yaml"
    path.write_text(kernel_profile_text)
    return path


def _edit(path, change):
    data = yaml.safe_load(path.read_text())
    change(data["kernel_model"])
    path.write_text(yaml.safe_dump(data))
    return path


def _info_json(path, capsys, height=64, width=128):  # (fails while loading the profile: nothing is counted)
    status = cli.run(info.main, ["--spec", "fadnet-s", "--device", str(path), "--latency", "--json", "--height",
                                 str(height), "--width", str(width)])
    out, err = capsys.readouterr()
    return status, out, err


def test_a_sound_kernel_profile_predicts_a_positive_latency(kernel_profile):
    assert 0 < load_profile(kernel_profile).predict_ms(BASE, 64, 128) < float("inf")


def _set_first_group_coef(value):
    def change(model):
        model["predictor"]["groups"][0]["coef"][0] = value
    return change


@pytest.mark.parametrize("change, field, problem", [
    (lambda m: m.update(scale=float("nan")), "kernel_model.scale", "expected a finite number, got nan"),
    (lambda m: m.update(scale=-5), "kernel_model.scale", "must be > 0, got -5"),
    (lambda m: m.update(scale=0), "kernel_model.scale", "must be > 0, got 0"),
    (lambda m: m.update(overhead_ms_per_op=float("inf")), "kernel_model.overhead_ms_per_op", "expected a finite number"),
    (lambda m: m.update(overhead_ms_per_op=-1.0), "kernel_model.overhead_ms_per_op", "must be >= 0"),
    (lambda m: m["predictor"].update(groups=[], kinds={}), "kernel_model.predictor.kinds",
     "has no predictor of 'conv', 'deconv' kernels"),
    (lambda m: m["predictor"].update(kinds=[1.0, 2.0]), "kernel_model.predictor.kinds",
     "expected a mapping of kernel kind: coefficients, got a list"),
    (lambda m: m["predictor"]["kinds"].update(conv=[1e-9]), "kernel_model.predictor.kinds.conv",
     "expected 3 values, got 1"),
    (lambda m: m["predictor"]["kinds"].update(conv="fast"), "kernel_model.predictor.kinds.conv",
     "expected a list of 3 coefficients"),
    (_set_first_group_coef(float("nan")), "kernel_model.predictor.groups[0].coef[0]", "expected a finite number"),
    (lambda m: m["predictor"]["groups"][0].update(coef=[1.0]), "kernel_model.predictor.groups[0].coef",
     "expected"),
    (lambda m: m["predictor"]["groups"][0].update(floor_s=-1.0), "kernel_model.predictor.groups[0].floor_s", "must be >= 0"),
    (lambda m: m["predictor"]["groups"][0].update(group="conv"), "kernel_model.predictor.groups[0].group", "expected a list"),
    (lambda m: m.pop("height"), "kernel_model.height", "missing"),
    (lambda m: m.update(speed=1), "kernel_model.speed", "unknown key"),
])
def test_a_broken_kernel_model_is_one_line_naming_file_and_field(kernel_profile, capsys, change, field, problem):
    path = _edit(kernel_profile, change)
    with pytest.raises(ProfileError) as error:
        load_profile(path)
    assert str(error.value).startswith(f"{path}: {field}: ") and problem in str(error.value), str(error.value)
    status, out, err = _info_json(path, capsys)
    assert status == 2 and out == "" and err.count("\n") == 1 and "NaN" not in err and field in err


def test_coefficients_that_sum_to_no_latency_are_refused_when_predicting(kernel_profile, capsys):
    def negative(model):  # each field in range, but every kernel at a negative time, clamped to a floor of 0
        for row in model["predictor"]["groups"]:
            row["coef"] = [-1.0] * len(row["coef"])
            row["floor_s"] = 0.0
        model["predictor"]["floors"] = []
        model["predictor"]["kinds"] = {k: [-1.0] * len(v) for k, v in model["predictor"]["kinds"].items()}
        model["overhead_ms_per_op"] = 0.0

    path = _edit(kernel_profile, negative)
    with pytest.raises(ProfileError) as error:
        load_profile(path).predict_ms(BASE, 64, 128)
    assert str(error.value).startswith(f"{path}: kernel_model: predicts 0.0 ms for fadnet-s") and "not a latency" in str(error.value)


def test_both_latency_models_predict_through_one_protocol(kernel_profile):
    """A profile predicts with its ``model`` (the LatencyModel protocol) whichever model that is, and writes each
    under its ``file_key``: no branch on the kind of model in the profile."""
    roofline_only, with_kernels = device_profile("agx"), load_profile(kernel_profile)
    assert roofline_only.model is roofline_only.roofline and roofline_only.model.file_key == "model"
    assert isinstance(with_kernels.model, KernelLatencyModel) and with_kernels.model.file_key == "kernel_model"
    for profile in (roofline_only, with_kernels):
        direct = profile.model.predict_spec_ms(BASE, 64, 128, profile.precision)
        assert profile.predict_ms(BASE, 64, 128) == direct > 0
        assert set(profile.to_dict()) >= {"model", profile.model.file_key}
    assert with_kernels.predict_ms(BASE, 64, 128) == with_kernels.model.predict_ms(spec_kernels_of(BASE, 64, 128))
