"""The weight-sharing supernet: slices as documented, extract == active path, exact resume, deterministic scores."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil

import pytest
import torch
from torch.utils.data import Subset

import fadnet_nas
import fadnet_nas.cli
from fadnet_nas.data import EvalTransform, SyntheticConfig, build_dataset
from fadnet_nas.errors import UsageError
from fadnet_nas.evaluation import evaluate
from fadnet_nas.model import build_model
from fadnet_nas.search.accuracy import SupernetAccuracy
from fadnet_nas.supernet import Supernet, slice_tensor
from fadnet_nas.supernet.__main__ import main as supernet_main
from fadnet_nas.supernet.store import SupernetSettings, find_supernet, open_trained, settings_from_dict, train_supernet
from fadnet_nas.supernet.training import Sandwich, SupernetTrainer
from fadnet_nas.training import TrainConfig, load_schedule
from fadnet_nas.training.schedule import scaled_schedule
from fadnet_nas.training.state import weights_checksum

BASE = fadnet_nas.variant("fadnet++")
PAIRS = [(1, 1), (2, 1), (1, 3), (3, 2)]


def _views(batch: int = 2, height: int = 64, width: int = 128) -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(1)
    return torch.randn(batch, 3, height, width, generator=generator), torch.randn(batch, 3, height, width, generator=generator)


@pytest.fixture(scope="module")
def supernet() -> Supernet:
    torch.manual_seed(0)
    net = Supernet(BASE, PAIRS)
    with torch.no_grad():  # BN statistics and affine parameters away from their defaults
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.normal_(0, 0.1)
                m.running_var.uniform_(0.5, 1.5)
                m.weight.uniform_(0.5, 1.5)
                m.bias.normal_(0, 0.1)
    return net


def test_the_supernet_is_the_widest_spec_and_its_state_dict_a_plain_checkpoint(supernet):
    assert (supernet.spec.encoder_ratio, supernet.spec.decoder_ratio) == (3, 3)
    assert supernet.largest == (3, 3) and supernet.smallest == (1, 1)
    plain = build_model(supernet.spec)
    plain.load_state_dict(supernet.state_dict(), strict=True)


@pytest.mark.parametrize("pair", [(1, 1), (2, 1), (1, 3), (3, 2), (3, 3)])
def test_an_extracted_subnet_reproduces_the_active_path_in_train_and_eval_mode(supernet, pair):
    left, right = _views()
    supernet.train()
    active = supernet(left, right, ratios=pair)
    extracted = supernet.extract(*pair)
    assert extracted.spec.encoder_ratio == pair[0] and extracted.spec.decoder_ratio == pair[1]
    standalone = extracted(left, right)
    for ours, theirs in zip(active, standalone):
        for a, b in zip(ours, theirs):
            assert torch.equal(a, b)
    supernet.eval()
    extracted = supernet.extract(*pair).eval()
    with torch.no_grad():
        a, b = supernet(left, right, ratios=pair), extracted(left, right)
    # eval mode runs both channels-last, the supernet's convolutions on views of wider weights: same numbers to fp32
    assert (a - b).abs().max() <= 1e-4 * b.abs().max()
    supernet.train()


def test_a_subnet_runs_in_the_supernets_layout_and_channels_last_computes_the_nchw_gradients():
    from fadnet_nas.training import fadnet_loss

    left, right = _views()
    gt, valid = torch.rand(2, 1, 64, 128) * 30, torch.ones(2, 1, 64, 128, dtype=torch.bool)
    results = []
    for layout in (torch.contiguous_format, torch.channels_last):
        torch.manual_seed(0)
        net = Supernet(BASE, PAIRS)
        net.training_memory_format = net.inference_memory_format = layout  # as the trainer sets it (CPU: channels_last)
        net.train()
        with torch.no_grad():
            net(left, right, ratios=(2, 1))  # builds the subnet's template
        seen: list[bool] = []
        for module in net._templates[(2, 1)].modules():
            if isinstance(module, torch.nn.Conv2d):
                module.register_forward_pre_hook(
                    lambda m, args, seen=seen, layout=layout: seen.append(args[0].is_contiguous(memory_format=layout)))
        initial, final = net(left, right, ratios=(2, 1))
        assert len(seen) > 50 and all(seen)  # every convolution of the subnet reads the supernet's layout
        loss = fadnet_loss(initial, final, gt, valid, (1.0,) * 7, 192)
        loss.backward()
        results.append((loss.item(), {n: p.grad for n, p in net.named_parameters() if p.grad is not None}))
    (nchw_loss, nchw), (cl_loss, cl) = results
    assert set(nchw) == set(cl) and nchw
    assert cl_loss == pytest.approx(nchw_loss, rel=1e-5)
    scale = max(g.abs().max().item() for g in nchw.values())
    assert all(torch.allclose(nchw[n], cl[n], rtol=1e-3, atol=1e-4 * scale) for n in nchw)  # fp32 sums in another order


def _graph_nodes(tensor: torch.Tensor) -> set[str]:
    """The names of the autograd nodes ``tensor`` was computed through."""
    seen, todo, names = set(), [tensor.grad_fn], set()
    while todo:
        node = todo.pop()
        if node is None or node in seen:
            continue
        seen.add(node)
        names.add(type(node).__name__)
        todo.extend(n for n, _ in node.next_functions)
    return names


@pytest.mark.parametrize("native", [True, False])
def test_amp_auto_is_bf16_only_on_a_cpu_with_bf16_arithmetic(monkeypatch, native):
    from fadnet_nas.supernet import store

    monkeypatch.setattr(store, "native_bf16_cpu", lambda: native)
    assert store.supernet_amp("auto", "cpu") is (True if native else None)
    assert store.supernet_amp("auto", "cuda:0") is None  # CUDA: fp16 autocast, the trainer's own default
    assert store.supernet_amp("off", "cpu") is False and store.supernet_amp("on", "cpu") is True


def test_direct_slice_gradients_equal_autograds_over_a_sandwich_of_subnets():
    """Three subnets' backward passes in a row (a sandwich step), the slices' gradients added into the supernet's
    .grad directly or through autograd's slice backward: the same gradients, to the bit, and on the same parameters."""
    from fadnet_nas.training import fadnet_loss

    left, right = _views()
    gt, valid = torch.rand(2, 1, 64, 128) * 30, torch.ones(2, 1, 64, 128, dtype=torch.bool)
    grads = []
    for direct in (False, True):
        torch.manual_seed(0)
        net = Supernet(BASE, PAIRS).train()
        net.training_memory_format = net.inference_memory_format = torch.channels_last
        net.set_memory_format(torch.channels_last)
        net.direct_slice_gradients = direct
        for pair in ((3, 2), (1, 1), (2, 1)):  # slices only, of one and of several segments (concatenated inputs)
            initial, final = net(left, right, ratios=pair)
            loss = fadnet_loss(initial, final, gt, valid, (1.0,) * 7, 192)
            assert ("_SliceIntoGradBackward" in _graph_nodes(loss)) == direct
            loss.backward()
        grads.append({n: p.grad for n, p in net.named_parameters() if p.grad is not None})
    autograd, direct = grads
    assert set(autograd) == set(direct) and autograd
    assert all(torch.equal(autograd[n], direct[n]) for n in autograd)


