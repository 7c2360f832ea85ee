"""The kernel-level latency model: recording, fitting, saving, predicting, refusing what it cannot see."""

from __future__ import annotations

import math

import pytest
import torch

import fadnet_nas
from fadnet_nas.cli import run
from fadnet_nas.cost import load_profile
from fadnet_nas.cost.kernel_model import Kernel, KernelLatencyModel, KernelPredictor, spec_kernels_of, timed_kernels
from fadnet_nas.deploy import prepare
from fadnet_nas.errors import ProfileError
from fadnet_nas.profile import main as profile_main
from fadnet_nas.search.__main__ import main as search_main
from fadnet_nas.spec.space import SPACES


def test_meta_recording_sees_the_kernels_a_real_forward_runs():
    spec = fadnet_nas.variant("fadnet-t")
    meta = spec_kernels_of(spec, 64, 128)
    real = timed_kernels(prepare(fadnet_nas.build_model(spec).eval()), 64, 128, torch.device("cpu"), repeats=1)
    assert [(k.kind, k.group, k.features) for k in meta.kernels] == [(k.kind, k.group, k.features) for k in real.kernels]
    assert meta.n_ops == real.n_ops and all(k.seconds is None for k in meta.kernels)
    assert all(k.seconds > 0 for k in real.kernels)
    convs = [k for k in meta.kernels if k.kind == "conv"]
    first = convs[0]  # the extractor's 7x7 stride-2 conv: 3 -> bE = 2E channels at half resolution
    assert first.group[:5] == ("conv", 7, 2, 32, 64) and first.features == (3.0, 2.0 * spec.encoder_ratio)
    assert any(k.kind == "deconv" for k in meta.kernels) and any(k.kind == "correlation" for k in meta.kernels)


def test_a_group_fit_recovers_a_staircase_and_falls_back_per_kind():
    samples = []
    for cin in (4, 8, 12, 16, 20, 24, 32, 40):
        for cout in (4, 16, 24, 32):
            seconds = 1e-6 * ((-(-cin // 16)) * (-(-cout // 16)) * 50 + cin * cout * 0.1 + 3)
            samples.append(Kernel("conv", ("conv", 3, 1, 64, 128, "torch.float32"), (float(cin), float(cout)), seconds))
    predictor = KernelPredictor.fit(samples)
    for k in samples:
        assert predictor.predict(k) == pytest.approx(k.seconds, rel=1e-6)
    unseen = Kernel("conv", ("conv", 3, 1, 32, 64, "torch.float32"), (8.0, 8.0))  # another size: the pooled fit
    assert predictor.predict(unseen) > 0
    assert KernelPredictor.from_dict(predictor.to_dict()).predict(samples[5]) == pytest.approx(predictor.predict(samples[5]))


def test_the_convolution_kinds_are_required_of_a_kernel_model_not_of_a_predictor():
    samples = [Kernel("conv", ("conv", 3, 1, 64, 128, "torch.float32"), (float(c), float(c + 4)), 1e-6 * c) for c in range(4, 40, 4)]
    predictor = KernelPredictor.fit(samples)  # convolutions only: a valid predictor, saved and read back
    assert KernelPredictor.from_dict(predictor.to_dict()).kinds.keys() == {"conv"}
    model = KernelLatencyModel(predictor, scale=1.0, size=(64, 128)).to_dict()
    with pytest.raises(ProfileError, match=r"^<kernel model>: predictor\.kinds: has no predictor of 'deconv' kernels"):
        KernelLatencyModel.from_dict(model)  # a model prices whole forwards, which run deconvolutions too


def test_a_kernel_profile_predicts_its_calibration_specs_within_its_recorded_error(tmp_path):
    out = tmp_path / "kernel.yaml"
    args = ["--device", "cpu", "--name", "k", "-o", str(out), "--height", "64", "--width", "128", "--calibration",
            "1:1,2:1,1:2,2:2,3:1,1:3", "--holdout", "2", "--repeats", "2", "--warmup", "1", "--threads", "1",
            "--no-progress"]
    assert run(profile_main, args) == 0
    profile = load_profile(out)
    assert isinstance(profile.model, KernelLatencyModel) and profile.model.size == (64, 128)
    for point, recorded in zip(profile.points, profile.fit_errors):  # what it recorded, it predicts after loading
        predicted = profile.predict_ms(point.spec, 64, 128)
        assert predicted / point.latency_ms - 1.0 == pytest.approx(recorded, abs=1e-6)
    # how small the errors are is a property of the machine's quiet, measured by benchmarks/bench_profile_cpu.py:
    # here, beside other tests on two cores, a bound on them failed now and then
    assert all(math.isfinite(e) for e in profile.fit_errors) and len(profile.fit_errors) == len(profile.points) == 6
    for row in profile.holdout:
        spec = fadnet_nas.variant("fadnet-s").replace(encoder_ratio=row["encoder_ratio"], decoder_ratio=row["decoder_ratio"])
        assert profile.predict_ms(spec, 64, 128) == pytest.approx(row["predicted_ms"], abs=1e-3)  # rows keep 4 decimals
    # the search prices candidates with it
    space = tmp_path / "tiny.yaml"
    space.write_text(f"name: tiny\nbase: {SPACES.folder() / 'fadnet-s.yaml'}\nparams:\n  encoder_ratio: {{choices: [1, 2]}}\n"
                     "  decoder_ratio: {choices: [1]}\n")
    import optuna

    storage = f"sqlite:///{tmp_path / 'db'}"
    assert run(search_main, ["--quick", "--budget-ms", "1e5", "--device", str(out), "--height", "64", "--width", "128",
                             "--space", str(space), "--storage", storage, "--out", str(tmp_path / "s"), "--no-progress",
                             "--study-name", "s", "--accuracy", "proxy", "--sampler", "grid", "--trials", "2"]) == 0
    trials = optuna.load_study(study_name="s", storage=storage).trials
    for t in trials:
        spec = fadnet_nas.variant("fadnet-s").replace(**t.params)
        assert t.user_attrs["latency_source"] == "predicted"
        assert t.user_attrs["latency_ms"] == pytest.approx(profile.predict_ms(spec, 64, 128), rel=1e-9)


def test_kernel_model_refuses_backends_that_hide_their_kernels(tmp_path, capsys):
    code = run(profile_main, ["--device", "cpu", "--name", "k", "-o", str(tmp_path / "k.yaml"), "--backend", "compiled",
                              "--model", "kernel"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and err[0].startswith("error: --model kernel:") and "roofline model" in err[0]
    assert not (tmp_path / "k.yaml").exists()
