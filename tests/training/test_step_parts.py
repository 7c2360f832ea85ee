"""The training step's faster parts compute what the plain versions compute."""

from __future__ import annotations

import dataclasses

import pytest
import torch
import torch.nn.functional as F
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

import fadnet_nas
from fadnet_nas.training.average import WeightAverage
from fadnet_nas.training.config import Adam, _dense_views
from fadnet_nas.training.losses import multiscale_loss, pool_ground_truth


def _indexed_loss(outputs, disparity, valid, weights, max_disp):
    """The loss as boolean indexing writes it: each scale's pooled ground truth, its masked mean."""
    total = outputs[0].new_zeros(())
    for output, weight in zip(outputs, weights):
        if weight == 0:
            continue
        gt, ok = pool_ground_truth(disparity, valid, disparity.shape[-1] // output.shape[-1])
        mask = ok & (gt > 0) & (gt < max_disp)
        if mask.any():
            total = total + weight * F.smooth_l1_loss(output[mask], gt[mask], reduction="mean")
    return total


@pytest.mark.parametrize("density", [1.0, 0.3, 0.0])
def test_the_masked_sum_loss_equals_the_indexed_one_with_its_gradients(density):
    torch.manual_seed(0)
    gt = torch.rand(2, 1, 64, 128) * 220  # some pixels beyond max_disp
    valid = torch.rand(2, 1, 64, 128) < density
    outputs = [(torch.rand(2, 1, 64 // 2**s, 128 // 2**s) * 100).requires_grad_() for s in range(7)]
    weights = (0.32, 0.16, 0.0, 0.04, 0.02, 0.01, 0.005)
    expected = _indexed_loss(outputs, gt, valid, weights, 192)
    got = multiscale_loss(outputs, gt, valid, weights, 192)
    assert got.item() == pytest.approx(expected.item(), rel=1e-5, abs=1e-6)
    if density:
        for a, b in zip(torch.autograd.grad(expected, outputs, allow_unused=True),
                        torch.autograd.grad(got, outputs, allow_unused=True)):
            assert (a is None and b is None) or torch.allclose(a, b, rtol=1e-5, atol=1e-9)


def test_the_weight_average_equals_torch_averaged_model_bit_for_bit():
    model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    reference = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(0.9), use_buffers=True)
    ours = WeightAverage(model, 0.9)
    generator = torch.Generator().manual_seed(0)
    for _ in range(4):
        with torch.no_grad():
            for tensor in (*model.parameters(), *model.buffers()):
                tensor.add_(torch.randn(tensor.shape, generator=generator).to(tensor.dtype) * 3)
        reference.update_parameters(model)
        ours.update_parameters(model)
    expected, got = reference.state_dict(), ours.state_dict()
    assert expected.keys() == got.keys()
    assert all(torch.equal(expected[k], got[k]) for k in expected)
    # a checkpoint of one loads into the other
    WeightAverage(model, 0.9).load_state_dict(expected)


def test_the_weight_average_follows_a_replaced_parameter_tensor():
    model = torch.nn.Sequential(torch.nn.Conv2d(2, 3, 3), torch.nn.BatchNorm2d(3))
    average = WeightAverage(model, 0.5)
    average.update_parameters(model)  # the first update copies
    first = model[0].weight.detach().clone()
    model[0].weight.data = torch.ones_like(model[0].weight)  # a new tensor in the slot, as .to(memory_format=...) makes
    average.update_parameters(model)
    assert torch.allclose(average.module[0].weight, (first + 1) / 2)


def test_the_warmed_up_average_forgets_the_initial_weights_sooner():
    model = torch.nn.Linear(1, 1, bias=False)
    plain, warm = WeightAverage(model, 0.99), WeightAverage(model, 0.99, warmup=True)
    with torch.no_grad():
        model.weight.fill_(0.0)
    for average in (plain, warm):
        average.update_parameters(model)  # the initial weights
    with torch.no_grad():
        model.weight.fill_(1.0)
    for _ in range(100):
        plain.update_parameters(model)
        warm.update_parameters(model)
    # the plain average still holds 0.99 ** 100 = 37 % of the initial weight; the warmed-up one next to nothing
    assert plain.module.weight.item() == pytest.approx(1 - 0.99**100, abs=1e-5)
    assert warm.module.weight.item() > 0.999
    expected = 1.0
    for n in range(1, 101):
        expected *= min(0.99, (1 + n) / (10 + n))
    assert warm.module.weight.item() == pytest.approx(1 - expected, abs=1e-5)


def test_the_schedule_file_keeps_the_average_warm_up(tmp_path):
    from fadnet_nas.training import dump_schedule, load_schedule, synthetic_schedule

    schedule = synthetic_schedule()
    assert schedule.ema_warmup
    dump_schedule(schedule, tmp_path / "s.yaml")
    assert load_schedule(str(tmp_path / "s.yaml")).ema_warmup
    dump_schedule(dataclasses.replace(schedule, ema_warmup=False), tmp_path / "t.yaml")
    assert not load_schedule(str(tmp_path / "t.yaml")).ema_warmup


def test_a_new_network_starts_with_bilinear_upsamplers_and_zero_residual_heads():
    model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
    ramp = torch.arange(8.0).view(1, 1, 1, 8).expand(1, 1, 8, 8)
    for net in (model.cunet, model.dispnetres):
        up = net.upflow3to2(ramp)[..., 2:-2, 2:-2]  # away from the zero-padded border
        assert torch.allclose(up[..., 1:] - up[..., :-1], torch.full_like(up[..., 1:], 0.5))  # a ramp stays a ramp
    assert all(getattr(model.dispnetres, f"pred_res{k}").weight.abs().sum() == 0 for k in range(7))
    model.train()
    left, right = torch.randn(1, 3, 64, 128), torch.randn(1, 3, 64, 128)
    initial, final = model(left, right)
    assert all(torch.equal(torch.relu(i), f) for i, f in zip(initial, final))  # RB-NetS starts as the identity


def test_under_autocast_the_disparity_path_stays_float32():
    model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t")).train()
    torch.nn.init.normal_(model.dispnetres.pred_res0.weight, std=1e-3)  # residuals far below bfloat16's step at 40 px
    left, right = torch.randn(1, 3, 64, 128), torch.randn(1, 3, 64, 128)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        initial, final = model(left, right)
    assert all(o.dtype == torch.float32 for o in (*initial, *final))
    loss = final[0].sum() + initial[0].sum()
    loss.backward()
    assert model.dispnetres.pred_res0.weight.grad.abs().sum() > 0


def test_the_matching_loss_is_low_for_a_volume_peaked_at_the_truth_and_high_elsewhere():
    from fadnet_nas.training import matching_loss

    disparity = torch.full((1, 1, 64, 256), 20.0)  # 2.5 displacements at stride 8: between 2 and 3
    valid = torch.ones_like(disparity, dtype=torch.bool)
    volume = torch.zeros(1, 40, 8, 32)
    volume[:, 2], volume[:, 3] = 4.0, 4.0
    right = matching_loss(volume, disparity, valid, 8, 192)
    wrong = matching_loss(torch.roll(volume, 5, 1), disparity, valid, 8, 192)
    assert right < 1.0 < wrong
    # the scale and offset of the volume do not matter
    assert matching_loss(volume * 3 + 7, disparity, valid, 8, 192) == pytest.approx(right.item(), rel=1e-4)
    # no pixel counts: no valid ground truth, or displacements beyond the volume or the frame
    assert matching_loss(volume, disparity, torch.zeros_like(valid), 8, 192) == 0
    assert matching_loss(volume, torch.full_like(disparity, 500.0), valid, 8, 600) == 0


def test_a_training_forward_hands_on_its_correlation_volume_and_keeps_none():
    model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t")).train()
    left, right = torch.randn(1, 3, 64, 128), torch.randn(1, 3, 64, 128)
    initial, final, volume = model(left, right, return_correlation=True)
    assert volume.shape == (1, model.cunet.displacements, 8, 16) and volume.requires_grad
    assert model.cunet.last_correlation is None
    assert len(model(left, right)) == 2


def test_the_compiled_training_step_computes_what_the_eager_one_does():
    from fadnet_nas.data import SyntheticConfig, build_dataset
    from fadnet_nas.training import TrainConfig, Trainer, fadnet_loss, synthetic_schedule

    # make train's crop and batch: Inductor's loops depend on the sizes, and a graph can be right at 64x128 and
    # wrong at 128x256 (benchmarks/README.md, "The compiled training step on the CPU, tried and not kept")
    data = build_dataset("synthetic:8", "train", synthetic=SyntheticConfig(height=128, width=256), seed=0)
    config = TrainConfig(spec=fadnet_nas.variant("fadnet-t"), schedule=synthetic_schedule().with_length(steps=1), out_dir=None,
                         batch_size=4, crop_size=(128, 256), seed=0, progress=False, report=False, curve_every=0,
                         train_backend="compiled")
    trainer = Trainer(config, data, None)
    with torch.no_grad():  # RB-NetS's residual heads start at zero: give RB-NetS (and the warp) a gradient to check
        for name, parameter in trainer.network.named_parameters():
            if name.startswith("dispnetres.pred_res"):
                parameter.normal_(0, 0.1, generator=torch.Generator().manual_seed(0))
    batch = next(iter(trainer._loader(0, 0, 1, 0)))
    trainer.network.train()
    results = []
    for forward in (trainer.network, trainer.forward_model):  # eager, then compiled, on the same weights and batch
        trainer.optimizer.zero_grad(set_to_none=True)
        initial, final = forward(batch["left"], batch["right"])
        loss = fadnet_loss(initial, final, batch["disparity"], batch["valid"], (1.0,) * 7, 192)
        loss.backward()
        results.append((loss.detach(), {n: p.grad.detach().clone() for n, p in trainer.network.named_parameters()}))
    (eager_loss, eager_grads), (compiled_loss, compiled_grads) = results
    assert compiled_loss.item() == pytest.approx(eager_loss.item(), rel=1e-5)
    # against the largest gradient (a bias ahead of a BN has a gradient of rounding noise only, in both): Inductor's
    # fused kernels sum in another order, and the first layers' gradients sum over every pixel
    scale = max(g.abs().max().item() for g in eager_grads.values())
    for name, grad in eager_grads.items():
        assert torch.allclose(grad, compiled_grads[name], rtol=1e-3, atol=1e-3 * scale), name
    compiles = torch._dynamo.utils.counters["stats"]["unique_graphs"]
    trainer.run()  # and whole compiled steps train
    assert trainer.weights_finite() and trainer.position.global_step == 4
    # on the graph compiled above: the trainer's fp32 steps change no state a compiled graph guards on
    assert torch._dynamo.utils.counters["stats"]["unique_graphs"] == compiles


def test_a_channels_last_training_step_computes_what_an_nchw_one_does():
    from fadnet_nas.training import fadnet_loss

    torch.manual_seed(0)
    left, right = torch.randn(2, 3, 64, 128), torch.randn(2, 3, 64, 128)
    gt, valid = torch.rand(2, 1, 64, 128) * 30, torch.ones(2, 1, 64, 128, dtype=torch.bool)
    results = []
    for layout in (torch.contiguous_format, torch.channels_last):
        torch.manual_seed(1)
        model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t"))
        model.training_memory_format = model.inference_memory_format = layout
        model.train()  # strided 1x1 shortcuts of 2 and 4 channels: their channels_last backward must not crash
        initial, final = model(left, right)
        loss = fadnet_loss(initial, final, gt, valid, (1.0,) * 7, 192)
        loss.backward()
        results.append((loss.item(), {n: p.grad for n, p in model.named_parameters()}))
    (nchw_loss, nchw), (cl_loss, cl) = results
    assert cl_loss == pytest.approx(nchw_loss, rel=1e-5)
    scale = max(g.abs().max().item() for g in nchw.values())
    assert all(torch.allclose(nchw[n], cl[n], rtol=1e-3, atol=1e-4 * scale) for n in nchw)  # fp32 sums in another order


def test_batches_made_early_in_another_thread_are_the_batches_in_their_order():
    import threading

    from fadnet_nas.training.batches import Lookahead

    batches = Lookahead(range(5))
    taken = [next(batches)]
    worker = threading.Thread(target=batches.prefetch)
    worker.start()
    worker.join()
    batches.prefetch()  # the next one is made already: nothing more
    taken += list(batches)
    assert taken == [0, 1, 2, 3, 4]
    ended = Lookahead([])
    ended.prefetch()
    assert list(ended) == []


def test_an_error_making_a_batch_early_is_raised_where_the_batch_is_taken():
    from fadnet_nas.training.batches import Lookahead

    def failing():
        yield 0
        raise FileNotFoundError("data/left/0001.png")

    batches = Lookahead(failing())
    assert next(batches) == 0
    batches.prefetch()  # raises nothing here
    with pytest.raises(FileNotFoundError, match="0001.png"):
        next(batches)


@pytest.mark.parametrize("amsgrad", [True, False])
def test_the_adam_of_channels_last_tensors_is_torch_s_fused_adam_to_the_bit(amsgrad, monkeypatch):
    from fadnet_nas.training import config as config_module

    viewed = []

    def spy(lists, amsgrad):
        made = _dense_views(lists, amsgrad)
        viewed.append(sum(a is not b for a, b in zip(made[0], lists[0])))
        return made

    monkeypatch.setattr(config_module, "_dense_views", spy)
    torch.manual_seed(0)
    model = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t")).to(memory_format=torch.channels_last)
    twin = fadnet_nas.build_model(fadnet_nas.variant("fadnet-t")).to(memory_format=torch.channels_last)
    twin.load_state_dict(model.state_dict())
    settings = dict(lr=1e-2, betas=(0.9, 0.999), amsgrad=amsgrad, weight_decay=1e-4, fused=True)
    reference, ours = torch.optim.Adam(model.parameters(), **settings), Adam(twin.parameters(), **settings)
    generator = torch.Generator().manual_seed(1)
    for step in range(3):
        for a, b in zip(model.parameters(), twin.parameters()):
            grad = torch.randn(a.shape, generator=generator)
            if step == 1 and a.dim() == 4:  # a gradient in another layout than its parameter: the plain path for it
                grad = grad.contiguous() if a.is_contiguous(memory_format=torch.channels_last) else grad
            else:
                grad = grad.contiguous(memory_format=torch.channels_last) if a.dim() == 4 else grad
            a.grad, b.grad = grad.clone(), grad.clone()
        reference.step()
        ours.step()
    # the views were what the kernel got: for the 4-D parameters at steps 0 and 2, none at step 1
    assert viewed[0] == viewed[2] == sum(not p.is_contiguous() for p in twin.parameters()) > 0 and viewed[1] == 0
    assert all(torch.equal(a, b) and a.stride() == b.stride() for a, b in zip(model.parameters(), twin.parameters()))
    expected, got = reference.state_dict(), ours.state_dict()
    assert expected["param_groups"] == got["param_groups"]
    for index, state in expected["state"].items():
        assert state.keys() == got["state"][index].keys()
        assert all(torch.equal(v, got["state"][index][k]) and v.stride() == got["state"][index][k].stride() for k, v in state.items())
    Adam(twin.parameters(), **settings).load_state_dict(expected)  # each loads the other's state


def test_the_dense_views_share_memory_with_the_tensors_they_replace():
    p = torch.randn(4, 3, 5, 5).contiguous(memory_format=torch.channels_last)
    moments = [torch.zeros_like(p) for _ in range(4)]
    flat = torch.randn(10)
    lists = ([p, flat], [moments[0], flat.clone()], [moments[1], flat.clone()], [moments[2], flat.clone()], [moments[3], flat.clone()],
             [torch.tensor(0.0), torch.tensor(0.0)])
    before = p.clone()
    params, grads, *_ = _dense_views(lists, amsgrad=True)
    assert params[0].shape == (p.numel(),) and params[0].data_ptr() == p.data_ptr() and params[1] is flat
    assert lists[0][0] is p  # the caller's lists are left as they were
    params[0].add_(1.0)
    assert torch.equal(p, before + 1) and grads[0].data_ptr() == moments[0].data_ptr()