def test_slices_follow_the_documented_offsets_of_concatenated_inputs():
    """Embed a standalone subnet into a NaN supernet at the design note's offsets: the active path must
    reproduce it, so it reads no weight outside those offsets and every part from its own place."""
    torch.manual_seed(3)
    net = Supernet(BASE, [(1, 1), (3, 3)])
    e, d = 2, 1
    sub = build_model(BASE.replace(encoder_ratio=e, decoder_ratio=d)).train()
    be, bd, be_max, bd_max = 2 * e, 2 * d, 6, 6
    with torch.no_grad():
        own = dict((*net.named_parameters(), *net.named_buffers()))
        for t in own.values():
            if t.is_floating_point():
                t.fill_(math.nan)
        for name, w in (*sub.named_parameters(), *sub.named_buffers()):
            full = own[name]
            if not w.is_floating_point():
                full.copy_(w)
                continue
            if name.startswith("cunet.conv3_1.") and name.endswith("conv.weight") and w.dim() == 4 and w.shape[1] == be + 66:
                # [redir: bE_max | corr: 66]; the subnet's redir at [0, bE), its correlation at [bE_max, bE_max + 66)
                full[: w.shape[0], :be] = w[:, :be]
                full[: w.shape[0], be_max : be_max + 66] = w[:, be:]
                continue
            if ".iconv" in name and name.endswith(".weight"):
                level = int(name.split(".iconv")[1][0])
                c = (16, 8, 4, 2, 1, 1)[5 - level] if level else 1
                up, up_max = c * bd, c * bd_max
                skip = 3 if level == 0 else w.shape[0] - up - 1
                rows = [(0, 0, up), (up_max, up, 1), (up_max + 1, up + 1, skip)]
                for start, src, length in rows:
                    full[start : start + length, : w.shape[1]] = w[src : src + length]
                continue
            full[tuple(slice(0, n) for n in w.shape)] = w
    left, right = _views()
    active = net(left, right, ratios=(e, d))
    reference = sub(left, right)
    assert torch.isfinite(active[1][0]).all()
    assert torch.allclose(active[1][0], reference[1][0], atol=1e-5)


