"""The spec-built model: released test vector, checkpoints, padding, other placements."""

from __future__ import annotations

import pytest
import torch

import fadnet_nas
from fadnet_nas import CheckpointError, InputPadder, load_checkpoint, run_padded, save_checkpoint
from fadnet_nas.errors import OutputError

from ..helpers import reference_file


def _close(ours: torch.Tensor, reference: torch.Tensor) -> None:
    assert ours.shape == reference.shape
    scale = reference.abs().max().item()
    assert (ours - reference).abs().max().item() <= 1e-4 * scale


@pytest.fixture(scope="module")
def vector():
    return torch.load(reference_file("fadnet_t_vector.pt"), weights_only=False)


def test_released_fadnet_t_vector_is_reproduced(vector):
    model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    load_checkpoint(model, vector)  # the vector is saved as released: 'state_dict' with 'module.'
    assert next(iter(vector["state_dict"])).startswith("module.")
    model.eval()
    x = vector["eval_input"]
    with torch.no_grad():
        initial, final = model(x[:, :3], x[:, 3:], return_initial=True)
        _close(initial, vector["eval_output_cunet"])
        _close(final, vector["eval_output_final"])
        _close(model(x[:, :3], x[:, 3:]), vector["eval_output_final"])
    model.train()
    x = vector["train_input"]
    with torch.no_grad():
        initial, final = model(x[:, :3], x[:, 3:])
    assert len(initial) == len(final) == 7
    for ours, ref in zip(initial, vector["train_outputs_cunet"]):
        _close(ours, ref)
    for ours, ref in zip(final, vector["train_outputs_final"]):
        _close(ours, ref)