def test_input_scaling_scales_each_input_part_by_its_own_width_and_extract_still_reproduces_the_path():
    torch.manual_seed(4)
    plain, scaled = Supernet(BASE, [(1, 1), (3, 3)]), Supernet(BASE, [(1, 1), (3, 3)], input_scaling=1.0)
    scaled.load_state_dict(plain.state_dict())
    e, d = 2, 1
    a, b = plain.sliced_state(e, d), scaled.sliced_state(e, d)
    be, bd, be_max, bd_max = 2 * e, 2 * d, 6, 6
    # the decoder's predict layer reads bD channels: scaled by bD_max / bD
    assert torch.allclose(b["cunet.pred_flow0.weight"], a["cunet.pred_flow0.weight"] * bd_max / bd)
    # iconv5 reads [upconv5: 16 bD | upflow: 1 | conv5b: 16 bE] (dim 0): each part by its own width
    w_plain, w = a["cunet.iconv5.weight"], b["cunet.iconv5.weight"]
    up, skip = 16 * bd, 16 * be
    assert torch.allclose(w[:up], w_plain[:up] * bd_max / bd)
    assert torch.equal(w[up], w_plain[up])
    assert torch.allclose(w[up + 1 : up + 1 + skip], w_plain[up + 1 : up + 1 + skip] * be_max / be)
    # conv3_1 reads [redir: bE | correlation]: only the redir part is scaled
    name = next(k for k in b if k.startswith("cunet.conv3_1.") and k.endswith("conv.weight") and b[k].shape[1] == be + 66)
    assert torch.allclose(b[name][:, :be], a[name][:, :be] * be_max / be)
    assert torch.equal(b[name][:, be:], a[name][:, be:])
    # BN and biases are never scaled; the widest path is the plain model
    assert all(torch.equal(a[k], b[k]) for k in a if not k.endswith(".weight") or "bn" in k)
    left, right = _views()
    with torch.no_grad():
        assert torch.equal(plain(left, right, ratios=(3, 3))[1][0], scaled(left, right, ratios=(3, 3))[1][0])
    scaled.train()
    active, standalone = scaled(left, right, ratios=(e, d)), scaled.extract(e, d)(left, right)
    assert all(torch.equal(x, y) for ours, theirs in zip(active, standalone) for x, y in zip(ours, theirs))
    with pytest.raises(fadnet_nas.SpecError, match="input_scaling"):
        Supernet(BASE, [(1, 1)], input_scaling=-1)


def test_slice_tensor_refuses_shapes_it_cannot_cut():
    with pytest.raises(ValueError, match="cannot slice"):
        slice_tensor(torch.zeros(4, 4), (5, 4))
    full = torch.arange(10.0)
    assert slice_tensor(full, (4,), {0: [(0, 2), (6, 2)]}).tolist() == [0, 1, 6, 7]


def _tiny(tmp_path, steps=8, **changes) -> SupernetSettings:
    return SupernetSettings(BASE, ((1, 1), (2, 1), (1, 2), (2, 2)), steps=steps, crop=(64, 128), train_samples=8,
                            val_samples=2, calibration_batches=1, batch_size=2, **changes)


def _trainer(settings: SupernetSettings, out) -> SupernetTrainer:
    train = build_dataset(f"synthetic:{settings.train_samples}", "train", synthetic=SyntheticConfig(*settings.crop))
    val = build_dataset("synthetic:2", "val", EvalTransform(), synthetic=SyntheticConfig(*settings.crop))
    widest = Supernet(settings.base, settings.pairs).spec
    config = TrainConfig(spec=widest, schedule=scaled_schedule(load_schedule("synthetic"), settings.steps), out_dir=out,
                         batch_size=2, crop_size=settings.crop, progress=False, report=False, val_samples=2, amp=settings.amp,
                         grad_clip=settings.grad_clip)
    return SupernetTrainer(config, train, val, settings.base, list(settings.pairs), settings.sandwich)


def test_the_warmup_trains_the_largest_alone_for_its_fraction_of_the_steps(tmp_path):
    trainer = _trainer(_tiny(tmp_path, steps=10, sandwich=Sandwich(random_subnets=1, warmup=0.3)), tmp_path / "w")
    assert trainer.total_steps == 9  # the four rounds' proportions, rounded
    alone = [step for step in range(9) if trainer.subnets_at(0, 0, step, global_step=step) == [(2, 2)]]
    assert alone == [0, 1, 2]
    assert len(trainer.subnets_at(0, 0, 3, global_step=3)) == 3
    with pytest.raises(fadnet_nas.FadnetError, match="warmup"):
        Sandwich(warmup=1.0)


def test_upper_maximal_trains_covered_pairs_only_and_validates_a_recalibrated_maximal_subnet(tmp_path):
    settings = SupernetSettings(BASE, ((1, 1), (2, 1), (1, 2)), steps=4, crop=(64, 128), train_samples=8, val_samples=2,
                                calibration_batches=1, batch_size=2, sandwich=Sandwich(random_subnets=0, upper="maximal"))
    trainer = _trainer(settings, tmp_path / "m")
    trainer.calibration_count = 1
    assert trainer.network.largest == (2, 2) and trainer.network.maximal == [(1, 2), (2, 1)]
    draws = [trainer.subnets_at(0, 0, step) for step in range(20)]
    assert {d[0] for d in draws} == {(1, 2), (2, 1)} and all(d[1] == (1, 1) for d in draws)
    assert all(pair in settings.pairs for d in draws for pair in d)  # never the uncovered full width
    assert trainer.validation_pair == (2, 1)
    trainer.run()
    model = trainer.validation_network()
    assert model.spec.encoder_ratio == 2 and model.spec.decoder_ratio == 1 and not model.training
    assert math.isfinite(trainer.validate().all.epe)
    with pytest.raises(fadnet_nas.FadnetError, match="upper"):
        Sandwich(upper="largest")


def test_a_supernet_trains_eagerly_whatever_the_backend(tmp_path):
    trainer = _trainer(_tiny(tmp_path, steps=4), tmp_path / "s")
    compiled = SupernetTrainer(dataclasses.replace(trainer.config, train_backend="compiled"), trainer.train_data, None,
                               trainer.base, trainer.pairs, trainer.sandwich)
    assert compiled.forward_model is compiled.network  # each subnet's ratios would be a compile of their own


def test_a_resumed_supernet_training_equals_an_uninterrupted_one(tmp_path):
    settings = _tiny(tmp_path, steps=4, sandwich=Sandwich(random_subnets=1, distill=0.5))
    whole = _trainer(settings, tmp_path / "whole")
    whole.run()

    stopped = _trainer(settings, tmp_path / "stopped")

    def stop_after_round_two(trainer) -> None:
        if trainer.position.round == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        stopped.run(on_epoch_end=stop_after_round_two)
    resumed = _trainer(settings, tmp_path / "stopped")
    resumed.resume()
    assert resumed.position.round == 2
    resumed.run()
    assert weights_checksum(resumed.network) == weights_checksum(whole.network)
    other = _trainer(SupernetSettings(**{**settings.__dict__, "sandwich": Sandwich(2)}), tmp_path / "stopped")
    with pytest.raises(fadnet_nas.errors.TrainingError, match="not a checkpoint of this supernet"):
        other.resume()