def test_train_mode_returns_seven_scales_in_full_resolution_pixels(tiny_spec):
    model = fadnet_nas.build_model(tiny_spec)
    left, right = torch.randn(2, 3, 128, 192), torch.randn(2, 3, 128, 192)
    initial, final = model(left, right)
    for outputs in (initial, final):
        assert [tuple(o.shape[-2:]) for o in outputs] == [(128 // 2**s, 192 // 2**s) for s in range(7)]
    assert all((o >= 0).all() for o in final)  # ReLU on every refined scale


@pytest.mark.parametrize("changes", [
    {"correlation": {"stride": 4}},
    {"correlation": {"stride": 16}},
    {"block": "plain"},
    {"correlation": {"range": 20}, "max_disp": 96},
    {"encoder_channels": [1, 2, 4, 8, 8, 16], "decoder_channels": [16, 8, 4, 2, 1, 1], "redir_channels": 1},
])
def test_other_spec_choices_build_and_run(tiny_spec, changes):
    spec = tiny_spec.replace(**changes)
    model = fadnet_nas.build_model(spec).eval()
    with torch.no_grad():
        out = model(torch.randn(1, 3, 64, 128), torch.randn(1, 3, 64, 128))
    assert out.shape == (1, 1, 64, 128) and torch.isfinite(out).all()
    model.train()
    initial, final = model(torch.randn(2, 3, 64, 128), torch.randn(2, 3, 64, 128))
    sum(o.mean() for o in initial + final).backward()
    assert model.extract_network.conv1[0].weight.grad.abs().sum() > 0


def test_the_correlation_range_can_change_without_new_weights(tiny_spec, tmp_path):
    model = fadnet_nas.build_model(tiny_spec)
    save_checkpoint(tmp_path / "w.pth", model)
    narrower = fadnet_nas.build_model(tiny_spec.replace(correlation={"range": 24}))
    load_checkpoint(narrower, tmp_path / "w.pth")  # conv3_1 is provisioned for 66 displacements


def test_any_size_is_padded_run_and_cropped(tiny_spec):
    model = fadnet_nas.build_model(tiny_spec).eval()
    left, right = torch.randn(1, 3, 100, 150), torch.randn(1, 3, 100, 150)
    assert InputPadder(left.shape).padded_shape == (128, 192)
    with torch.no_grad():
        out = run_padded(model, left, right)
    assert out.shape == (1, 1, 100, 150)
    with torch.no_grad():
        padded = model(*InputPadder(left.shape).pad(left, right))
    assert torch.equal(out, padded[..., :100, :150])


def test_checkpoint_wrappers_and_prefixes_are_accepted(tiny_spec, tmp_path):
    source = fadnet_nas.build_model(tiny_spec)
    state = source.state_dict()
    for wrapped in ({"state_dict": {f"module.{k}": v for k, v in state.items()}, "epoch": 3},
                    {"model": state}, state):
        target = fadnet_nas.build_model(tiny_spec)
        load_checkpoint(target, wrapped)
        assert all(torch.equal(target.state_dict()[k], v) for k, v in state.items())


def test_checkpoint_that_does_not_fit_lists_the_problems(tiny_spec, tmp_path):
    other = fadnet_nas.build_model(tiny_spec.replace(decoder_ratio=2)).state_dict()
    other.pop("cunet.pred_flow6.weight")
    other["cunet.extra.weight"] = torch.zeros(1)
    model = fadnet_nas.build_model(tiny_spec)
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(model, other)
    message = str(info.value)
    assert "1 missing (cunet.pred_flow6.weight)" in message
    assert "1 unexpected (cunet.extra.weight)" in message
    assert "48 mis-shaped (checkpoint vs model: " in message and "cunet.iconv5.bias (64,) vs (32,)" in message
    assert "\n" not in message


def test_unreadable_checkpoints_are_clear_errors(tiny_spec, tmp_path):
    model = fadnet_nas.build_model(tiny_spec)
    with pytest.raises(CheckpointError, match="no such checkpoint file"):
        load_checkpoint(model, tmp_path / "missing.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable PyTorch checkpoint"):
        load_checkpoint(model, tmp_path / "junk.pth")


def test_save_checkpoint_is_atomic_and_self_describing(tiny_spec, tmp_path, monkeypatch):
    model = fadnet_nas.build_model(tiny_spec)
    path = tmp_path / "ckpt.pth"
    save_checkpoint(path, model, epoch=1)
    before = path.read_bytes()

    def fail(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", fail)
    with pytest.raises(OutputError, match=r"cannot write ckpt\.pth \(disk full\)"):  # one line naming the folder
        save_checkpoint(path, model, epoch=2)
    assert path.read_bytes() == before  # the old checkpoint survives a failed write
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt.pth"]  # no temp file left behind
    monkeypatch.undo()
    saved = torch.load(path, weights_only=True)
    assert saved["epoch"] == 1 and fadnet_nas.spec_from_dict(saved["spec"]) == tiny_spec


def test_eval_runs_channels_last_and_training_runs_nchw():
    # regression: oneDNN's channels_last conv backward segfaulted on this FADNet-T batch
    model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    torch.manual_seed(0)
    left, right = torch.randn(4, 3, 128, 256), torch.randn(4, 3, 128, 256)
    initial, final = model(left, right)
    sum(o.mean() for o in initial + final).backward()
    assert model.memory_format == torch.contiguous_format
    model.eval()
    assert model.extract_network.conv1[0].weight.is_contiguous(memory_format=torch.channels_last)
    model.train()
    assert model.extract_network.conv1[0].weight.is_contiguous()


def test_a_normalised_correlation_is_a_pearson_correlation_over_channels():
    from fadnet_nas.model.correlation import correlation, standardise_channels

    gen = torch.Generator().manual_seed(0)
    left, right = torch.rand(2, 16, 3, 12, generator=gen), torch.rand(2, 16, 3, 12, generator=gen)
    volume = correlation(standardise_channels(left, eps=0.0), standardise_channels(right, eps=0.0), 4)
    for i in range(4):
        a, b = left[:, :, :, i:], right[:, :, :, : 12 - i]
        a, b = a - a.mean(1, keepdim=True), b - b.mean(1, keepdim=True)
        pearson = (a * b).sum(1) / (a.norm(dim=1) * b.norm(dim=1))
        torch.testing.assert_close(volume[:, i, :, i:], pearson)
    # blind to each pixel's brightness and contrast: what the released correlation reads as a match
    scale, offset = torch.rand(2, 1, 3, 12, generator=gen) * 5 + 0.1, torch.randn(2, 1, 3, 12, generator=gen)
    brighter = correlation(standardise_channels(left, 0.0), standardise_channels(right * scale + offset, 0.0), 4)
    torch.testing.assert_close(brighter, volume)
    assert not torch.allclose(correlation(left, right * scale + offset, 4), correlation(left, right, 4), atol=1e-2)
    assert standardise_channels(torch.ones(1, 8, 2, 2)).abs().max() == 0  # a flat pixel stays zero


def test_a_normalised_correlation_builds_trains_and_takes_the_same_weights(tiny_spec):
    spec = tiny_spec.replace(correlation={"normalize": "channels"})
    torch.manual_seed(0)
    released = fadnet_nas.build_model(tiny_spec).eval()
    model = fadnet_nas.build_model(spec).eval()
    model.load_state_dict(released.state_dict())  # the same parameters: the normalisation has none
    left, right = torch.randn(1, 3, 64, 128), torch.randn(1, 3, 64, 128)
    with torch.no_grad():
        _, _, volume = model.train()(left, right, return_correlation=True)
        _, _, released_volume = released.train()(left, right, return_correlation=True)
    assert volume.abs().max() <= 1.0 + 1e-5 < released_volume.abs().max()
    model.train()
    initial, final = model(torch.randn(2, 3, 64, 128), torch.randn(2, 3, 64, 128))
    sum(o.mean() for o in initial + final).backward()
    grad = model.extract_network.conv1[0].weight.grad
    assert torch.isfinite(grad).all() and grad.abs().sum() > 0