def test_the_sandwich_draws_largest_smallest_and_distinct_random_subnets_by_position(tmp_path):
    trainer = _trainer(_tiny(tmp_path, sandwich=Sandwich(random_subnets=2)), None)
    draws = {tuple(trainer.subnets_at(0, 0, step)) for step in range(20)}
    for draw in draws:
        assert draw[:2] == ((2, 2), (1, 1)) and len(set(draw)) == 4 and set(draw[2:]) <= {(2, 1), (1, 2)}
    assert trainer.subnets_at(1, 0, 3) == trainer.subnets_at(1, 0, 3)


def _threads(count: int):
    """A context that runs its body with ``count`` intra-op threads, then restores the count."""
    import contextlib

    @contextlib.contextmanager
    def scope():
        before = torch.get_num_threads()
        torch.set_num_threads(count)
        try:
            yield
        finally:
            torch.set_num_threads(before)

    return scope()


def test_subnets_run_at_once_in_thread_groups_only_on_a_cpu_with_threads_to_share(tmp_path):
    trainer = _trainer(_tiny(tmp_path), None)
    three = [(2, 2), (1, 1), (2, 1)]
    groups = trainer.thread_groups(three, threads=2)
    assert groups == [([(2, 2)], 1), ([(1, 1), (2, 1)], 1)]  # the most parameters alone; the rest to the lighter group
    assert trainer.thread_groups(three, threads=4) == [([(2, 2)], 2), ([(2, 1)], 1), ([(1, 1)], 1)]
    assert trainer.thread_groups(three, threads=1) is None
    assert trainer.thread_groups([(2, 2)], threads=2) is None
    sequential = _trainer(_tiny(tmp_path), None)
    sequential.config.parallel_subnets = False
    assert sequential.thread_groups(three, threads=2) is None
    distilled = _trainer(_tiny(tmp_path, sandwich=Sandwich(distill=0.5)), None)
    assert distilled.thread_groups(three, threads=2) is None  # the others fit the largest's prediction: it goes first


def test_a_parallel_sandwich_step_trains_the_weights_of_the_sequential_one_to_the_bit(tmp_path, monkeypatch):
    """Subnets at once on two threads of one intra-op thread each, against one after another on one thread: each
    subnet runs the same single-threaded kernels, the gradients are added in the same order, and the batches made
    early by an idle thread are the batches."""
    settings = _tiny(tmp_path, steps=6, sandwich=Sandwich(random_subnets=1))
    seen: set[str] = set()
    original = SupernetTrainer._subnet_pass

    def recording(self, pair, *args, **kwargs):
        import threading

        seen.add(threading.current_thread().name.split("_")[0])
        return original(self, pair, *args, **kwargs)

    monkeypatch.setattr(SupernetTrainer, "_subnet_pass", recording)
    early = []
    prefetch = SupernetTrainer.prefetch_batch
    monkeypatch.setattr(SupernetTrainer, "prefetch_batch", lambda self: early.append(1) or prefetch(self))
    with _threads(1):
        one = _trainer(settings, tmp_path / "sequential")
        one.run()
    assert not seen  # one thread: the sequential step
    with _threads(2):
        both = _trainer(settings, tmp_path / "parallel")
        both.run()
    assert seen == {"MainThread", "sandwich"} and early  # and the next batches were made while a group still ran
    assert weights_checksum(both.network) == weights_checksum(one.network)
    assert weights_checksum(both.average.module) == weights_checksum(one.average.module)


def test_the_subnets_gradients_are_added_in_the_steps_order_whichever_thread_adds_them(tmp_path, monkeypatch):
    """A thread whose group is done adds what is ready while another group runs; the adds keep the sandwich's order
    (largest, smallest, random), which the sequential step's sums have, whatever group finished first."""
    import time

    settings = _tiny(tmp_path, steps=6, sandwich=Sandwich(random_subnets=2))
    trainer = _trainer(settings, None)
    steps, added = [], []
    original_step, original_add, original_pass = (SupernetTrainer._parallel_step, Supernet.add_leaf_gradients,
                                                  SupernetTrainer._subnet_pass)

    def step(self, subnets, *args, **kwargs):
        steps.append(list(subnets))
        added.append([])
        return original_step(self, subnets, *args, **kwargs)

    def add(self, e, d, leaves):
        added[-1].append((e, d))
        return original_add(self, e, d, leaves)

    def slow_smallest(self, pair, *args, **kwargs):
        if pair == (1, 1):  # the smallest finishes last: its group's adds wait, and the others' wait for it
            time.sleep(0.05)
        return original_pass(self, pair, *args, **kwargs)

    monkeypatch.setattr(SupernetTrainer, "_parallel_step", step)
    monkeypatch.setattr(Supernet, "add_leaf_gradients", add)
    monkeypatch.setattr(SupernetTrainer, "_subnet_pass", slow_smallest)
    with _threads(2):
        trainer.run()
    assert steps and len(steps) == len(added)
    for subnets, pairs in zip(steps, added):
        assert pairs == [p for p in subnets if p != trainer.network.largest]  # the full width adds into .grad itself


def test_a_subnets_bf16_gradients_do_not_depend_on_when_another_thread_leaves_autocast(tmp_path):
    """autocast's cache of cast weights is one for the process and emptied when any thread leaves its outermost
    autocast; the extractor's weights are used twice (left and right view), so with the cache a subnet's gradients
    depended on whether the other group finished between the two uses (the main job's supernet differed run to run).
    Here another thread leaves autocast exactly there."""
    import threading

    trainer = _trainer(_tiny(tmp_path, amp=True), None)
    batch = next(iter(trainer._loader(0, 0, 1, 0)))
    tensors = trainer._on_device(batch)
    weights = trainer.config.schedule.rounds[0].weights
    pair = (1, 2)
    trainer.network._plan(pair)
    first_layer = trainer.network._templates[pair].get_submodule("extract_network.conv1")

    def leave_autocast_elsewhere() -> None:
        with torch.autocast("cpu", dtype=torch.bfloat16):
            pass

    def gradients(interrupted: bool) -> dict[str, torch.Tensor]:
        calls = []

        def after(module, args, out) -> None:
            calls.append(1)
            if interrupted and len(calls) == 1:  # between the left view's pass and the right's
                other = threading.Thread(target=leave_autocast_elsewhere)
                other.start()
                other.join()

        hook = first_layer.register_forward_hook(after)
        try:
            leaves, loss, _ = trainer._subnet_pass(pair, tensors, weights, first=False)
        finally:
            hook.remove()
        assert len(calls) == 2 and math.isfinite(loss)
        return {name: leaf.grad for name, leaf in leaves.items() if leaf.grad is not None}

    quiet, interrupted = gradients(False), gradients(True)
    assert quiet.keys() == interrupted.keys() and any(name.startswith("extract_network.") for name in quiet)
    assert all(torch.equal(quiet[name], interrupted[name]) for name in quiet)


def test_an_error_while_adding_a_subnets_gradients_fails_the_step_without_a_hang(tmp_path, monkeypatch):
    import threading

    trainer = _trainer(_tiny(tmp_path, steps=4), None)
    original = Supernet.add_leaf_gradients

    def failing(self, e, d, leaves):
        if (e, d) == (1, 1):
            raise RuntimeError("no room for the gradients of E=1 D=1")
        return original(self, e, d, leaves)

    monkeypatch.setattr(Supernet, "add_leaf_gradients", failing)
    raised = []

    def train() -> None:
        torch.set_num_threads(2)
        try:
            trainer.run()
        except RuntimeError as error:
            raised.append(error)

    runner = threading.Thread(target=train, daemon=True)
    runner.start()
    runner.join(timeout=120)
    assert not runner.is_alive(), "the step hung after a failed add"
    assert len(raised) == 1 and "E=1 D=1" in str(raised[0])


def test_an_error_in_a_subnet_thread_fails_the_step_after_every_thread_has_stopped(tmp_path, monkeypatch):
    import threading

    trainer = _trainer(_tiny(tmp_path, steps=4), None)
    current, finished = threading.local(), []
    original_pass, original_loss = SupernetTrainer._subnet_pass, SupernetTrainer.outputs_loss

    def passing(self, pair, *args, **kwargs):
        current.pair = pair
        result = original_pass(self, pair, *args, **kwargs)
        finished.append(pair)
        return result

    def nan_for_the_largest(self, *args, **kwargs):
        initial, final, loss = original_loss(self, *args, **kwargs)
        return initial, final, loss * float("nan") if current.pair == (2, 2) else loss

    monkeypatch.setattr(SupernetTrainer, "_subnet_pass", passing)
    monkeypatch.setattr(SupernetTrainer, "outputs_loss", nan_for_the_largest)
    with _threads(2), pytest.raises(fadnet_nas.errors.TrainingError, match=r"non-finite loss \(nan\) of subnet E=2 D=2"):
        trainer.run()
    assert sorted(finished) == [(1, 1), (2, 1)]  # the other group ran to its end before the step failed


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("supernets")
    settings = _tiny(root)
    return train_supernet(settings, root, progress=False, report=False), settings, root


def test_scores_are_deterministic_and_a_finished_supernet_is_found_again(trained):
    supernet, settings, root = trained
    assert (supernet.folder / "supernet.json").is_file() and (supernet.folder / "final.pth").is_file()
    first = supernet.scorer()
    scores = {pair: first.score_ratios(*pair) for pair in settings.pairs}
    again = open_trained(supernet.folder).scorer()
    assert all(math.isfinite(v) for v in scores.values())
    assert {pair: again.score_ratios(*pair) for pair in settings.pairs} == scores
    # a narrower request trained the same way reuses it; another training setting does not
    assert find_supernet(SupernetSettings(**{**settings.__dict__, "pairs": ((1, 1), (2, 1))}), root).folder == supernet.folder
    assert find_supernet(SupernetSettings(**{**settings.__dict__, "seed": 1}), root) is None
    assert find_supernet(SupernetSettings(**{**settings.__dict__, "pairs": ((3, 1),)}), root) is None


def test_scores_over_more_validation_pairs_extend_the_supernets_own_and_have_their_own_key(trained):
    supernet, settings, _ = trained
    own, more = supernet.scorer(), supernet.scorer(val_samples=settings.val_samples + 2)
    assert own.val_samples == settings.val_samples and len(more.val_data) == settings.val_samples + 2
    # the first pairs of a longer set are the supernet's own pairs (a generated pair does not depend on the count)
    for i in range(settings.val_samples):
        assert torch.equal(own.val_data[i]["left"], more.val_data[i]["left"])
    assert more.val_data[0] is more.val_data[0]  # made once, then kept
    model = own.subnet(1, 1)
    per_pair = [evaluate(model, Subset(more.val_data, [i]), "synthetic", "cpu", BASE.max_disp).all.epe
                for i in range(settings.val_samples + 2)]
    assert more.score_ratios(1, 1) == pytest.approx(sum(per_pair) / len(per_pair), rel=1e-6)
    assert own.score_ratios(1, 1) == pytest.approx(sum(per_pair[: settings.val_samples]) / settings.val_samples, rel=1e-6)
    # the search's cache keys: unchanged over the supernet's own pairs, another one over more
    assert SupernetAccuracy(supernet).key == SupernetAccuracy(supernet, val_samples=settings.val_samples).key == (
        f"supernet:{supernet.content_hash}")
    wider = SupernetAccuracy(supernet, val_samples=settings.val_samples + 2)
    assert wider.key == f"supernet:{supernet.content_hash}:val{settings.val_samples + 2}"
    assert wider.supernet_hash == supernet.content_hash and wider.settings()["score_samples"] == settings.val_samples + 2
    with pytest.raises(UsageError, match="validation pair"):
        supernet.scorer(val_samples=0)


def test_a_supernet_of_older_training_code_is_not_reused(trained, tmp_path):
    supernet, settings, _ = trained
    old = tmp_path / "old" / supernet.folder.name
    shutil.copytree(supernet.folder, old)
    manifest = json.loads((old / "supernet.json").read_text())
    del manifest["settings"]["training_revision"]  # as written before the revision was recorded
    (old / "supernet.json").write_text(json.dumps(manifest))
    assert open_trained(old).settings.training_revision == 1  # still opened when named
    assert find_supernet(settings, old.parent) is None
    assert find_supernet(settings, supernet.folder.parent).folder == supernet.folder
    before_upper = tmp_path / "before-upper" / supernet.folder.name
    shutil.copytree(supernet.folder, before_upper)
    manifest = json.loads((before_upper / "supernet.json").read_text())
    for key in ("upper", "warmup"):
        del manifest["settings"]["sandwich"][key]  # as written before the sandwich had them
    (before_upper / "supernet.json").write_text(json.dumps(manifest))
    assert open_trained(before_upper).settings.sandwich == Sandwich(settings.sandwich.random_subnets, upper="widest")
    assert find_supernet(settings, before_upper.parent) is None


def test_bf16_autocast_is_its_own_supernet_and_a_manifest_without_it_reads_as_the_default(trained, tmp_path):
    supernet, settings, _ = trained
    assert "amp" not in settings.training_key()  # the default keeps the hashes of supernets trained before the field
    assert open_trained(supernet.folder).settings.amp is None
    bf16 = SupernetSettings(**{**settings.__dict__, "amp": True})
    assert bf16.content_hash != settings.content_hash and bf16.training_key()["amp"] is True
    assert settings_from_dict(bf16.to_dict(), "test").amp is True
    assert find_supernet(bf16, supernet.folder.parent) is None
    trainer = _trainer(bf16, None)
    batch = next(iter(trainer._loader(0, 0, 1, 0)))
    seen = []
    hook = trainer.network.register_forward_hook(lambda m, a, out: seen.append(torch.is_autocast_enabled("cpu")))
    loss, epe = trainer._train_step(batch, trainer.config.schedule.rounds[0].weights)
    hook.remove()
    assert seen == [True] * 3 and math.isfinite(loss) and math.isfinite(epe)  # largest, smallest, one random

    class Stop(Exception):
        pass

    def check(t: SupernetTrainer) -> None:
        seen.append(t.amp)
        raise Stop

    with pytest.raises(Stop):  # what a search's supernet training is configured with
        train_supernet(bf16, tmp_path, progress=False, report=False, on_trainer=check)
    assert seen[-1] is True


def test_grad_clip_bounds_the_norm_the_optimizer_sees_and_is_part_of_the_supernets_identity(tmp_path):
    plain = _tiny(tmp_path)
    clipped = SupernetSettings(**{**plain.__dict__, "grad_clip": 1e-3})
    assert "grad_clip" not in plain.training_key() and clipped.training_key()["grad_clip"] == 1e-3
    assert clipped.content_hash != plain.content_hash and settings_from_dict(clipped.to_dict(), "test").grad_clip == 1e-3
    with pytest.raises(fadnet_nas.FadnetError, match="grad_clip"):
        SupernetSettings(**{**plain.__dict__, "grad_clip": 0.0})
    norms = {}
    for name, settings in (("plain", plain), ("clipped", clipped)):
        trainer = _trainer(settings, None)
        step = trainer.optimizer.step

        def record(*args, trainer=trainer, step=step, name=name, **kwargs):
            grads = [q.grad for q in trainer.network.parameters() if q.grad is not None]
            norms[name] = float(torch.nn.utils.get_total_norm(grads))
            return step(*args, **kwargs)

        trainer.optimizer.step = record
        batch = next(iter(trainer._loader(0, 0, 1, 0)))
        trainer._train_step(batch, trainer.config.schedule.rounds[0].weights)
    assert norms["plain"] > 1e-2 and norms["clipped"] <= 1e-3 * (1 + 1e-4)


def test_supernet_command_trains_resumes_and_scores(tmp_path, capsys):
    args = ["--max-ratios", "2,1", "--space", "ratio-pairs", "--steps", "4", "--train-height", "64", "--train-width", "128",
            "--batch-size", "2", "--root", str(tmp_path), "--no-progress", "--score-samples", "3", "--score", "fadnet-t"]
    assert fadnet_nas.cli.run(supernet_main, args) == 0
    out = capsys.readouterr().out
    assert "fadnet-t" in out and "EPE" in out
    folders = [p.parent for p in tmp_path.glob("*/supernet.json")]
    assert len(folders) == 1
    score = open_trained(folders[0]).scorer(val_samples=3).score_ratios(2, 1)
    assert f"EPE {score:.3f}" in out  # over --score-samples validation pairs
    # run again: the finished supernet is opened, not trained again
    assert fadnet_nas.cli.run(supernet_main, args) == 0
    assert "round 1" not in capsys.readouterr().out
    assert fadnet_nas.cli.run(supernet_main, [*args[:-1], "fadnet-s"]) == 2
    assert "is not a subnet of the supernet" in capsys.readouterr().err
    assert fadnet_nas.cli.run(supernet_main, [*args[:-3], "0", "--score", "fadnet-t"]) == 2
    assert "--score-samples: must be at least 1, got 0" in capsys.readouterr().err
